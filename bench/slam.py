"""Benchmark: the slam back end on a 1,800-keyframe, 20-object sim world with oracle detections.

    python bench/slam.py                 # writes bench/results/slam.json
    python bench/slam.py --quick         # 600 keyframes, 1 repeat, 1 seed (a smoke run)

Measured, in one run so that ratios compare like with like on a shared machine:
- speed of each back end (ML, MM, EM, geometric-only EM) at odometry noise x3: each run is a fresh
  subprocess reading the detections file (as `loss-slam slam` does), so its peak RSS is its own; keyframes/s
  of the keyframe loop (wall clock and per CPU-second of the process), median per-keyframe time, mean of
  the last 10 % of keyframes over the first 10 %; medians over REPEATS runs;
- the same in an ambiguous setting (no latent gate, loose measurement noise) where most detections get
  several hypotheses, so that the mixture factors are exercised (ML, MM, EM; one run each);
- a cProfile of one ambiguous EM run (top functions by own time);
- the noise sweep (experiment.noise_sweep): multipliers 1..5 x seeds, APE RMSE unaligned and SE(3), DA
  precision / recall, and the goals (EM APE <= 0.3 x odometry at every multiplier, open-set better than
  geometric-only, DA precision >= 0.98); and a smaller sweep (multipliers 1, 3, 5, one seed) with the
  ambiguous measurement model, where the latent gate has work to do.
Goals for speed: ML >= 200 keyframes/s, EM >= 50 keyframes/s on 2 cores, last/first 10 % <= 2x, RSS <= 400 MB.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from loss_slam_cli.atomic import write_text_atomic
from machine_info import machine_info
from loss_slam_cli.config import SimConfig, SlamConfig
from loss_slam_cli.detections import read_detections, write_detections
from loss_slam_cli.sim.generate import robot_trajectory
from loss_slam_cli.sim.oracle import DEFAULT_LATENT_DIM, oracle_detections, oracle_header
from loss_slam_cli.sim.render import default_intrinsics
from loss_slam_cli.sim.world import make_world
from loss_slam_cli.trajectory import read_tum, write_tum

WIDTH, HEIGHT = 320, 240
SPEED_MULTIPLIER = 3.0
# name -> (backend, geometric_only, [slam] overrides). "ambiguous-*": no latent gate and a deliberately loose
# measurement model (30 px, 0.3 m), so that many detections have several hypotheses: the mixture factors'
# cost and their benefit show only there (with the default gates every oracle detection has one hypothesis).
AMBIGUOUS = {"pixel_sigma": 30.0, "range_sigma": 0.3}
VARIANTS = {
    "ml": ("ml", False, {}),
    "mm": ("mm", False, {}),
    "em": ("em", False, {}),
    "em-geometric": ("em", True, {}),
    "ambiguous-ml": ("ml", True, AMBIGUOUS),
    "ambiguous-mm": ("mm", True, AMBIGUOUS),
    "ambiguous-em": ("em", True, AMBIGUOUS),
}
RESULTS = Path(__file__).resolve().parent / "results" / "slam.json"




def make_inputs(folder: Path, frames: int, objects: int, seed: int) -> tuple[Path, Path]:
    """The world's ground truth and oracle detections (geometric visibility: no rendering needed)."""
    world = make_world(seed, objects)
    gt = robot_trajectory(world, SimConfig(seed=seed, frames=frames, objects=objects))
    K = default_intrinsics(WIDTH, HEIGHT)
    dets = oracle_detections(world.objects, gt.timestamps, gt.poses(), K, (WIDTH, HEIGHT), seed=seed, max_range=6.0)
    det_path, gt_path = folder / "detections_oracle.jsonl", folder / "groundtruth.txt"
    write_detections(det_path, dets, DEFAULT_LATENT_DIM, "oracle", **oracle_header(K))
    write_tum(gt_path, gt)
    return det_path, gt_path


def single_run(det_path: Path, gt_path: Path, variant: str, multiplier: float, seed: int) -> dict:
    """One back-end run in this process (called in a fresh subprocess by `speed`)."""
    import dataclasses

    from loss_slam_cli.pipeline.accuracy import ape_rmse
    from loss_slam_cli.slam.da_quality import association_quality
    from loss_slam_cli.pipeline.backend_loop import run_backend
    from loss_slam_cli.odometry.keyframes import OdometrySpec, keyframe_odometry
    from loss_slam_cli.pipeline.report import peak_rss_mb, timing_summary
    from loss_slam_cli.pipeline.slam_run import focal_length, slam_params

    dets = read_detections(det_path)
    gt = read_tum(gt_path)
    backend, geometric, overrides = VARIANTS[variant]
    cfg = dataclasses.replace(SlamConfig(), backend=backend, geometric_only=geometric, **overrides)
    stamps = np.array([f.timestamp for f in dets.frames])
    odo = keyframe_odometry(OdometrySpec("noisy-gt", multiplier=multiplier, seed=seed), stamps, dataset_odometry=None,
                            groundtruth=gt, sigma_rotation=0, sigma_translation=0, noisy_gt_base_std=0.001, max_gap=1.0)
    params = slam_params(cfg, focal_length(cfg, dets, None), dets.header)
    t0, c0 = time.perf_counter(), time.process_time()
    result = run_backend(dets.frames, odo, params, dets.latent_dim)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    timing = timing_summary(result, wall)
    quality = association_quality((o.landmark, o.gt_object_id) for o in result.observations) or {}
    return {
        "keyframes": len(result.keyframe_frame_indices),
        "loop_wall_s": wall,
        "loop_cpu_s": cpu,
        "keyframes_per_second": timing["keyframes_per_second"],
        "keyframes_per_cpu_second": len(result.keyframe_frame_indices) / cpu,
        "per_keyframe_ms": timing["per_keyframe_ms"],
        "per_keyframe_cpu_ms": timing["per_keyframe_cpu_ms"],
        "stage_seconds": result.stage_seconds,
        "peak_rss_mb": peak_rss_mb(),
        "landmarks": len(result.landmarks),
        "mixtures": result.association_counts()["mixture"],
        "ape_unaligned_m": ape_rmse(gt, result.trajectory, False),
        "odometry_ape_unaligned_m": ape_rmse(gt, result.odometry, False),
        "da_precision": quality.get("precision"),
        "da_recall": quality.get("recall"),
    }


def speed(det_path: Path, gt_path: Path, repeats: int) -> dict:
    out = {}
    for name in VARIANTS:
        runs = []
        for r in range(1 if name.startswith("ambiguous") else repeats):
            cmd = [sys.executable, __file__, "--single", name, "--detections", str(det_path), "--gt", str(gt_path),
                   "--multiplier", str(SPEED_MULTIPLIER), "--seed", "0"]
            proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
            runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
            print(f"  {name} run {r + 1}/{repeats}: {runs[-1]['keyframes_per_second']:.0f} kf/s", flush=True)
        def med(*path: str) -> float:
            values = []
            for x in runs:
                for p in path:
                    x = x[p]
                values.append(x)
            return statistics.median(values)

        out[name] = {
            "keyframes_per_second_median": med("keyframes_per_second"),
            "keyframes_per_cpu_second_median": med("keyframes_per_cpu_second"),
            "per_keyframe_ms_median": med("per_keyframe_ms", "median"),
            "last_over_first_wall_median": med("per_keyframe_ms", "last_over_first"),
            "first_10pct_cpu_ms_median": med("per_keyframe_cpu_ms", "first_10pct_mean"),
            "last_10pct_cpu_ms_median": med("per_keyframe_cpu_ms", "last_10pct_mean"),
            "last_over_first_cpu_median": med("per_keyframe_cpu_ms", "last_over_first"),
            "peak_rss_mb_max": max(x["peak_rss_mb"] for x in runs),
            "mixtures": runs[0]["mixtures"],
            "ape_unaligned_m": runs[0]["ape_unaligned_m"],
            "da_precision": runs[0]["da_precision"],
            "da_recall": runs[0]["da_recall"],
            "runs": runs,
        }
    return out


def profile_ambiguous_em(det_path: Path, gt_path: Path) -> list[dict]:
    prof = cProfile.Profile()
    prof.enable()
    single_run(det_path, gt_path, "ambiguous-em", SPEED_MULTIPLIER, 0)
    prof.disable()
    stats = pstats.Stats(prof)
    rows = []
    for (file, line, fn), (cc, nc, tt, ct, _) in sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:15]:
        rows.append({"function": f"{Path(file).name}:{line}({fn})", "calls": nc, "own_s": round(tt, 3), "cumulative_s": round(ct, 3)})
    return rows


def sweep(det_path: Path, gt_path: Path, multipliers: list[float], seeds: int, overrides: dict | None = None,
          variants: tuple[str, ...] = ("odometry", "geometric", "ml", "mm", "em")) -> dict:
    import dataclasses

    from loss_slam_cli.pipeline.experiment import noise_sweep, summarise
    from loss_slam_cli.pipeline.slam_run import focal_length

    dets = read_detections(det_path)
    gt = read_tum(gt_path)
    cfg = dataclasses.replace(SlamConfig(), **(overrides or {}))
    done = [0]

    def tick(label: str) -> None:
        done[0] += 1
        print(f"  sweep {done[0]}: {label}", flush=True)

    cells = noise_sweep(dets, gt, cfg, focal_length(cfg, dets, None), multipliers, list(range(seeds)), variants, progress=tick)
    summary = summarise(cells)
    open_set = [v for v in ("ml", "mm", "em") if v in summary]
    em, odo, geo = summary["em"], summary["odometry"], summary["geometric"]
    goals = {
        "em_ape_ratio_max": max(s["ratio_to_odometry"] for s in em.values()),
        "em_ape_le_0.3x_odometry_every_multiplier": all(s["ratio_to_odometry"] <= 0.3 for s in em.values()),
        "open_set_better_than_geometric_every_multiplier": all(
            summary[v][m]["ape_unaligned_mean_m"] < geo[m]["ape_unaligned_mean_m"] for v in open_set for m in em
        ),
        "open_set_equal_to_geometric_every_multiplier": all(
            abs(summary[v][m]["ape_unaligned_mean_m"] - geo[m]["ape_unaligned_mean_m"]) < 1e-4 for v in open_set for m in em
        ),
        "da_precision_min_open_set": min(summary[v][m]["da_precision"] for v in open_set for m in em),
        "da_precision_min_geometric": min(s["da_precision"] for s in geo.values()),
        "da_precision_ge_0.98": all(summary[v][m]["da_precision"] >= 0.98 for v in open_set for m in em),
        "odometry_ape_m": {m: s["ape_unaligned_mean_m"] for m, s in odo.items()},
    }
    return {"multipliers": multipliers, "seeds": seeds, "slam_overrides": overrides or {}, "summary": summary, "goals": goals}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1800)
    ap.add_argument("--objects", type=int, default=20)
    ap.add_argument("--world-seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--single")
    ap.add_argument("--detections", type=Path)
    ap.add_argument("--gt", type=Path)
    ap.add_argument("--multiplier", type=float, default=SPEED_MULTIPLIER)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.single:
        print(json.dumps(single_run(args.detections, args.gt, args.single, args.multiplier, args.seed)))
        return
    if args.quick:
        args.frames, args.repeats, args.seeds = 600, 1, 1
    info = machine_info()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        det_path, gt_path = make_inputs(Path(tmp), args.frames, args.objects, args.world_seed)
        n_dets = sum(len(f.objects) for f in read_detections(det_path).frames)
        print(f"world: {args.frames} keyframes, {args.objects} objects, {n_dets} oracle detections "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
        print("speed:", flush=True)
        speeds = speed(det_path, gt_path, args.repeats)
        print("profile (ambiguous EM):", flush=True)
        profile = profile_ambiguous_em(det_path, gt_path)
        print("noise sweep:", flush=True)
        noise = sweep(det_path, gt_path, [1.0, 2.0, 3.0, 4.0, 5.0], args.seeds)
        print("noise sweep, ambiguous (loose measurement model):", flush=True)
        noise_ambiguous = sweep(det_path, gt_path, [1.0, 3.0, 5.0], 1, AMBIGUOUS, ("odometry", "geometric", "em"))
    goals = {
        "ml_keyframes_per_second_ge_200": speeds["ml"]["keyframes_per_second_median"] >= 200,
        "em_keyframes_per_second_ge_50": speeds["em"]["keyframes_per_second_median"] >= 50,
        "ml_keyframes_per_cpu_second_ge_200": speeds["ml"]["keyframes_per_cpu_second_median"] >= 200,
        "em_keyframes_per_cpu_second_ge_50": speeds["em"]["keyframes_per_cpu_second_median"] >= 50,
        "ambiguous_em_keyframes_per_second_ge_50": speeds["ambiguous-em"]["keyframes_per_second_median"] >= 50,
        "ambiguous_em_keyframes_per_cpu_second_ge_50": speeds["ambiguous-em"]["keyframes_per_cpu_second_median"] >= 50,
        "last_over_first_cpu_le_2x": {k: v["last_over_first_cpu_median"] <= 2.0 for k, v in speeds.items()},
        "last_over_first_wall_le_2x": {k: v["last_over_first_wall_median"] <= 2.0 for k, v in speeds.items()},
        "peak_rss_le_400mb": {k: v["peak_rss_mb_max"] <= 400 for k, v in speeds.items()},
    }
    if hasattr(os, "getloadavg"):
        info["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
    doc = {
        "benchmark": "slam back end on a sim world with oracle detections",
        "machine": info,
        "world": {"keyframes": args.frames, "objects": args.objects, "seed": args.world_seed, "detections": n_dets,
                  "image": [WIDTH, HEIGHT], "rate_hz": 5.0},
        "speed": {"odometry": f"noisy-gt:{SPEED_MULTIPLIER:g}:0", "repeats": args.repeats, "backends": speeds, "goals": goals},
        "profile_ambiguous_em_top_own_time": profile,
        "noise_sweep": noise,
        "noise_sweep_ambiguous": noise_ambiguous,
    }
    write_text_atomic(args.out, json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.out}")
    for k, v in speeds.items():
        print(f"{k:>13}: {v['mixtures']} mixtures, APE {v['ape_unaligned_m']:.3f} m, {v['keyframes_per_second_median']:.0f} kf/s ({v['keyframes_per_cpu_second_median']:.0f} per CPU-s), "
              f"last/first 10 % {v['last_over_first_cpu_median']:.2f}x CPU ({v['last_over_first_wall_median']:.2f}x wall), "
              f"peak RSS {v['peak_rss_mb_max']:.0f} MB")
    print(json.dumps(noise["goals"], indent=1))
    print(json.dumps(noise_ambiguous["goals"], indent=1))


if __name__ == "__main__":
    main()
