"""Benchmark: `segment`'s region-GrabCut settings against each other, in one run, on the same frames.

    python bench/grabcut_settings.py --worlds 5101,5102,5103 --room-texture plain,photo --frames 4 \
        [--encoder-preset paper|fast] --variants "paper;paper,it=2;paper,px=6144;fast;fast,it=2,bpx=512" \
        [--out bench/results/grabcut_settings.json]

Frames and features are bench/segment.py's (sim worlds at 640 x 480, classic encoder at the given extract
preset). A variant is a preset with some of its GrabCut settings replaced: it=N (grabcut_iterations),
px=N (REGION_RULES' grabcut_max_pixels), margin=N (grabcut_roi_margin), bpx=N (REGION_RULES'
border_max_pixels: the working size of candidates whose foreground seeds touch the border). Each frame's
k-means result is computed once per preset and reused, so the timings are the rest of `segment_frame`
(GrabCut, components, mask cuts, lifting): CPU (process_time, all threads) and wall per frame, the variants
of one frame run one right after the other, their order rotated frame by frame.
Per variant: medians, the median per-frame CPU ratio against the first variant of the same preset, recall /
precision / mean IoU of matches as bench/segment.py counts them, and the frames whose detections are identical
to that first variant's (every instance mask, lifted flag and detection field).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from machine_info import machine_info  # noqa: E402
from segment import eligible_objects, make_features, match, sim_frames  # noqa: E402

from loss_slam_cli.atomic import write_text_atomic  # noqa: E402
from loss_slam_cli.config import ExtractConfig, SegmentConfig  # noqa: E402
from loss_slam_cli.segment import open_set, presets  # noqa: E402
from loss_slam_cli.segment.presets import apply_preset  # noqa: E402
from loss_slam_cli.segment.resample import resize_nearest  # noqa: E402

_FIELDS = {"it": "grabcut_iterations", "margin": "grabcut_roi_margin"}
_RULES = {"px": "grabcut_max_pixels", "bpx": "border_max_pixels"}
_PRESET_RULES = dict(presets.REGION_RULES)  # as the presets define them: the variants replace the dict's entries


def parse_variant(spec: str) -> tuple[SegmentConfig, presets.RegionRules]:
    preset, *items = spec.split(",")
    cfg, rules = apply_preset(SegmentConfig(preset=preset)), _PRESET_RULES[preset]
    for item in items:
        key, value = item.split("=", 1)
        if key in _FIELDS:
            cfg = dataclasses.replace(cfg, **{_FIELDS[key]: int(value)})
        elif key in _RULES:
            rules = dataclasses.replace(rules, **{_RULES[key]: int(value)})
        else:
            raise SystemExit(f"--variants: unknown setting '{key}' in '{spec}' (known: it, px, margin, bpx)")
    return cfg, rules


def cached_kmeans():
    """open_set's cluster_descriptors, memoised on the descriptors' bytes and the k-means arguments."""
    real, memo = open_set.cluster_descriptors, {}

    def cached(x, **kw):
        key = (hashlib.blake2b(np.ascontiguousarray(x).tobytes(), digest_size=16).hexdigest(),
               tuple(sorted((k, v) for k, v in kw.items() if k != "kmeans")))
        if key not in memo:
            memo[key] = real(x, **kw)
        return memo[key]

    return cached


def fingerprint(dets, debug) -> str:
    h = hashlib.blake2b(digest_size=16)
    for inst, ok in zip(debug.instances, debug.lifted):
        h.update(np.packbits(inst.mask).tobytes() + bytes([ok]))
    h.update(json.dumps([d.to_json() for d in dets], sort_keys=True, default=str).encode())
    h.update(json.dumps(debug.summary(), sort_keys=True).encode())
    return h.hexdigest()


def run_block(frames, features, specs: list[str]) -> dict:
    variants = {s: parse_variant(s) for s in specs}
    rows: dict[str, list[dict]] = {s: [] for s in specs}
    for n, ((_, rgb, depth, ids, _, K), feats) in enumerate(zip(frames, features)):
        for cfg in {variants[s][0].preset: variants[s][0] for s in specs}.values():  # k-means, outside the timings
            open_set.segment_frame(rgb, depth, K, feats, cfg)
        eligible = eligible_objects(ids, feats.load_shape, 1000)
        for s in specs[n % len(specs):] + specs[:n % len(specs)]:
            cfg, rules = variants[s]
            presets.REGION_RULES[cfg.preset] = rules
            w0, c0 = time.perf_counter(), time.process_time()
            dets, debug = open_set.segment_frame(rgb, depth, K, feats, cfg)
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
            masks = [resize_nearest(i.mask, ids.shape) for i, ok in zip(debug.instances, debug.lifted) if ok]
            tp, found, n_det, ious = match(masks, ids, eligible)
            rows[s].append({"cpu": cpu, "wall": wall, "tp": tp, "found": found, "det": n_det, "ious": ious,
                            "eligible": len(eligible), "print": fingerprint(dets, debug)})
    return summarise(rows, variants)


def summarise(rows: dict[str, list[dict]], variants) -> dict:
    out, first = {}, {}
    for s, r in rows.items():
        preset = variants[s][0].preset
        base = rows[first.setdefault(preset, s)]
        cpu = np.array([x["cpu"] for x in r])
        tp, det = sum(x["tp"] for x in r), sum(x["det"] for x in r)
        found, eligible = sum(x["found"] for x in r), sum(x["eligible"] for x in r)
        ious = [i for x in r for i in x["ious"]]
        out[s] = {
            "rest_cpu_s_per_frame_median": round(float(np.median(cpu)), 4),
            "rest_wall_s_per_frame_median": round(float(np.median([x["wall"] for x in r])), 4),
            f"cpu_ratio_to_{first[preset]}_median": round(float(np.median(cpu / [x["cpu"] for x in base])), 3),
            "found": found, "eligible": eligible, "recall": round(found / max(eligible, 1), 4),
            "detections": det, "precision": round(tp / max(det, 1), 4),
            "mean_iou_of_matches": round(float(np.mean(ious)), 4) if ious else None,
            "frames_identical_to_first": sum(a["print"] == b["print"] for a, b in zip(r, base)),
            "frames": len(r),
        }
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worlds", default="5101,5102,5103")
    ap.add_argument("--room-texture", default="plain,photo")
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--encoder-preset", default="paper")
    ap.add_argument("--variants", default="paper;paper,it=2;fast;fast,it=2")
    ap.add_argument("--label", default="", help="a name for this run's block in the JSON (default: its settings)")
    ap.add_argument("--out", default=str(HERE / "results" / "grabcut_settings.json"))
    args = ap.parse_args(argv)

    from loss_slam_cli.encoder.registry import build_encoder

    info = machine_info()
    specs = [s for s in args.variants.split(";") if s]
    for s in specs:
        parse_variant(s)
    encoder = build_encoder(ExtractConfig(encoder="classic", preset=args.encoder_preset))
    open_set.cluster_descriptors = cached_kmeans()
    results = {}
    try:
        for texture in args.room_texture.split(","):
            frames = list(sim_frames([int(w) for w in args.worlds.split(",")], args.frames, 640, 480, texture))
            features = [make_features(encoder, "classic", f[1], f[4], 0.0, i) for i, f in enumerate(frames)]
            load = list(os.getloadavg())
            results[texture] = {"load_average_at_start": load, **run_block(frames, features, specs),
                                "load_average_at_end": list(os.getloadavg())}
            print(texture, json.dumps(results[texture], indent=1), flush=True)
    finally:
        presets.REGION_RULES.update(_PRESET_RULES)
    label = args.label or f"worlds {args.worlds}, extract {args.encoder_preset}"
    out = Path(args.out)
    try:
        previous = json.loads(out.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        previous = {}
    previous[label] = {"worlds": args.worlds, "frames_per_world": args.frames, "encoder": "classic",
                       "encoder_preset": args.encoder_preset, "machine": info, "results": results}
    write_text_atomic(out, json.dumps(previous, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
