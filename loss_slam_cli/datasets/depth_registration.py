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

from dataclasses import dataclass

import numpy as np

from loss_slam_cli.datasets.undistort import Undistorter


def register_depth(depth: np.ndarray, K_depth: np.ndarray, T_color_depth: np.ndarray, K_color: np.ndarray,
                   size: tuple[int, int]) -> np.ndarray:
    """(H, W) float32 metres in the colour camera (size = (W, H)); NaN = no reading. `depth` in metres, NaN holes."""
    width, height = size
    v, u = np.nonzero(np.isfinite(depth) & (depth > 0))
    z = depth[v, u].astype(np.float64)
    rays = np.linalg.inv(np.asarray(K_depth, dtype=np.float64)) @ np.stack([u, v, np.ones_like(u)]).astype(np.float64)
    T = np.asarray(T_color_depth, dtype=np.float64)
    points = T[:3, :3] @ (rays * z) + T[:3, 3:4]
    ahead = points[2] > 0
    pixels = np.asarray(K_color, dtype=np.float64) @ points[:, ahead]
    zc = points[2, ahead]
    uc = np.rint(pixels[0] / pixels[2]).astype(np.int64)
    vc = np.rint(pixels[1] / pixels[2]).astype(np.int64)
    inside = (uc >= 0) & (uc < width) & (vc >= 0) & (vc < height)
    index, zc = vc[inside] * width + uc[inside], zc[inside]
    order = np.lexsort((zc, index))  # by pixel, nearest first
    index, zc = index[order], zc[order]
    first = np.ones(len(index), dtype=bool)
    first[1:] = index[1:] != index[:-1]
    out = np.full(width * height, np.nan, dtype=np.float32)
    out[index[first]] = zc[first]
    return out.reshape(height, width)


@dataclass(frozen=True)
class DepthRegistration:
    """One recording's depth camera -> colour camera mapping, applied to every depth image."""

    K_depth: np.ndarray
    T_color_depth: np.ndarray
    K_color: np.ndarray
    description: str  # for `info`: the frames, the extrinsics' size and where K_depth came from
    undistort: Undistorter | None = None  # the depth camera's own distortion, removed first

    def __call__(self, depth: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        if self.undistort is not None:
            depth = self.undistort.depth(depth)
        return register_depth(depth, self.K_depth, self.T_color_depth, self.K_color, size)
