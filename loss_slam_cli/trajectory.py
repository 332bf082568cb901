"""Timestamped trajectories and the TUM trajectory file format.

A TUM line is `t tx ty tz qx qy qz qw`: single spaces (timestamps with 6 decimals, like the TUM benchmark, values with 9), 8 columns, quaternion last with w last,
comments are lines starting with `#` at column 0. This is what evo reads and writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from loss_slam_cli.atomic import write_text_atomic
from loss_slam_cli.errors import InputError
from loss_slam_cli.input_files import read_text
from loss_slam_cli.transforms import poses_to_tq, tq_to_poses


@dataclass
class Trajectory:
    """N poses T_world_body with timestamps (seconds). Quaternions are unit, (x, y, z, w)."""

    timestamps: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray

    def __post_init__(self) -> None:
        self.timestamps = np.asarray(self.timestamps, dtype=np.float64).reshape(-1)
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        self.quaternions = np.asarray(self.quaternions, dtype=np.float64).reshape(-1, 4)
        n = len(self.timestamps)
        if len(self.positions) != n or len(self.quaternions) != n:
            raise ValueError("timestamps, positions and quaternions differ in length")

    def __len__(self) -> int:
        return len(self.timestamps)

    @classmethod
    def from_poses(cls, timestamps: np.ndarray, poses: np.ndarray) -> "Trajectory":
        t, q = poses_to_tq(poses)
        return cls(np.asarray(timestamps, dtype=np.float64), t, q)

    def poses(self) -> np.ndarray:
        """(N,4,4) homogeneous T_world_body."""
        return tq_to_poses(self.positions, self.quaternions)

    def subset(self, indices: np.ndarray) -> "Trajectory":
        idx = np.asarray(indices)
        return Trajectory(self.timestamps[idx], self.positions[idx], self.quaternions[idx])


def parse_tum(text: str, source: str | Path = "<string>") -> Trajectory:
    """Parse TUM trajectory text; errors name the source and the line."""
    rows: list[list[float]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        fields = line.split(" ")
        if len(fields) != 8:
            hint = " (comma-separated?)" if "," in line else ""
            raise InputError(
                source,
                f"line {lineno}: expected 8 space-separated columns "
                f"'t tx ty tz qx qy qz qw', got {len(line.split())}{hint}",
            )
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise InputError(source, f"line {lineno}: non-numeric value in {line.strip()!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise InputError(source, f"line {lineno}: NaN or infinite value")
        norm = math.sqrt(sum(v * v for v in values[4:8]))
        if norm < 1e-12:
            raise InputError(source, f"line {lineno}: zero quaternion")
        rows.append(values)
    if not rows:
        raise InputError(source, "no poses in the file")
    data = np.array(rows, dtype=np.float64)
    stamps = data[:, 0]
    bad = np.nonzero(np.diff(stamps) < 0)[0]
    if len(bad):
        raise InputError(source, f"timestamps are not sorted (pose {bad[0] + 2} is earlier than pose {bad[0] + 1})")
    quats = data[:, 4:8] / np.linalg.norm(data[:, 4:8], axis=1, keepdims=True)
    return Trajectory(stamps, data[:, 1:4], quats)


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory file."""
    path = Path(path)
    return parse_tum(read_text(path), path)


def format_tum(trajectory: Trajectory, header: str | None = None) -> str:
    lines = []
    if header:
        lines.extend("# " + h for h in header.splitlines())
    q = trajectory.quaternions / np.linalg.norm(trajectory.quaternions, axis=1, keepdims=True)
    for t, p, qq in zip(trajectory.timestamps, trajectory.positions, q):
        lines.append(
            f"{t:.6f} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} {qq[0]:.9f} {qq[1]:.9f} {qq[2]:.9f} {qq[3]:.9f}"
        )
    return "\n".join(lines) + "\n"


def write_tum(path: str | Path, trajectory: Trajectory, header: str | None = None) -> None:
    """Write a TUM trajectory file atomically."""
    write_text_atomic(path, format_tum(trajectory, header))
