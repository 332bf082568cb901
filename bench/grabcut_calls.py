"""Benchmark: where the time of `segment`'s region GrabCuts goes (init, first iteration, later ones) by working size.

    python bench/grabcut_calls.py --worlds 5101,5102 --room-texture plain,photo --frames 4 \
        [--encoder-preset paper|fast] [--presets paper,fast] [--out bench/results/grabcut_calls.json]

Frames and features are bench/segment.py's (sim worlds at 640 x 480, classic encoder at the given extract
preset). `segment_frame` runs once per frame and preset with OpenCV's GrabCut wrapped, so every real call is kept:
its image region (at working size), its label image, iterations and seed.
Each kept call is then re-run on one thread, the calls one after another, at 0 iterations (GrabCut's colour
models' k-means initialisation only), 1, 2 and 3 iterations: CPU (process_time), the best of `--repeat`. The
first iteration's cost is 1-iteration minus init; a later one's, (3 - 1) / 2. Also per call: how many labels the
3rd iteration changed against the 2nd (at working size), a hint of what 2 iterations would change.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from machine_info import machine_info  # noqa: E402
from segment import make_features, sim_frames  # noqa: E402

from loss_slam_cli.atomic import write_text_atomic  # noqa: E402
from loss_slam_cli.config import ExtractConfig, SegmentConfig  # noqa: E402
from loss_slam_cli.segment import instances  # noqa: E402
from loss_slam_cli.segment.open_set import segment_frame  # noqa: E402
from loss_slam_cli.segment.presets import apply_preset  # noqa: E402


def capture(frames, features, cfg: SegmentConfig) -> list[list[dict]]:
    """Per frame, the GrabCut calls segment_frame made (crop, labels before, iterations, seed), largest first."""
    real, lock, calls = instances._grabcut, threading.Lock(), []

    def spy(image, labels, iterations, seed):
        before = labels.copy()
        ok = real(image, labels, iterations, seed)
        if ok:
            with lock:
                calls.append({"image": np.ascontiguousarray(image).copy(), "labels": before, "iterations": iterations,
                              "seed": seed})
        return ok

    per_frame = []
    instances._grabcut = spy
    try:
        for (_, rgb, depth, _, _, K), feats in zip(frames, features):
            calls.clear()
            segment_frame(rgb, depth, K, feats, cfg)
            per_frame.append(sorted(calls, key=lambda c: -c["labels"].size))
    finally:
        instances._grabcut = real
    return per_frame


def time_call(call: dict, iterations: int, repeat: int) -> tuple[float, np.ndarray]:
    import cv2

    best, out = np.inf, None
    for _ in range(repeat):
        labels = call["labels"].copy()
        cv2.setRNGSeed(int(call["seed"]))
        c0 = time.process_time()
        cv2.grabCut(call["image"], labels, None, np.zeros((1, 65)), np.zeros((1, 65)), iterations,
                    cv2.GC_INIT_WITH_MASK)
        best = min(best, time.process_time() - c0)
        out = labels
    return best, out


def measure(per_frame: list[list[dict]], repeat: int) -> dict:
    rows = []
    for calls in per_frame:
        for call in calls:
            t = {}
            for it in (0, 1, 2, 3):
                t[it], labels = time_call(call, it, repeat)
                if it == 2:
                    two = labels
            changed = int(np.count_nonzero((two & 1) != (labels & 1)))  # FGD/PR_FGD are odd
            rows.append({"pixels": int(call["labels"].size), "init": t[0], "first": t[1] - t[0],
                         "later": (t[3] - t[1]) / 2, "total3": t[3], "total2": t[2], "changed_3rd": changed})
    return summarise(rows, len(per_frame))


def summarise(rows: list[dict], n_frames: int) -> dict:
    px = np.array([r["pixels"] for r in rows])
    col = {k: np.array([r[k] for r in rows]) for k in ("init", "first", "later", "total3", "total2", "changed_3rd")}
    bins = [(0, 1024), (1024, 2048), (2048, 4096), (4096, 6144), (6144, 8192), (8192, 10 ** 9)]
    by_size = []
    for lo, hi in bins:
        sel = (px > lo) & (px <= hi)
        if not sel.any():
            continue
        by_size.append({"pixels": f"({lo}, {hi}]", "calls": int(sel.sum()),
                        **{f"{k}_ms_median": round(1000 * float(np.median(v[sel])), 2) for k, v in col.items()
                           if k != "changed_3rd"},
                        "changed_3rd_median_px": float(np.median(col["changed_3rd"][sel]))})
    return {
        "frames": n_frames, "calls": len(rows), "calls_per_frame": round(len(rows) / max(n_frames, 1), 2),
        "working_pixels_median": float(np.median(px)) if rows else None,
        "per_frame_ms (sums / frames)": {k: round(1000 * float(v.sum()) / n_frames, 1) for k, v in col.items()
                                         if k != "changed_3rd"},
        "share_of_3_iterations": {k: round(float(col[k].sum() / col["total3"].sum()), 3)
                                  for k in ("init", "first", "later")},
        "calls_whose_3rd_iteration_changed_nothing": int((col["changed_3rd"] == 0).sum()),
        "by_working_size": by_size,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worlds", default="5101,5102")
    ap.add_argument("--room-texture", default="plain,photo")
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--encoder-preset", default="paper")
    ap.add_argument("--presets", default="paper,fast")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--out", default=str(HERE / "results" / "grabcut_calls.json"))
    args = ap.parse_args(argv)

    from loss_slam_cli.encoder.registry import build_encoder

    info = machine_info()
    encoder = build_encoder(ExtractConfig(encoder="classic", preset=args.encoder_preset))
    results = {}
    for texture in args.room_texture.split(","):
        frames = list(sim_frames([int(s) for s in args.worlds.split(",")], args.frames, 640, 480, texture))
        features = [make_features(encoder, "classic", f[1], f[4], 0.0, i) for i, f in enumerate(frames)]
        for preset in args.presets.split(","):
            label = f"{texture}, segment {preset}, extract {args.encoder_preset}"
            results[label] = {"load_average_at_start": list(os.getloadavg()),
                              **measure(capture(frames, features, apply_preset(SegmentConfig(preset=preset))),
                                        args.repeat)}
            print(label, json.dumps(results[label]), flush=True)
    info["load_average_at_end"] = list(os.getloadavg())
    out = Path(args.out)
    try:
        previous = json.loads(out.read_text(encoding="utf-8")).get("results", {})
    except (OSError, ValueError):
        previous = {}
    doc = {"benchmark": "grabcut_calls", "worlds": args.worlds, "frames_per_world": args.frames, "machine": info,
           "results": {**previous, **results}}
    write_text_atomic(out, json.dumps(doc, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
