"""Depth maps stored as integers (TUM PNG: metres x 5000; ROS 16UC1: millimetres) <-> float metres.

"No reading" is NaN in every stage: 0, NaN, +-inf, the 16-bit maximum 65535 (a Kinect / RealSense
driver's "too far or unknown") and anything beyond the reader's max depth never become a point.
"""

from __future__ import annotations

import numpy as np

TUM_UNITS_PER_METRE = 5000.0
MM_PER_METRE = 1000.0
UINT16_NO_READING = 65535
DEFAULT_MAX_DEPTH = 10.0  # m


def depth_from_units(raw: np.ndarray, units_per_metre: float) -> np.ndarray:
    """float32 metres; 0 and 65535 (no measurement) become NaN."""
    depth = raw.astype(np.float32) / np.float32(units_per_metre)
    depth[(raw == 0) | (raw == UINT16_NO_READING)] = np.nan
    return depth


def clean_depth(depth: np.ndarray, max_depth: float) -> np.ndarray:
    """`depth` (float metres) with NaN wherever it is not a reading: non-finite, <= 0 or > max_depth."""
    out = np.asarray(depth, dtype=np.float32).copy()
    with np.errstate(invalid="ignore"):
        out[~np.isfinite(out) | (out <= 0) | (out > max_depth)] = np.nan
    return out


def depth_to_units(depth: np.ndarray, units_per_metre: float) -> np.ndarray:
    """uint16 round(depth x units_per_metre); NaN, <= 0 and values beyond the uint16 range become 0,
    +inf becomes 65535 (a driver's "too far")."""
    depth = np.asarray(depth, dtype=np.float64)
    scaled = np.round(np.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0) * units_per_metre)
    scaled[(scaled <= 0) | (scaled > 65535)] = 0
    scaled[np.isposinf(depth)] = UINT16_NO_READING
    return scaled.astype(np.uint16)
