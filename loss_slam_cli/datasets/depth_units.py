"""Depth maps stored as integers (TUM PNG: metres x 5000; ROS 16UC1: millimetres) <-> float metres."""

from __future__ import annotations

import numpy as np

TUM_UNITS_PER_METRE = 5000.0
MM_PER_METRE = 1000.0


def depth_from_units(raw: np.ndarray, units_per_metre: float) -> np.ndarray:
    """float32 metres; 0 (no measurement) becomes NaN."""
    depth = raw.astype(np.float32) / np.float32(units_per_metre)
    depth[raw == 0] = np.nan
    return depth


def depth_to_units(depth: np.ndarray, units_per_metre: float) -> np.ndarray:
    """uint16 round(depth x units_per_metre); NaN, <= 0 and values beyond the uint16 range become 0."""
    scaled = np.round(np.nan_to_num(np.asarray(depth, dtype=np.float64), nan=0.0) * units_per_metre)
    scaled[(scaled <= 0) | (scaled > 65535)] = 0
    return scaled.astype(np.uint16)
