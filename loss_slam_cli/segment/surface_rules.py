"""Room surfaces are not objects: a candidate whose 3-D points are a piece of the floor or a wall is dropped.

A textured floor, wall or rug (brick, gravel, a carpet) can be salient and of one colour over a patch of
an object's size, so k-means, the saliency vote and GrabCut turn it into an instance, and the size, border
and depth rules all let it through. Its geometry does not: the patch is flat, its surface goes on past the
mask's outline, and nothing lies behind it (seen from inside a room, its floor and walls are the farthest
things there are). An object, or a part of one, stands out: somewhere along its outline the depth steps
back to the floor or the wall behind it. From the frame's depth (at the depth image's resolution, the mask
resampled there) a candidate is room surface when
1. its points (the mask eroded by the kernel, valid depth) lie on one plane: a least-squares plane, refitted
   on its inliers, holds at least `min_planar` of them within the depth tolerance;
2. that plane goes on outside the mask: of the valid depth in a ring `ring_px` wide around the mask (pixels
   of a 640 x 480 image, scaled with the image), at least `min_continued` lies on the plane; and
3. at most `max_behind` of the ring lies behind the plane (farther from the camera by more than the
   tolerance): an object's own flat face, or a flat part of it, passes 1. and often 2. (the ring runs over
   the rest of the object, or the floor where it stands), never 3.
The tolerance follows the sensor: `tolerance + depth_noise * z^2` at depth z (a structured-light camera's
noise and disparity steps grow as z^2: 3-5 sigma of the sim's Kinect model at 1-5 m).
With fewer than `min_points` points in the mask or in the ring the candidate is kept: no evidence is no
reason to drop an object. Thresholds measured on sim worlds 4411-4413 (docs/segment.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loss_slam_cli.datasets.intrinsics import rescaled_intrinsics
from loss_slam_cli.segment.instances import erode
from loss_slam_cli.segment.resample import resize_nearest_window
from loss_slam_cli.segment.size_rules import length_scale

_PAPER_IMAGE = (480, 640)  # the frame size the ring width is pixels of


@dataclass(frozen=True)
class SurfaceRules:
    tolerance: float = 0.02  # m, at z = 0
    depth_noise: float = 0.0045  # 1/m: tolerance + depth_noise * z^2
    min_planar: float = 0.85  # share of the mask's points on its plane
    min_continued: float = 0.3  # share of the ring's points on that plane
    max_behind: float = 0.02  # share of the ring's points behind it
    ring_px: float = 8.0  # px at 640 x 480
    min_points: int = 30

    def depth_tolerance(self, z: np.ndarray) -> np.ndarray:
        """m: how far from a plane a point at depth z (m) still lies on it."""
        return self.tolerance + self.depth_noise * z ** 2


@dataclass(frozen=True)
class SurfaceFit:
    """What the rule measured on one candidate (NaN where there was too little depth)."""

    planar: float  # share of the mask's points within the tolerance of its plane
    continued: float  # share of the ring's points within the tolerance of that plane
    behind: float  # share of the ring's points more than the tolerance behind the plane (farther from the camera)
    points: int
    ring_points: int


def surface_rules(preset: str) -> SurfaceRules | None:
    """The rules a segment preset drops room surfaces with (None: it keeps them, as the authors' code does)."""
    return None if preset == "authors" else SurfaceRules()


def _points(depth: np.ndarray, K_depth: np.ndarray, region: np.ndarray, origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """(n, 3) camera-frame points of the valid depth where `region` is set; `depth` and `region` are the
    depth image's window at pixel `origin` (row, col)."""
    ys, xs = np.nonzero(region & np.isfinite(depth) & (depth > 0))
    z = depth[ys, xs].astype(np.float64)
    x = (xs + origin[1] - K_depth[0, 2]) / K_depth[0, 0] * z
    y = (ys + origin[0] - K_depth[1, 2]) / K_depth[1, 1] * z
    return np.stack([x, y, z], axis=1)


def least_squares_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane (unit normal n, offset d with n . p = d) through `points`."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    n = vt[-1]
    return n, float(n @ centre)


def _depth_window(mask: np.ndarray, dshape: tuple[int, int], pad: int) -> tuple[np.ndarray, tuple[int, int]]:
    """The mask resampled to the depth image's size (resize_nearest), only on its bounding box there grown by
    `pad` pixels (cut at the image border), and that window's origin (row, col). Erosion and dilation by up
    to `pad` - 1 pixels give there what they give on the whole image: the mask is zero outside the box."""
    rows_any, cols_any = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows_any.size == 0:
        return np.zeros((0, 0), bool), (0, 0)
    part = mask[rows_any[0]:rows_any[-1] + 1, cols_any[0]:cols_any[-1] + 1]
    box, r0, c0 = resize_nearest_window(part, dshape, mask.shape, (int(rows_any[0]), int(cols_any[0])))
    y0, x0 = max(r0 - pad, 0), max(c0 - pad, 0)
    y1, x1 = min(r0 + box.shape[0] + pad, dshape[0]), min(c0 + box.shape[1] + pad, dshape[1])
    out = np.zeros((y1 - y0, x1 - x0), bool)
    out[r0 - y0:r0 - y0 + box.shape[0], c0 - x0:c0 - x0 + box.shape[1]] = box
    return out, (y0, x0)


def fit_surface(mask: np.ndarray, depth: np.ndarray, K: np.ndarray, image_shape: tuple[int, int],
                erosion_kernel: int, rules: SurfaceRules) -> SurfaceFit:
    """Planarity of a candidate's points and how far its plane goes on around it. mask: bool at any
    resolution with the image's field of view; K: the colour image's (image_shape) intrinsics. Works on the
    mask's bounding box at the depth image's size grown by the ring (and the erosion): the whole image's
    result, at the cost of the object's size."""
    depth = np.asarray(depth)
    dshape = depth.shape[:2]
    kernel = max(int(round(erosion_kernel * dshape[0] / mask.shape[0])), 1)
    width = max(int(round(rules.ring_px * length_scale(dshape, _PAPER_IMAGE))), 1)
    at_depth, (y0, x0) = _depth_window(mask, dshape, max(kernel, width) + 1)
    if not at_depth.any():
        return SurfaceFit(float("nan"), float("nan"), float("nan"), 0, 0)
    Kd = rescaled_intrinsics(K, dshape[1] / image_shape[1], dshape[0] / image_shape[0])  # the depth image's K
    window = depth[y0:y0 + at_depth.shape[0], x0:x0 + at_depth.shape[1]]
    return fit_at_depth(at_depth, window, Kd, (y0, x0), kernel, width, rules)


def fit_at_depth(at_depth: np.ndarray, depth: np.ndarray, K_depth: np.ndarray, origin: tuple[int, int], kernel: int,
                 ring_width: int, rules: SurfaceRules) -> SurfaceFit:
    """fit_surface's measurement on a (non-empty) mask at the depth image's resolution: `at_depth` and `depth`
    are the depth image's window at pixel `origin` (row, col), or the whole image at (0, 0)."""
    import cv2

    core = erode(at_depth, kernel)
    if not core.any():
        core = at_depth
    square = np.ones((2 * ring_width + 1, 2 * ring_width + 1), np.uint8)
    ring = cv2.dilate(at_depth.astype(np.uint8), square).astype(bool) & ~at_depth
    inside, around = _points(depth, K_depth, core, origin), _points(depth, K_depth, ring, origin)
    if len(inside) < max(rules.min_points, 3) or len(around) < rules.min_points:
        return SurfaceFit(float("nan"), float("nan"), float("nan"), len(inside), len(around))
    n, d = least_squares_plane(inside)
    tol_in = rules.depth_tolerance(inside[:, 2])
    on = np.abs(inside @ n - d) <= tol_in
    if on.sum() >= 3:
        n, d = least_squares_plane(inside[on])
        on = np.abs(inside @ n - d) <= tol_in
    if d > 0:  # the normal points to the camera's side (n . 0 - d > 0), so n . p - d < 0 is behind the plane
        n, d = -n, -d
    signed = around @ n - d
    tol_out = rules.depth_tolerance(around[:, 2])
    return SurfaceFit(
        planar=float(on.mean()),
        continued=float((np.abs(signed) <= tol_out).mean()),
        behind=float((signed < -tol_out).mean()),
        points=len(inside),
        ring_points=len(around),
    )


def is_room_surface(fit: SurfaceFit, rules: SurfaceRules) -> bool:
    """A flat candidate whose plane goes on past its outline with nothing behind it (False when the depth
    was too sparse to say)."""
    if not np.isfinite(fit.planar):
        return False
    return fit.planar >= rules.min_planar and fit.continued >= rules.min_continued and fit.behind <= rules.max_behind

