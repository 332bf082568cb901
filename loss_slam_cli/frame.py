"""The one record every dataset reader yields."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Frame:
    """One synchronised RGB-D sample.

    rgb: HxWx3 uint8, RGB order. depth: HxW float32 metres, NaN where invalid.
    K: 3x3 float64 pinhole intrinsics. odometry: 4x4 T_world_body from the source's own
    odometry at this stamp, or None.
    """

    timestamp: float
    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    odometry: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.rgb.shape[0], self.rgb.shape[1]
