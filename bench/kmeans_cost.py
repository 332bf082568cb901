"""Benchmark: the elbow search's faiss k-means (segment/cluster.py) alone, on real descriptors, against another tree.

    python bench/kmeans_cost.py --against /tmp/base        # a checkout (e.g. `git archive <commit>`) of the code before
    python bench/kmeans_cost.py --descriptors d.npz        # saved (N, D) descriptor arrays instead of sim frames

Descriptors: the classic encoder (the offline default, its `paper` extract preset: 86 x 115 = 9,890 descriptors of 45
dimensions per 640 x 480 frame) on bench/segment.py's sim frames, or the arrays of an .npz (`--save` writes one).
For each segment preset (its k-means fields: k_max, elbow ratio and pick, train_every, niter, nredo, threads) and
frame, this tree's `cluster_descriptors` and the other tree's (its cluster.py loaded beside this one) run one after
the other, alternating which goes first: CPU time per frame (process_time, both threads), their ratio (median of the
per-frame ratios), and the frames whose clustering is bit-identical (k, labels, centroids and SSD at every k tried).

Where this tree's time goes (one more run per frame, each faiss training timed on its own thread): the trainings run
in parallel (the restarts of one k on `threads` threads) and the rest (k <= 3, which faiss subsamples and trains in
its own restart loop, the assignment of all descriptors per k, Python): `two_core_wall_estimate` is the rest plus,
per k, the restarts greedily scheduled on `threads` idle cores in submission order, i.e. the wall time this tree
would take on an idle machine (this project's machine is shared: measured wall times only tell the load). Also the
Lloyd iterations per restart (faiss stops a run once its objective repeats).
"""

from __future__ import annotations

import argparse
import heapq
import importlib.util
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def load_other(tree: Path):
    """The other tree's segment/cluster.py as a module of its own."""
    spec = importlib.util.spec_from_file_location("other_cluster", tree / "loss_slam_cli" / "segment" / "cluster.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["other_cluster"] = module
    spec.loader.exec_module(module)
    return module


def descriptors(args) -> dict[str, np.ndarray]:
    if args.descriptors:
        return dict(np.load(args.descriptors))
    from segment import make_features, sim_frames

    from loss_slam_cli.config import ExtractConfig
    from loss_slam_cli.encoder.registry import build_encoder

    encoder = build_encoder(ExtractConfig(encoder="classic", preset="paper"))
    out = {}
    for texture in filter(None, args.room_texture.split(",")):
        views = sim_frames([int(s) for s in args.worlds.split(",")], args.frames, 640, 480, texture)
        for i, view in enumerate(views):
            f = make_features(encoder, "classic", view[1], view[4], 0.0, i)
            out[f"{view[0]}:{texture}:{i}"] = f.descriptors.reshape(-1, f.descriptors.shape[-1])
    if args.save:
        np.savez(args.save, **out)
    return out


def options(cfg) -> dict:
    return {"k_max": cfg.k_max, "elbow_ratio": cfg.elbow_ratio, "elbow_pick": cfg.elbow_pick,
            "train_every": cfg.train_every, "niter": cfg.niter, "nredo": cfg.nredo, "seed": cfg.seed,
            "threads": cfg.threads}


def identical(a, b) -> bool:
    return a.k == b.k and np.array_equal(a.labels, b.labels) and np.array_equal(a.centroids, b.centroids) \
        and a.ssd == b.ssd


def schedule(durations: list[float], threads: int) -> float:
    """Makespan of tasks started in order, each on the first free one of `threads` workers."""
    free = [0.0] * threads
    for d in durations:
        heapq.heappush(free, heapq.heappop(free) + d)
    return max(free)


def where_time_goes(cluster, x: np.ndarray, opts: dict) -> dict:
    """One run with every faiss training timed on its thread: the parallel and serial parts, iterations."""
    import faiss

    trainings: list[tuple[int, int, float]] = []  # (k, nredo of the call, CPU seconds on its thread)
    original = cluster._train

    def timed(train, k, niter, nredo, seed):
        c0 = time.thread_time()
        out = original(train, k, niter, nredo, seed)
        trainings.append((k, nredo, time.thread_time() - c0))
        return out

    cluster._train = timed
    try:
        c0 = time.process_time()
        fit = cluster.cluster_descriptors(x, **opts)
        total = time.process_time() - c0
    finally:
        cluster._train = original
    parallel = [t for t in trainings if t[1] == 1 and opts["nredo"] > 1]
    in_pool = sum(t[2] for t in parallel)
    by_k: dict[int, list[float]] = {}
    for k, _, seconds in parallel:
        by_k.setdefault(k, []).append(seconds)
    wall = total - in_pool + sum(schedule(v, opts["threads"]) for v in by_k.values())
    # iterations per restart, from one-restart faiss runs of the same training set (as the pool runs them)
    iterations = []
    train = cluster.zero_padded(np.ascontiguousarray(cluster.l2_normalise(x)[:: opts["train_every"]]))
    faiss.omp_set_num_threads(1)
    for k in sorted(by_k):
        for r in range(opts["nredo"]):
            clus = faiss.Clustering(train.shape[1], k)
            clus.niter, clus.nredo, clus.seed = opts["niter"], 1, opts["seed"] + r * 15486557
            clus.min_points_per_centroid = 1
            clus.train(train, faiss.IndexFlatL2(train.shape[1]))
            iterations.append(clus.iteration_stats.size())
    return {"cpu": total, "in_pool": in_pool, "rest": total - in_pool, "wall_estimate": wall, "k": fit.k,
            "trainings": len(trainings), "iterations": iterations}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--against", type=Path, required=True, help="the other source tree (holding loss_slam_cli/)")
    ap.add_argument("--descriptors", default="", help="an .npz of (N, D) descriptor arrays instead of sim frames")
    ap.add_argument("--save", default="", help="write the sim frames' descriptors to this .npz")
    ap.add_argument("--worlds", default="311,312,313")
    ap.add_argument("--room-texture", default="plain,photo")
    ap.add_argument("--frames", type=int, default=4, help="views per world")
    ap.add_argument("--presets", default="paper,fast")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "kmeans_cost.json")
    args = ap.parse_args(argv)
    from machine_info import machine_info

    from loss_slam_cli.atomic import write_text_atomic
    from loss_slam_cli.config import SegmentConfig
    from loss_slam_cli.segment import cluster as this
    from loss_slam_cli.segment.presets import apply_preset

    other = load_other(args.against)
    info = machine_info()
    frames = descriptors(args)
    results = {}
    for preset in filter(None, args.presets.split(",")):
        opts = options(apply_preset(SegmentConfig(preset=preset)))
        cpu = {"this": [], "other": []}
        same = 0
        for i, x in enumerate(frames.values()):
            fits = {}
            for name in ("this", "other") if i % 2 == 0 else ("other", "this"):
                c0 = time.process_time()
                fits[name] = (this if name == "this" else other).cluster_descriptors(x, **opts)
                cpu[name].append(time.process_time() - c0)
            same += identical(fits["this"], fits["other"])
        parts = [where_time_goes(this, x, opts) for x in frames.values()]
        its = np.concatenate([p["iterations"] for p in parts])
        results[preset] = {
            "options": opts,
            "frames": len(frames),
            "bit_identical_frames (k, labels, centroids, SSD)": same,
            "cpu_seconds_per_frame_median": {n: round(float(np.median(v)), 4) for n, v in cpu.items()},
            "cpu_ratio_this_over_other (median of per-frame ratios)":
                round(float(np.median(np.divide(cpu["this"], cpu["other"]))), 3),
            "this_tree": {
                "k_median": float(np.median([p["k"] for p in parts])),
                "faiss_trainings_per_frame_median": float(np.median([p["trainings"] for p in parts])),
                "iterations_per_restart (mean, median, max), k >= 4":
                    [round(float(its.mean()), 1), float(np.median(its)), int(its.max())] if len(its) else None,
                "cpu_in_parallel_restarts_median": round(float(np.median([p["in_pool"] for p in parts])), 4),
                "cpu_serial_rest_median (k <= 3, assignments, Python)":
                    round(float(np.median([p["rest"] for p in parts])), 4),
                "two_core_wall_estimate_median": round(float(np.median([p["wall_estimate"] for p in parts])), 4),
            },
            "load_average": list(os.getloadavg()),
        }
        print(preset, json.dumps(results[preset]), flush=True)
    info["load_average_at_end"] = list(os.getloadavg())
    doc = {"benchmark": "kmeans_cost", "against": str(args.against), "descriptors": args.descriptors or
           {"encoder": "classic (paper extract preset)", "worlds": args.worlds, "room_texture": args.room_texture,
            "frames_per_world": args.frames, "size": [640, 480]}, "results": results, "machine": info}
    write_text_atomic(args.out, json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
