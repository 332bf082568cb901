"""From a 2-D object mask to one 3-D point: pixel centroid, robust depth, bearing and range.

Shared by the open-set path (GrabCut instances) and the closed-set baseline (external masks or boxes).
Pixel quantities (centroid, bbox, area) are measured on the mask resampled to the colour image's
resolution, the resolution K belongs to. Depth is robust: the median of the valid depth (finite, > 0)
inside the mask eroded by a k x k square (so that edge pixels, which often see the background, do not
vote; a mask too thin to survive erosion is used whole), resampled to the depth image's resolution;
depth_spread is the median absolute deviation around it (unscaled, metres). The bearing is the unit ray
through the centroid pixel in the camera optical frame (x right, y down, z forward), and since depth is
measured along z, range = depth / bearing_z and point = bearing * range (so point_z = depth).

That point lies on the object's visible surface, in front of its centre by about half its depth: an object
seen from two sides gives two points up to its diameter apart. `object_centre` moves a detection along
its ray by CENTRE_FACTOR times the object's half-width at that depth (bbox width / 2 * depth / fx), the
object's half-depth as its observed extent gives it (footprints about as deep as wide); the factor is the
median-depth offset of a sphere, 1/sqrt(2) of its radius (a standing cylinder 0.87, a box face-on 1).
Segment applies it with [segment] centre_points, after the parts of one object are joined
(segment/object_parts.py), on the joined box. Off by default: where every view sees the same side of an
object the surface offset is absorbed by the landmark, and the box width's noise made EM worse on the
benchmark worlds (docs/segment.md, "The object's centre").
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from loss_slam_cli.detections import Detection, FrameDetections
from loss_slam_cli.segment.instances import erode
from loss_slam_cli.segment.resample import resize_nearest_window

CENTRE_FACTOR = 1.0 / math.sqrt(2.0)  # half-depths past the median visible depth (a sphere's)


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
    inside the mask (the caller counts it as dropped). Works on the mask's bounding box grown by the
    kernel (erosion there is the erosion of the whole mask: pixels farther out are all background)."""
    rows_any, cols_any = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows_any.size == 0:
        return None
    y0, x0 = max(int(rows_any[0]) - erosion_kernel, 0), max(int(cols_any[0]) - erosion_kernel, 0)
    part = mask[y0:int(rows_any[-1]) + 1 + erosion_kernel, x0:int(cols_any[-1]) + 1 + erosion_kernel]
    at_image, r0, c0 = resize_nearest_window(part, image_shape, mask.shape, (y0, x0))
    ys, xs = np.nonzero(at_image)
    if xs.size == 0:
        return None
    ys, xs = ys + r0, xs + c0
    core = erode(part, erosion_kernel)
    if not core.any():
        core = part
    core_at_depth, d0, e0 = resize_nearest_window(core, depth.shape[:2], mask.shape, (y0, x0))
    depth = np.asarray(depth)
    stats = robust_depth(depth[d0:d0 + core_at_depth.shape[0], e0:e0 + core_at_depth.shape[1]], core_at_depth)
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


def object_centre(det: Detection, fx: float, factor: float = CENTRE_FACTOR) -> Detection:
    """The detection with its point moved from the visible surface along its ray by `factor` half-widths
    (box width / 2 * point depth / fx, metres): an estimate of the object's centre (module docstring)."""
    if factor == 0:
        return det
    half_width = 0.5 * (det.bbox[2] - det.bbox[0]) * float(det.point[2]) / fx
    rng = float(det.range) + factor * half_width
    bearing = np.asarray(det.bearing, dtype=np.float64)
    return dataclasses.replace(det, range=rng, point=bearing * rng)


def frame_centres(frame: FrameDetections, fx: float, factor: float = CENTRE_FACTOR) -> FrameDetections:
    """Every detection of the frame moved to its object's estimated centre (`object_centre`)."""
    objects = [object_centre(d, fx, factor) for d in frame.objects]
    return dataclasses.replace(frame, objects=objects)
