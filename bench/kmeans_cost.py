"""Benchmark: the elbow search's faiss k-means (segment/cluster.py) alone, on real descriptors, against another tree.

    python bench/kmeans_cost.py --against /tmp/base        # a checkout (e.g. `git archive <commit>`) of the code before
    python bench/kmeans_cost.py --descriptors d.npz        # saved (N, D) descriptor arrays instead of sim frames

Descriptors: the classic encoder (the offline default, its `paper` extract preset: 86 x 115 = 9,890 descriptors of 45
dimensions per 640 x 480 frame) on bench/segment.py's sim frames, or the arrays of an .npz (`--save` writes one).
For each segment preset (its k-means fields: k_max, elbow ratio and pick, train_every, niter, nredo, threads) and
frame, this tree's `cluster_descriptors` and the other tree's (its cluster.py loaded beside this one) run one after
the other, alternating which goes first: CPU time per frame (process_time, both threads), their ratio (median of the
per-frame ratios), and the frames whose clustering is bit-identical (k, labels, centroids and SSD at every k tried).

Where the time goes (one more run per frame and tree, each faiss training and assignment block timed on its own
thread): the parts that run in parallel (per k: the one-restart trainings on `threads` threads, and in this tree the
assignment's 4,096-descriptor blocks) and the rest (faiss' own restart loops on the calling thread, Python).
`two_core_wall_estimate` is the rest plus, per k, those tasks greedily scheduled on `threads` idle cores in
submission order: the wall time on an idle machine (this project's machine is shared; measured wall times there
mostly tell the load). Also the Lloyd iterations per restart (faiss stops a run once its objective repeats).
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
    """One run with every faiss training and assignment block timed on its thread (CPU): the parts run in parallel
    (one-restart trainings and assignment blocks, per k) and the rest, and the 2-core wall estimate from them."""
    tasks: dict[tuple[int, str], list[float]] = {}  # (k, "train" / "assign") -> CPU seconds of each parallel task
    serial = []
    original_train, original_search = cluster._train, getattr(cluster, "_search", None)

    def timed_train(train, k, niter, nredo, seed):
        c0 = time.thread_time()
        out = original_train(train, k, niter, nredo, seed)
        seconds = time.thread_time() - c0
        if nredo == 1 and opts["nredo"] > 1:
            tasks.setdefault((k, "train"), []).append(seconds)
        else:
            serial.append(seconds)  # faiss' own restart loop, on the calling thread
        return out

    def timed_search(index, rows):
        c0 = time.thread_time()
        out = original_search(index, rows)
        tasks.setdefault((index.ntotal, "assign"), []).append(time.thread_time() - c0)
        return out

    cluster._train = timed_train
    if original_search is not None:
        cluster._search = timed_search
    try:
        c0 = time.process_time()
        fit = cluster.cluster_descriptors(x, **opts)
        total = time.process_time() - c0
    finally:
        cluster._train = original_train
        if original_search is not None:
            cluster._search = original_search
    parallel = sum(sum(v) for v in tasks.values())
    wall = total - parallel + sum(schedule(v, opts["threads"]) for v in tasks.values())
    return {"cpu": total, "parallel": parallel, "rest": total - parallel, "wall_estimate": wall, "k": fit.k,
            "trainings": sum(len(v) for key, v in tasks.items() if key[1] == "train") + len(serial)}


def iterations(cluster, x: np.ndarray, opts: dict, ks: range) -> list[int]:
    """Lloyd iterations of every one-restart faiss run of k in ks (as the threads run them)."""
    import faiss

    train = cluster.zero_padded(np.ascontiguousarray(cluster.l2_normalise(x)[:: opts["train_every"]]))
    faiss.omp_set_num_threads(1)
    out = []
    for k in ks:
        for r in range(opts["nredo"]):
            clus = faiss.Clustering(train.shape[1], k)
            clus.niter, clus.nredo, clus.seed = opts["niter"], 1, opts["seed"] + r * 15486557
            clus.min_points_per_centroid = 1
            clus.train(train, faiss.IndexFlatL2(train.shape[1]))
            out.append(clus.iteration_stats.size())
    return out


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
        parts = {name: [where_time_goes(module, x, opts) for x in frames.values()]
                 for name, module in (("this", this), ("other", other))}
        its = np.concatenate([iterations(this, x, opts, range(4, p["k"] + 1)) for x, p in
                              zip(frames.values(), parts["this"])])
        results[preset] = {
            "options": opts,
            "frames": len(frames),
            "bit_identical_frames (k, labels, centroids, SSD)": same,
            "cpu_seconds_per_frame_median": {n: round(float(np.median(v)), 4) for n, v in cpu.items()},
            "cpu_ratio_this_over_other (median of per-frame ratios)":
                round(float(np.median(np.divide(cpu["this"], cpu["other"]))), 3),
            "where_the_time_goes (medians; CPU s per frame)": {name: {
                "k": float(np.median([p["k"] for p in ps])),
                "faiss_training_calls": float(np.median([p["trainings"] for p in ps])),
                "cpu_in_parallel_tasks (restarts, assignment blocks)": round(float(np.median([p["parallel"] for p in ps])), 4),
                "cpu_rest (serial: faiss' own restart loops, Python)": round(float(np.median([p["rest"] for p in ps])), 4),
                "two_core_wall_estimate": round(float(np.median([p["wall_estimate"] for p in ps])), 4),
            } for name, ps in parts.items()},
            "iterations_per_restart_this_tree (mean, median, max; k >= 4)":
                [round(float(its.mean()), 1), float(np.median(its)), int(its.max())] if len(its) else None,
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
