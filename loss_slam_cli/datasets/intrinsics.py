"""Pinhole intrinsics: the K matrix, the TUM calibration file, the published TUM calibrations.

The calibration file (`calibration.txt` in a TUM folder) holds one line `fx fy cx cy`
(space-separated numbers); lines starting with `#` and blank lines are ignored.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.input_files import read_text

CALIBRATION_FILE = "calibration.txt"
GIVEN_INTRINSICS = "--intrinsics / [dataset] intrinsics"  # where K came from when the user gave it

# Published calibrations of the TUM RGB-D benchmark (RGB camera, fx fy cx cy):
# https://cvg.cit.tum.de/data/datasets/rgbd-dataset/file_formats#intrinsic_camera_calibration_of_the_kinect
PUBLISHED_TUM_INTRINSICS: dict[str, tuple[float, float, float, float]] = {
    "freiburg1": (517.3, 516.5, 318.6, 255.3),
    "freiburg2": (520.9, 521.0, 325.1, 249.7),
    "freiburg3": (535.4, 539.2, 320.1, 247.6),
}


def intrinsics_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """3x3 float64 K without skew."""
    values = (fx, fy, cx, cy)
    if not all(math.isfinite(v) for v in values) or fx <= 0 or fy <= 0:
        raise ValueError(f"invalid intrinsics fx={fx} fy={fy} cx={cx} cy={cy}")
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)


def rescaled_intrinsics(K: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """K of the same camera's image resampled by sx along its columns and sy along its rows (same field of
    view, pixel centres kept: u' = (u + 0.5) * sx - 0.5)."""
    out = np.array(K, dtype=np.float64)
    out[0, :2] *= sx
    out[1, :2] *= sy
    out[0, 2] = (out[0, 2] + 0.5) * sx - 0.5
    out[1, 2] = (out[1, 2] + 0.5) * sy - 0.5
    return out


def intrinsics_from_values(values: list[float], what: str = "--intrinsics") -> np.ndarray:
    """K from a user-given [fx, fy, cx, cy] (the `--intrinsics` option or the config)."""
    if len(values) != 4:
        raise UsageError(f"{what} needs 4 numbers fx,fy,cx,cy, got {len(values)}")
    try:
        return intrinsics_matrix(*(float(v) for v in values))
    except ValueError as exc:
        raise UsageError(f"{what}: {exc}") from None


def parse_intrinsics_option(text: str) -> list[float]:
    """'fx,fy,cx,cy' (commas or spaces) -> four floats; UsageError otherwise."""
    parts = [p for p in re.split(r"[,\s]+", text.strip()) if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise UsageError(f"--intrinsics {text!r}: expected four numbers fx,fy,cx,cy") from None
    intrinsics_from_values(values)
    return values


def read_calibration_file(path: Path) -> np.ndarray:
    """K from a calibration file (one line `fx fy cx cy`, `#` comments)."""
    text = read_text(path, "calibration file")
    rows = [(n, line.split()) for n, line in enumerate(text.splitlines(), start=1) if line.strip() and not line.startswith("#")]
    if len(rows) != 1:
        raise InputError(path, f"expected exactly one line 'fx fy cx cy', found {len(rows)} non-comment lines")
    lineno, fields = rows[0]
    if len(fields) != 4:
        raise InputError(path, f"line {lineno}: expected 4 numbers 'fx fy cx cy', got {len(fields)} columns")
    try:
        return intrinsics_matrix(*(float(f) for f in fields))
    except ValueError as exc:
        raise InputError(path, f"line {lineno}: {exc}") from None


def format_calibration(K: np.ndarray) -> str:
    """Calibration file text for K (exact: values written with repr precision)."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or K[0, 1] != 0.0 or K[1, 0] != 0.0 or K[2, 0] != 0.0 or K[2, 1] != 0.0 or K[2, 2] != 1.0:
        raise ValueError("the calibration file holds fx fy cx cy only: K must be [[fx,0,cx],[0,fy,cy],[0,0,1]]")
    values = " ".join(repr(float(v)) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
    return f"# fx fy cx cy (pixels), pinhole camera of the RGB images\n{values}\n"


def published_tum_camera(folder_name: str) -> str | None:
    """'freiburg1' | 'freiburg2' | 'freiburg3' when the folder name says so (freiburgN or frN), else None."""
    match = re.search(r"(?<![a-z0-9])(?:freiburg|fr)([123])(?![0-9])", folder_name.lower())
    return f"freiburg{match.group(1)}" if match else None


def describe_intrinsics(K: np.ndarray) -> dict[str, float]:
    return {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2])}
