"""Benchmark: `segment` of this tree against another source tree (main's checkout), in one run, on the same frames.

    python bench/segment_against.py --tree /work/main [--presets paper,fast] [--room-texture plain,photo]
                                    [--out bench/results/segment_against.json]

The frames and features are bench/segment.py's (worlds 301-303, 4 views each, 640 x 480, classic encoder),
computed once here. Each preset then runs in a fresh process per tree (PYTHONPATH = the tree), the other tree's
run right after, so both see about the same load (recorded per frame). Per tree and preset: CPU and wall per
frame (medians), recall / precision / mean IoU / floor-or-wall detections as bench/segment.py counts them; per
preset this tree against the other: the frames with the same elbow k, the same clusters (labels) and the same
instance masks, and the CPU ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def worker(preset: str, features: Path, out: Path) -> None:
    """In the tree's own process: segment every frame, keep its timing and results."""
    from loss_slam_cli.config import SegmentConfig
    from loss_slam_cli.segment.open_set import segment_frame
    from loss_slam_cli.segment.presets import apply_preset

    cfg = apply_preset(SegmentConfig(preset=preset))
    rows = []
    for (_, rgb, depth, _, _, K), feats in pickle.loads(features.read_bytes()):
        w0, c0 = time.perf_counter(), time.process_time()
        _, debug = segment_frame(rgb, depth, K, feats, cfg)
        rows.append({"wall": time.perf_counter() - w0, "cpu": time.process_time() - c0, "load": os.getloadavg()[0],
                     "k": debug.clustering.k, "labels": debug.clustering.labels,
                     "masks": [inst.mask for inst in debug.instances], "lifted": list(debug.lifted)})
    out.write_bytes(pickle.dumps(rows))


def quality(frames, rows) -> dict:
    from segment import background_detections, eligible_objects, match

    from loss_slam_cli.segment.resample import resize_nearest

    tp = found = n_det = n_eligible = n_background = 0
    ious: list[float] = []
    for (view, feats), row in zip(frames, rows):
        ids = view[3]
        masks = [resize_nearest(m, ids.shape) for m, ok in zip(row["masks"], row["lifted"]) if ok]
        eligible = eligible_objects(ids, feats.load_shape, 1000)
        a, b, c, i = match(masks, ids, eligible)
        tp, found, n_det, n_eligible, ious = tp + a, found + b, n_det + c, n_eligible + len(eligible), ious + i
        n_background += background_detections(masks, ids)
    return {"cpu_seconds_per_frame_median": round(float(np.median([r["cpu"] for r in rows])), 4),
            "seconds_per_frame_median": round(float(np.median([r["wall"] for r in rows])), 4),
            "load_average_median": round(float(np.median([r["load"] for r in rows])), 1),
            "detections": n_det, "eligible_ground_truth": n_eligible, "recall": round(found / n_eligible, 4),
            "precision": round(tp / n_det, 4) if n_det else None,
            "mean_iou_of_matches": round(float(np.mean(ious)), 4) if ious else None,
            "background_detections": n_background}


def same(a: list, b: list) -> dict:
    return {"frames": len(a), "same_k": sum(x["k"] == y["k"] for x, y in zip(a, b)),
            "same_clusters": sum(x["k"] == y["k"] and np.array_equal(x["labels"], y["labels"]) for x, y in zip(a, b)),
            "same_instances": sum(len(x["masks"]) == len(y["masks"]) and all(np.array_equal(m, n) for m, n in
                                                                           zip(x["masks"], y["masks"])) for x, y in zip(a, b))}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tree", required=True, help="the other source tree (a checkout holding loss_slam_cli/)")
    ap.add_argument("--presets", default="paper,fast")
    ap.add_argument("--room-texture", default="plain,photo")
    ap.add_argument("--worlds", default="301,302,303")
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--worker", nargs=3, metavar=("PRESET", "FEATURES", "OUT"), help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "segment_against.json")
    args = ap.parse_args(argv)
    if args.worker:
        worker(args.worker[0], Path(args.worker[1]), Path(args.worker[2]))
        return
    from machine_info import machine_info
    from segment import make_features, sim_frames

    from loss_slam_cli.atomic import write_text_atomic
    from loss_slam_cli.config import ExtractConfig
    from loss_slam_cli.encoder.registry import build_encoder

    info = machine_info()
    encoder = build_encoder(ExtractConfig(encoder="classic", preset="paper"))
    trees = {"this": str(HERE.parent), "other": str(Path(args.tree).resolve())}
    results: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for texture in filter(None, args.room_texture.split(",")):
            views = list(sim_frames([int(s) for s in args.worlds.split(",")], args.frames, 640, 480, texture))
            frames = [(v, make_features(encoder, "classic", v[1], v[4], 0.0, i)) for i, v in enumerate(views)]
            features = Path(tmp) / f"{texture}.pkl"
            features.write_bytes(pickle.dumps(frames))
            block = results.setdefault(texture, {})
            for preset in filter(None, args.presets.split(",")):
                rows = {}
                for name in ("other", "this"):
                    out = Path(tmp) / f"{texture}-{preset}-{name}.pkl"
                    env = {**os.environ, "PYTHONPATH": trees[name]}
                    subprocess.run([sys.executable, __file__, "--tree", args.tree, "--worker", preset, str(features),
                                    str(out)], env=env, check=True)
                    rows[name] = pickle.loads(out.read_bytes())
                    block[f"{preset} ({name} tree)"] = quality(frames, rows[name])
                cpu = [block[f"{preset} ({n} tree)"]["cpu_seconds_per_frame_median"] for n in ("this", "other")]
                block[f"{preset}: this tree against the other"] = {**same(rows["other"], rows["this"]),
                                                                  "cpu_ratio": round(cpu[0] / cpu[1], 3)}
                print(texture, preset, json.dumps(block[f"{preset}: this tree against the other"]), flush=True)
    info["load_average_at_end"] = list(os.getloadavg())
    doc = {"benchmark": "segment_against", "trees": trees, "worlds": args.worlds, "frames_per_world": args.frames,
           "encoder": "classic", "results": results, "machine": info}
    write_text_atomic(args.out, json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
