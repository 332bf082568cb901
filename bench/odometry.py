"""Odometry benchmarks: RGB-D VO frames/s (320x240, 640x480), VO drift per metre on 30 Hz sim drives,
TF lookup cost per keyframe. Speed seed 501, drift seeds 5104-5106 (held out since session 3) and 5121-5126
(fresh in session 4), TF 504 (used by no test or default; the VO's settings were chosen on 5101-5103 and
5111-5115). Frames/s are wall-clock medians of repeats and, load-robust, 1 / the CPU time (time.process_time,
all threads) per frame; the previous settings (session 3: no image smoothing, OpenCV's normals) run in the same
process for the ratio. Writes bench/results/odometry.json.

    python bench/odometry.py [--drift-seeds 5104,5105,5106,5121,...] [--frames 240]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
from machine_info import machine_info

from loss_slam_cli.config import SimConfig
from loss_slam_cli.datasets.tf_tree import TfBuffer
from loss_slam_cli.odometry.rgbd import RgbdOdometry, VoParams
from loss_slam_cli.odometry.rgbd_noise import keyframe_step_covariance, step_sigmas
from loss_slam_cli.sim.generate import render_params, robot_trajectory
from loss_slam_cli.sim.keyframes import render_keyframe
from loss_slam_cli.sim.render import default_intrinsics
from loss_slam_cli.sim.world import make_world
from loss_slam_cli.transforms import invert
from scipy.spatial.transform import Rotation

RESULTS = Path(__file__).parent / "results" / "odometry.json"


def _drive(seed: int, frames: int, width: int, height: int, drive: float):
    cfg = SimConfig(seed=seed, frames=frames, loops=1, drive=drive, rate=30.0, width=width, height=height, objects=16)
    world = make_world(cfg.seed, cfg.objects)
    gt = robot_trajectory(world, cfg)
    K = default_intrinsics(width, height)
    views = [(float(t),) + render_keyframe(world, T, K, width, height, seed, i, render_params(cfg))[:2]
             for i, (t, T) in enumerate(zip(gt.timestamps, gt.poses()))]
    return views, gt, K


# the settings before this benchmark's VO changes (OpenCV's defaults), measured in the same run for the ratio
OPENCV_DEFAULTS = VoParams(min_gradient=10.0, iterations=(7, 7, 7, 10), image_smoothing=0.0, own_normals=False)
# session 3's settings: the grey image as it is and OpenCV's own ICP normals
PREVIOUS = VoParams(image_smoothing=0.0, own_normals=False)
HELD_OUT, FRESH = "5104,5105,5106", "5121,5122,5123,5124,5125,5126"
KEYFRAME_FRAMES = 6  # a 30 Hz drive keeps every 6th frame as a keyframe (5 Hz)


def frames_per_second(seed: int, width: int, height: int, frames: int, settings: dict[str, VoParams],
                      repeats: int = 3) -> dict:
    """Frames/s of each named setting on the same rendered frames, their repeats interleaved (a load that
    changes during the run then weighs on all of them alike)."""
    views, _, K = _drive(seed, frames, width, height, drive=frames / 1800)
    rates: dict[str, list[float]] = {name: [] for name in settings}
    cpu: dict[str, list[float]] = {name: [] for name in settings}
    for _ in range(repeats):
        for name, params in settings.items():
            t0 = time.process_time()
            result = RgbdOdometry(K, params).run(iter(views))
            cpu[name].append((time.process_time() - t0) / result.frames)
            rates[name].append(result.frames / result.seconds)
    return {name: {"width": width, "height": height, "frames": frames, "seed": seed,
                   "register_width": params.register_width,
                   "frames_per_second_median": statistics.median(rates[name]), "frames_per_second_runs": rates[name],
                   "cpu_seconds_per_frame_median": statistics.median(cpu[name]),
                   "frames_per_cpu_second": 1 / statistics.median(cpu[name]),
                   "load_average_1min": round(os.getloadavg()[0], 2)} for name, params in settings.items()}


def _keyframe_step_errors(G: np.ndarray, O: np.ndarray, n: int) -> tuple[float, float]:
    """RMS per axis of the error of n-frame steps: (translation m, rotation rad)."""
    E = np.array([invert(invert(G[i]) @ G[i + n]) @ invert(O[i]) @ O[i + n] for i in range(0, len(G) - n, n)])
    return float(np.sqrt(np.mean(E[:, :3, 3] ** 2))), float(np.sqrt(np.mean(Rotation.from_matrix(E[:, :3, :3]).as_rotvec() ** 2)))


def _drift_of(views: list, gt, K: np.ndarray, params: VoParams) -> dict:
    result = RgbdOdometry(K, params).run(iter(views))
    G, O = gt.poses(), result.trajectory.poses()
    A = G[0] @ invert(O[0]) @ O
    path = float(np.sum(np.linalg.norm(np.diff(G[:, :3, 3], axis=0), axis=1)))
    end = float(np.linalg.norm(A[-1, :3, 3] - G[-1, :3, 3]))
    rmse = float(np.sqrt(np.mean(np.sum((A[:, :3, 3] - G[:, :3, 3]) ** 2, axis=1))))
    step_t, step_r = _keyframe_step_errors(G, O, KEYFRAME_FRAMES)
    return {"path_m": path, "end_drift_m": end, "drift_per_metre": end / path, "anchored_rmse_m": rmse,
            "fallbacks": result.fallbacks, "keyframe_step_error_translation_m": step_t,
            "keyframe_step_error_rotation_rad": step_r}


def drift(seed: int, frames: int) -> dict:
    views, gt, K = _drive(seed, frames, 320, 240, drive=frames / 1800)
    return {"seed": seed, "frames": frames, **_drift_of(views, gt, K, VoParams()),
            "previous_settings": _drift_of(views, gt, K, PREVIOUS),
            "opencv_defaults": _drift_of(views, gt, K, OPENCV_DEFAULTS)}


def stated_keyframe_sigmas() -> dict:
    rotation, translation = step_sigmas(keyframe_step_covariance([], np.arange(KEYFRAME_FRAMES + 1.0), np.array([0.0, KEYFRAME_FRAMES]), 1.0))
    return {"translation_m": translation, "rotation_rad": rotation}


def tf_lookup_cost(samples: int = 30_000, keyframes: int = 3_000) -> dict:
    """A 10-minute 50 Hz odom -> base_link plus a two-edge static mount: one keyframe, and all at once."""
    rng = np.random.default_rng(504)
    buf = TfBuffer()
    stamps = np.arange(samples) / 50.0
    for t in stamps:
        q = rng.normal(size=4)
        buf.add("odom", "base_link", float(t), rng.normal(size=3).tolist(), (q / np.linalg.norm(q)).tolist(), False)
    buf.add("base_link", "camera_link", 0.0, [0.1, 0, 0.3], [0, 0, 0, 1], True)
    buf.add("camera_link", "optical", 0.0, [0, 0, 0], [-0.5, 0.5, -0.5, 0.5], True)
    buf.lookup("odom", "optical", 1.0)  # sorts the samples once
    query = rng.uniform(stamps[0], stamps[-1], keyframes)
    one = []
    for t in query[:500]:
        t0 = time.perf_counter()
        buf.lookup("odom", "optical", float(t))
        one.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    buf.lookup_where("odom", "optical", query)
    batch = time.perf_counter() - t0
    return {"tf_samples": samples, "chain": buf.describe_chain("odom", "optical"),
            "single_lookup_us_median": statistics.median(one) * 1e6,
            "batched_us_per_keyframe": batch / keyframes * 1e6, "keyframes_batched": keyframes}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--drift-seeds", default=f"{HELD_OUT},{FRESH}")
    parser.add_argument("--frames", type=int, default=240)
    parser.add_argument("--jobs", type=int, default=1, help="processes for the drift seeds (after the speed runs)")
    args = parser.parse_args()
    info = machine_info()
    out = {"machine": info, "tf_lookup": tf_lookup_cost()}
    print(json.dumps(out["tf_lookup"]), flush=True)
    small = frames_per_second(501, 320, 240, 60, {"new": VoParams(), "previous": PREVIOUS})
    large = frames_per_second(501, 640, 480, 30, {"new": VoParams(), "previous": PREVIOUS,
                                                  "half_size": replace(VoParams(), register_width=320)})
    out["vo_speed"] = [small["new"], large["new"], large["half_size"]]
    out["vo_speed_previous_settings"] = [small["previous"], large["previous"]]
    out["vo_speed_cpu_ratio_new_over_previous"] = [
        run["new"]["cpu_seconds_per_frame_median"] / run["previous"]["cpu_seconds_per_frame_median"] for run in (small, large)]
    out["vo_speed_wall_ratio_new_over_previous"] = [
        run["new"]["frames_per_second_median"] / run["previous"]["frames_per_second_median"] for run in (small, large)]
    print(json.dumps(out["vo_speed"]), json.dumps(out["vo_speed_previous_settings"]), flush=True)
    seeds = [int(s) for s in args.drift_seeds.split(",")]
    with ProcessPoolExecutor(args.jobs) as pool:
        out["vo_drift"] = list(pool.map(drift, seeds, [args.frames] * len(seeds)))
    out["vo_stated_keyframe_step_sigmas"] = stated_keyframe_sigmas()
    print(json.dumps(out["vo_drift"]), flush=True)
    out["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
