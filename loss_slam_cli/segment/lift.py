"""From a 2-D object mask to one 3-D point: pixel centroid, robust depth, bearing and range.

Shared by the open-set path (GrabCut instances) and the closed-set baseline (external masks or boxes).
Pixel quantities (centroid, bbox, area) are measured on the mask resampled to the colour image's
resolution, the resolution K belongs to. Depth is robust: the median of the valid depth (finite, > 0)
inside the mask eroded by a k x k square (so that edge pixels, which often see the background, do not
vote; a mask too thin to survive erosion is used whole), resampled to the depth image's resolution;
depth_spread is the median absolute deviation around it (unscaled, metres). The bearing is the unit ray
through the centroid pixel in the camera optical frame (x right, y down, z forward), and since depth is
measured along z, range = depth / bearing_z and point = bearing * range (so point_z = depth).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from loss_slam_cli.detections import Detection
from loss_slam_cli.segment.instances import erode
from loss_slam_cli.segment.resample import resize_nearest


@dataclass
class LiftedMask:
    pixel: tuple[float, float]
    bbox: tuple[int, int, int, int]
    area: int
    bearing: np.ndarray
    range: float
    point: np.ndarray
    depth: float
    depth_spread: float

    def detection(self, latent: np.ndarray, **fields: Any) -> Detection:
        """This mask's geometry as a Detection with the given latent (and cluster, class id, ...)."""
        return Detection(
            latent=latent,
            pixel=self.pixel,
            bbox=self.bbox,
            area=self.area,
            bearing=self.bearing,
            range=self.range,
            point=self.point,
            depth_spread=self.depth_spread,
            **fields,
        )


def bearing_through(K: np.ndarray, u: float, v: float) -> np.ndarray:
    """Unit 3-vector through pixel (u, v) (pixel centres at integer coordinates) for pinhole K."""
    ray = np.linalg.solve(np.asarray(K, dtype=np.float64), np.array([u, v, 1.0]))
    return ray / np.linalg.norm(ray)


def robust_depth(depth: np.ndarray, region: np.ndarray) -> tuple[float, float] | None:
    """(median, MAD) of the valid depth where `region` is set (same shape), or None if there is none."""
    d = depth[region]
    d = d[np.isfinite(d) & (d > 0)]
    if d.size == 0:
        return None
    median = float(np.median(d))
    return median, float(np.median(np.abs(d - median)))


def lift_mask(
    mask: np.ndarray, depth: np.ndarray, K: np.ndarray, image_shape: tuple[int, int], erosion_kernel: int
) -> LiftedMask | None:
    """Lift a non-empty bool mask (any resolution, same field of view as the image) to 3-D.

    image_shape: (H, W) of the colour image that K describes. Returns None when no valid depth lies
    inside the mask (the caller counts it as dropped)."""
    at_image = resize_nearest(mask, image_shape)
    ys, xs = np.nonzero(at_image)
    if xs.size == 0:
        return None
    core = erode(mask, erosion_kernel)
    if not core.any():
        core = mask
    stats = robust_depth(np.asarray(depth), resize_nearest(core, depth.shape[:2]))
    if stats is None:
        return None
    z, spread = stats
    u, v = float(xs.mean()), float(ys.mean())
    bearing = bearing_through(K, u, v)
    rng = z / float(bearing[2])
    return LiftedMask(
        pixel=(u, v),
        bbox=(int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1),
        area=int(xs.size),
        bearing=bearing,
        range=rng,
        point=bearing * rng,
        depth=z,
        depth_spread=spread,
    )
