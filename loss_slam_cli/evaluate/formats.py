"""Trajectory text formats `eval` reads: TUM, KITTI and EuRoC, read the way evo reads them, and a guess.

- TUM: `t tx ty tz qx qy qz qw`, space-separated, seconds.
- KITTI: 12 numbers a line, the first three rows of T_world_cam row by row; no timestamps, so pose i gets the
  stamp i (seconds) and two KITTI files match pose by pose, as `evo_ape kitti` compares them.
- EuRoC (`state_groundtruth_estimate0/data.csv`): comma-separated, `#timestamp [ns], p_x, p_y, p_z, q_w, q_x,
  q_y, q_z, ...` (at least 8 columns); stamps / 1e9 as evo does.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.input_files import read_text
from loss_slam_cli.trajectory import Trajectory, parse_tum
from loss_slam_cli.transforms import poses_to_tq

FORMATS = ("auto", "tum", "kitti", "euroc")


def _rows(text: str, delimiter: str | None) -> list[tuple[int, list[str]]]:
    out = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = line.split(delimiter) if delimiter else line.split()
        out.append((lineno, [f.strip() for f in fields]))
    return out


def _numbers(rows: list[tuple[int, list[str]]], source: Path, min_columns: int, exact: bool) -> np.ndarray:
    if not rows:
        raise InputError(source, "no poses in the file")
    values = []
    for lineno, fields in rows:
        if len(fields) < min_columns or (exact and len(fields) != min_columns):
            want = f"{min_columns}" if exact else f"at least {min_columns}"
            raise InputError(source, f"line {lineno}: expected {want} columns, got {len(fields)}")
        try:
            numbers = [float(f) for f in fields]
        except ValueError:
            raise InputError(source, f"line {lineno}: non-numeric value in {' '.join(fields)!r}") from None
        if not all(math.isfinite(v) for v in numbers):
            raise InputError(source, f"line {lineno}: NaN or infinite value")
        values.append(numbers)
    return np.array(values, dtype=np.float64)


def parse_kitti(text: str, source: Path) -> Trajectory:
    data = _numbers(_rows(text, None), source, 12, exact=True)
    poses = np.tile(np.eye(4), (len(data), 1, 1))
    poses[:, :3, :] = data.reshape(-1, 3, 4)
    translations, quaternions = poses_to_tq(poses)
    return Trajectory(np.arange(len(data), dtype=np.float64), translations, quaternions)


def parse_euroc(text: str, source: Path) -> Trajectory:
    data = _numbers(_rows(text, ","), source, 8, exact=False)
    stamps = np.divide(data[:, 0], 1e9)
    bad = np.nonzero(np.diff(stamps) < 0)[0]
    if len(bad):
        raise InputError(source, f"timestamps are not sorted (pose {bad[0] + 2} is earlier than pose {bad[0] + 1})")
    wxyz = data[:, 4:8]
    norms = np.linalg.norm(wxyz, axis=1, keepdims=True)
    if np.any(norms < 1e-12):
        raise InputError(source, f"pose {int(np.argmin(norms)) + 1}: zero quaternion")
    xyzw = wxyz[:, [1, 2, 3, 0]] / norms
    return Trajectory(stamps, data[:, 1:4], xyzw)


def _looks_like_euroc(text: str, first: list[str]) -> bool:
    """A '#timestamp' header, or a first stamp in integer nanoseconds (> 1e12)."""
    header = next((line for line in text.splitlines() if line.strip()), "")
    if header.lstrip("# ").lower().startswith("timestamp"):
        return True
    stamp = first[0].strip()
    return stamp.isdigit() and int(stamp) > 1e12


def guess_format(text: str, source: Path) -> str:
    """tum | kitti | euroc from the first data line, or an InputError that says what each format looks like."""
    rows = _rows(text, None)
    if not rows:
        raise InputError(source, "no poses in the file")
    lineno, fields = rows[0]
    line = " ".join(fields)
    commas = [f for f in line.split(",")]
    if len(commas) >= 8 and _looks_like_euroc(text, commas):
        return "euroc"
    if len(fields) == 8:
        return "tum"
    if len(fields) == 12:
        return "kitti"
    if len(commas) > 1:
        problem = (
            f"{len(commas)} comma-separated columns, but no '#timestamp' header and no nanosecond stamps: "
            "not an EuRoC CSV (TUM files are space-separated); if it is EuRoC, say --est-format / --ref-format euroc"
        )
    else:
        problem = (
            f"{len(fields)} columns: expected 8 space-separated for TUM (t tx ty tz qx qy qz qw) or 12 for KITTI "
            "(a 3x4 pose), or an EuRoC CSV (t[ns], p xyz, q wxyz, ...); choose with --est-format / --ref-format"
        )
    raise InputError(source, f"line {lineno}: {problem}")


def read_trajectory_file(path: str | Path, fmt: str = "auto") -> tuple[Trajectory, str]:
    """(trajectory, the format it was read as) of a TUM, KITTI or EuRoC file."""
    path = Path(path)
    if fmt not in FORMATS:
        raise UsageError(f"unknown trajectory format '{fmt}' (choose from {', '.join(FORMATS)})")
    text = read_text(path)
    if fmt == "auto":
        fmt = guess_format(text, path)
    parser = {"tum": parse_tum, "kitti": parse_kitti, "euroc": parse_euroc}[fmt]
    return parser(text, path), fmt
