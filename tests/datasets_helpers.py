"""Small synthetic RGB-D sequences for the dataset tests (made here, never read from shared data)."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from loss_slam_cli.frame import Frame
from loss_slam_cli.trajectory import Trajectory
from loss_slam_cli.transforms import pose_matrix

H, W = 24, 32
K = np.array([[30.5, 0.0, 16.25], [0.0, 31.0, 12.0], [0.0, 0.0, 1.0]])
# TUM keeps microseconds: stamps with 6 decimals survive every format exactly.
T0 = 1305031102.175304

# written name for each writer format
OUTPUT_NAMES = {"tum": "seq_tum", "rosbag1": "seq.bag", "rosbag2": "seq_ros2", "rosbag2-mcap": "seq_ros2_mcap", "mcap": "seq.mcap"}


@dataclass
class Synthetic:
    stamps: np.ndarray
    rgb: list[np.ndarray]
    depth: list[np.ndarray]
    poses: list[np.ndarray]  # per-frame odometry
    groundtruth: Trajectory

    def frames(self, with_odometry: bool = True):
        for i, t in enumerate(self.stamps):
            yield Frame(float(t), self.rgb[i], self.depth[i], K, self.poses[i] if with_odometry else None)


def synthetic(n: int = 6, seed: int = 0, depth_unit: float = 5000.0) -> Synthetic:
    """Random RGB, depth multiples of 1/depth_unit m with NaN holes, random poses."""
    rng = np.random.default_rng(seed)
    stamps = np.round(T0 + 0.2 * np.arange(n) + rng.uniform(0, 0.01, n), 6)
    rgb = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(n)]
    depth = []
    for _ in range(n):
        d = (rng.integers(1, int(min(60000, 9.99 * depth_unit)), (H, W)) / depth_unit).astype(np.float32)  # within max_depth
        d[rng.random((H, W)) < 0.15] = np.nan
        depth.append(d)
    poses = [
        pose_matrix(rng.normal(size=3), Rotation.random(random_state=seed * 1000 + i).as_quat()) for i in range(n)
    ]
    gt_poses = [pose_matrix(rng.normal(size=3), Rotation.random(random_state=seed * 1000 + 500 + i).as_quat()) for i in range(n)]
    return Synthetic(stamps, rgb, depth, poses, Trajectory.from_poses(stamps, np.array(gt_poses)))


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "loss_slam_cli", *args], capture_output=True, text=True, cwd=cwd)
