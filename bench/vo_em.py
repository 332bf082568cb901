"""EM on top of the built-in RGB-D odometry, against the odometry alone: SE(3)-aligned APE on 30 Hz sim drives of
the shape of tests/test_odometry_rgbd.py (300 frames, drive 0.15, 16 objects, oracle detections), and the
measurement of the VO's stated noise model (odometry/rgbd_noise.py).

    python bench/vo_em.py measure --seeds 5131,5132,5133,5134,5135        # the VO's keyframe-step errors
    python bench/vo_em.py compare --seeds 5131,5132,5133,5134,5135 --name tuning
    python bench/vo_em.py compare --seeds 41,5141,5142,5143,5144,5145 --name report  # VO vs EM

Each seed's world is made once in --cache (`loss-slam sim`'s generate, odometry.txt removed: a TUM folder with no
odometry) and run once through `loss-slam slam WORLD --backend em --detections oracle` (the test's command, rgbd
odometry); its odometry.tum (the VO at the keyframes) then goes through the back end alone with the stated
model and the ones compared (the old diagonal one, the full one without the bias inflation), as `slam` does
for a run without fallback frames. `measure` gives the per-frame second moment of the keyframe-step errors (bias included) and how the
error of n-step windows grows against n independent steps. Writes bench/results/vo_em_<mode or --name>.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from machine_info import machine_info

from loss_slam_cli.config import SimConfig, SlamConfig
from loss_slam_cli.detections import read_detections
from loss_slam_cli.keyframe_odometry import KeyframeOdometry
from loss_slam_cli.odometry.rgbd_noise import (BIAS_INFLATION, FRAME_SECOND_MOMENT, WINDOW, keyframe_step_covariance,
                                                step_sigmas)
from loss_slam_cli.pipeline.accuracy import ape_summary
from loss_slam_cli.pipeline.backend_loop import run_backend
from loss_slam_cli.pipeline.slam_run import slam_params
from loss_slam_cli.sim.generate import generate
from loss_slam_cli.trajectory import Trajectory, read_tum
from loss_slam_cli.transforms import invert
from scipy.spatial.transform import Rotation

RESULTS = Path(__file__).parent / "results"
FRAMES_PER_KEYFRAME = 6  # 30 Hz frames, 5 Hz keyframes
OLD_FRAME_SIGMAS = (0.00013, 0.0012)  # rad, m per frame and axis: the diagonal model stated before (docs/odometry.md)


def world_and_run(seed: int, cache: Path) -> tuple[Path, Path]:
    world, run = cache / f"w{seed}", cache / f"r{seed}"
    if not (world / "groundtruth.txt").is_file():
        generate(world, SimConfig(seed=seed, frames=300, loops=1, drive=0.15, rate=30.0, objects=16), force=True)
        (world / "odometry.txt").unlink()
    if not (run / "report.json").is_file():
        subprocess.run([sys.executable, "-m", "loss_slam_cli", "slam", str(world), "--backend", "em", "--detections",
                        "oracle", "--run", str(run), "--no-progress", "--overwrite"], check=True, capture_output=True)
    return world, run


def step_errors(gt: Trajectory, odometry: Trajectory, n: int = 1) -> np.ndarray:
    """Log(T_gt_step^-1 T_odo_step) of every n-keyframe step: (rx, ry, rz, tx, ty, tz), the step's end frame."""
    k = np.searchsorted(gt.timestamps, odometry.timestamps)
    G, O = gt.poses()[k], odometry.poses()
    out = []
    for i in range(len(O) - n):
        E = invert(invert(G[i]) @ G[i + n]) @ (invert(O[i]) @ O[i + n])
        out.append(np.concatenate([Rotation.from_matrix(E[:3, :3]).as_rotvec(), E[:3, 3]]))
    return np.array(out)


def measure(seeds: list[int], cache: Path) -> dict:
    runs = [world_and_run(s, cache) for s in seeds]
    pairs = [(read_tum(w / "groundtruth.txt"), read_tum(r / "odometry.tum")) for w, r in runs]
    E = np.concatenate([step_errors(g, o) for g, o in pairs])
    step = E.T @ E / len(E)
    sd = np.sqrt(np.diag(step))
    windows = {}
    for n in (2, 5, 10, 20, 30):
        En = np.concatenate([step_errors(g, o, n) for g, o in pairs])
        windows[n] = (np.diag(En.T @ En / len(En)) / (n * np.diag(step))).round(2).tolist()
    return {"seeds": seeds, "keyframe_steps": len(E), "frames_per_keyframe": FRAMES_PER_KEYFRAME,
            "frame_second_moment": (step / FRAMES_PER_KEYFRAME).tolist(),
            "keyframe_step_sd": sd.tolist(), "keyframe_step_mean": E.mean(axis=0).tolist(),
            "correlation": (step / np.outer(sd, sd)).round(2).tolist(),
            "window_variance_over_n_steps": windows}


def _em(frames, header, odometry: Trajectory, sigmas: tuple[float, float], covariance: np.ndarray | None) -> Trajectory:
    stamps = np.array([f.timestamp for f in frames])
    poses = odometry.poses()[np.searchsorted(odometry.timestamps, stamps)]
    kf = KeyframeOdometry(stamps, poses, np.ones(len(stamps), bool), sigmas[0], sigmas[1], "rgbd", covariance=covariance)
    params = slam_params(SlamConfig(backend="em"), float(np.mean(header["intrinsics"][:2])), header)
    return run_backend(frames, kf, params, header["latent_dim"]).trajectory


def compare(seeds: list[int], cache: Path) -> list[dict]:
    """Per seed: the VO, EM with the stated model, and EM with the models compared, all on the run's VO poses."""
    rows = []
    n = FRAMES_PER_KEYFRAME
    old = (OLD_FRAME_SIGMAS[0] * np.sqrt(n), OLD_FRAME_SIGMAS[1] * np.sqrt(n))
    stated = keyframe_step_covariance([], np.arange(n + 1.0), np.array([0.0, n]), 1.0)  # no fallback frame
    models = {"em_se3_m": (step_sigmas(stated), stated), "em_old_diagonal_se3_m": (old, None),
              "em_full_without_bias_inflation_se3_m": (old, FRAME_SECOND_MOMENT * n)}
    for seed in seeds:
        world, run = world_and_run(seed, cache)
        report = json.loads((run / "report.json").read_text())
        gt, odo = read_tum(world / "groundtruth.txt"), read_tum(run / "odometry.tum")
        det = read_detections(world / "detections_oracle.jsonl")
        row = {"seed": seed, "vo_se3_m": report["ape_vs_groundtruth"]["odometry"]["se3_rmse_m"]}
        for name, (sigmas, covariance) in models.items():
            row[name] = ape_summary(gt, _em(det.frames, det.header, odo, sigmas, covariance))["se3_rmse_m"]
        row["em_over_vo"] = row["em_se3_m"] / row["vo_se3_m"]
        row.update(fallbacks=report["odometry_details"]["fallbacks"], landmarks=report["landmarks"],
                   da_precision=(report["da_quality"] or {}).get("precision"))
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("mode", choices=("measure", "compare"))
    parser.add_argument("--seeds", required=True)
    parser.add_argument("--cache", default="/tmp/loss-slam-vo-em")
    parser.add_argument("--name", default="", help="results file bench/results/vo_em_NAME.json (default: the mode)")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    out = {"machine": machine_info(), "load_average_1min_at_start": round(os.getloadavg()[0], 2),
           "stated": {"window": WINDOW, "bias_inflation": BIAS_INFLATION.tolist(),
                      "frame_second_moment": FRAME_SECOND_MOMENT.tolist()}}
    out[args.mode] = measure(seeds, cache) if args.mode == "measure" else compare(seeds, cache)
    out["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"vo_em_{args.name or args.mode}.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
