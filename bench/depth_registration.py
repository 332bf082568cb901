"""Benchmark: depth registration (datasets/depth_registration.py), its accuracy on sim views and its speed.

    python bench/depth_registration.py        # writes bench/results/depth_registration.json

Worlds 701-703 (used by no test or default). A Kinect-like rig: the depth camera 2.5 cm right of the colour
camera, turned 1.5 deg about y and 0.5 deg about x, with 0.9 x the colour's focal length. Per view, the
noise-free depth of both cameras (sim/render.py `cast`); the depth camera's registered into the colour
camera is compared with the colour camera's own where both are defined: the share within 0.75 px of the
surface's depth gradient + 1 mm (a point lands up to half a pixel off a pixel centre), the median error on
surfaces facing the camera (gradient under 5 mm per pixel), the coverage. Speed: the median over repeats of
one frame's registration at 320x240 and 640x480 (the per-camera projection made once before, as the reader
does), wall clock and this process's CPU time (the machine is shared).
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import numpy as np
from machine_info import machine_info
from scipy.spatial.transform import Rotation

from loss_slam_cli.atomic import write_text_atomic
from loss_slam_cli.config import SimConfig
from loss_slam_cli.datasets.depth_registration import DepthRegistration, register_depth
from loss_slam_cli.sim.generate import robot_trajectory
from loss_slam_cli.sim.render import cast, default_intrinsics
from loss_slam_cli.sim.world import make_world
from loss_slam_cli.transforms import pose_matrix

SEEDS, VIEWS, REPEATS = (701, 702, 703), 4, 5
T_COLOR_DEPTH = pose_matrix(np.array([0.025, 0.002, -0.003]), Rotation.from_euler("yx", [1.5, 0.5], degrees=True).as_quat())


def depth_K(K: np.ndarray) -> np.ndarray:
    out = K.copy()
    out[0, 0] *= 0.9
    out[1, 1] *= 0.9
    return out


def accuracy(registered: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    gy, gx = np.gradient(truth.astype(np.float64))
    both = np.isfinite(registered) & np.isfinite(truth) & np.isfinite(gx) & np.isfinite(gy)
    err = np.abs(registered - truth)[both]
    gradient = (np.abs(gx) + np.abs(gy))[both]
    flat = gradient < 0.005
    return {"coverage": float(both.mean()), "within_bound": float(np.mean(err <= 0.75 * gradient + 0.001)),
            "median_error_m_facing": float(np.median(err[flat])) if flat.any() else float("nan")}


def views(seed: int, width: int, height: int):
    world = make_world(seed, 12)
    K = default_intrinsics(width, height)
    poses = robot_trajectory(world, SimConfig(seed=seed, frames=40, loops=1, objects=12)).poses()[:: 40 // VIEWS]
    for T in poses:
        yield K, cast(world, T, K, width, height).z, cast(world, T @ T_COLOR_DEPTH, depth_K(K), width, height).z


def speed(width: int, height: int) -> dict[str, float]:
    K, _, z_depth = next(views(SEEDS[0], width, height))
    registration = DepthRegistration(depth_K(K), T_COLOR_DEPTH, K, "bench")
    registration(z_depth, (width, height))  # the per-camera projection, made once as a reader does
    walls, cpus = [], []
    for _ in range(REPEATS):
        w, c = time.perf_counter(), time.process_time()
        registration(z_depth, (width, height))
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return {"median_ms": statistics.median(walls) * 1e3, "median_cpu_ms": statistics.median(cpus) * 1e3,
            "frames_per_second": 1.0 / statistics.median(walls)}


def main() -> None:
    result = {"machine": machine_info(), "rig": "2.5 cm, 1.6 deg, depth focal 0.9 x colour", "seeds": list(SEEDS)}
    per_view = [accuracy(register_depth(zd, depth_K(K), T_COLOR_DEPTH, K, (320, 240)), zc)
                for seed in SEEDS for K, zc, zd in views(seed, 320, 240)]
    result["accuracy_320x240"] = {k: statistics.median(v[k] for v in per_view) for k in per_view[0]}
    result["accuracy_320x240"]["within_bound_worst_view"] = min(v["within_bound"] for v in per_view)
    result["speed"] = {f"{w}x{h}": speed(w, h) for w, h in ((320, 240), (640, 480))}
    out = Path(__file__).parent / "results" / "depth_registration.json"
    write_text_atomic(out, json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "machine"}, indent=1))


if __name__ == "__main__":
    main()
