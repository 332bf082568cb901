"""Depth of another camera (a Kinect's infrared camera, a RealSense's depth module) seen from the colour camera.

Each depth pixel with a reading is lifted with the depth camera's K (from its CameraInfo), moved into the
colour camera by T_color_depth (from the static TF tree) and projected with the colour camera's K to the
nearest colour pixel. Where several land on one pixel the nearest wins (a z-buffer: the surface the colour
camera sees, not one behind it). Pixels nothing lands on stay "no reading" (NaN), and so do the depth's own
holes: 0, NaN, +-inf and 65535 are NaN before they get here and never become points. One depth pixel fills
one colour pixel: where the colour camera has the finer sampling (a larger focal length) some pixels
between the landed ones stay empty rather than be invented.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from loss_slam_cli.datasets.undistort import Undistorter


def projection(K_depth: np.ndarray, T_color_depth: np.ndarray, K_color: np.ndarray,
               shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(A (4, H*W), b (4,)): for depth pixel i at depth z, A[:, i] z + b = (the colour camera's homogeneous
    pixel u w, v w, w; the point's depth in the colour camera). Made once per depth camera."""
    height, width = shape
    v, u = np.mgrid[0:height, 0:width]
    rays = np.linalg.inv(np.asarray(K_depth, dtype=np.float64)) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    T = np.asarray(T_color_depth, dtype=np.float64)
    K = np.asarray(K_color, dtype=np.float64)
    A = np.vstack([K @ T[:3, :3], T[2:3, :3]]) @ rays
    b = np.concatenate([K @ T[:3, 3], T[2:3, 3]])
    return A, b


def splat(depth: np.ndarray, A: np.ndarray, b: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(H, W) float32 metres in the colour camera (size = (W, H)), NaN = no reading: each depth pixel with a
    reading at its nearest colour pixel, the nearest point where several land on one."""
    width, height = size
    flat = depth.ravel()
    valid = np.flatnonzero(np.isfinite(flat) & (flat > 0))
    z = flat[valid].astype(np.float64)
    zc = A[3, valid] * z + b[3]
    w = A[2, valid] * z + b[2]
    ahead = (zc > 0) & (w > 0)
    valid, z, zc, w = valid[ahead], z[ahead], zc[ahead], w[ahead]
    uc = np.rint((A[0, valid] * z + b[0]) / w).astype(np.int64)
    vc = np.rint((A[1, valid] * z + b[1]) / w).astype(np.int64)
    inside = (uc >= 0) & (uc < width) & (vc >= 0) & (vc < height)
    nearest = np.full(width * height, np.inf)
    np.minimum.at(nearest, vc[inside] * width + uc[inside], zc[inside])  # the z-buffer
    nearest[np.isinf(nearest)] = np.nan
    return nearest.astype(np.float32).reshape(height, width)


def register_depth(depth: np.ndarray, K_depth: np.ndarray, T_color_depth: np.ndarray, K_color: np.ndarray,
                   size: tuple[int, int]) -> np.ndarray:
    """(H, W) float32 metres in the colour camera (size = (W, H)); NaN = no reading. `depth` in metres, NaN holes."""
    return splat(depth, *projection(K_depth, T_color_depth, K_color, depth.shape), size)


@dataclass(frozen=True)
class DepthRegistration:
    """One recording's depth camera -> colour camera mapping, applied to every depth image."""

    K_depth: np.ndarray
    T_color_depth: np.ndarray
    K_color: np.ndarray
    description: str  # for `info`: the frames, the extrinsics' size and where K_depth came from
    undistort: Undistorter | None = None  # the depth camera's own distortion, removed first

    _projection: dict = field(default_factory=dict, repr=False, compare=False)  # depth shape -> (A, b)

    def __call__(self, depth: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        if self.undistort is not None:
            depth = self.undistort.depth(depth)
        if depth.shape not in self._projection:
            self._projection[depth.shape] = projection(self.K_depth, self.T_color_depth, self.K_color, depth.shape)
        return splat(depth, *self._projection[depth.shape], size)
