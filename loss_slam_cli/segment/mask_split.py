"""A mask grown over several objects and the room between them is cut into its objects.

In `paper` / `fast` the other salient clusters are never GrabCut's background seeds (docs/segment.md, "Region
GrabCut"), so a candidate can grow over two or three neighbouring objects and the floor or wall between
them: one detection whose point lies between the objects, off every one of them. Such a mask is not flat,
so the room-surface rule (segment/surface_rules.py) keeps it. What gives it away is the room inside it:
pieces of one or two planes with nothing behind them (seen from inside a room, its floor and walls are the
farthest things there are), and a depth spread no single object of its size has. So, from the frame's own
depth, at the mask's (load) resolution:
1. gate: only masks whose depth spread (median absolute deviation) is at least `min_spread` are looked at
   (a single object's depth varies little; most masks cost one median);
2. room planes: RANSAC over triples of nearby points of the mask (a local triple lies on one surface far more
   often than three points drawn anywhere), all candidate planes scored at once; a plane counts when it holds
   at least `min_plane_share` of the mask's points within the depth tolerance (surface_rules.SurfaceRules'
   `tolerance + depth_noise * z^2`) and at most `max_behind` of the points of the mask and a ring around it
   lie behind it (an object's face or top has the floor or a wall behind it somewhere); refitted by least
   squares on its inliers and removed; up to `max_planes` of them;
3. the rest, without the pixels at a step in depth (twice the tolerance to a neighbour: one object's
   outline in front of another's), opened by the erosion kernel (cuts the thin seams GrabCut leaves along an
   object's foot), splits into 4-connected components; those of at least `min_area` are the mask's objects.
   None left: the mask was room only and goes.
A mask without such a plane that the steps do not cut in two stays as it was.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loss_slam_cli.datasets.intrinsics import rescaled_intrinsics
from loss_slam_cli.segment.instances import Instance
from loss_slam_cli.segment.resample import nearest_index
from loss_slam_cli.segment.size_rules import length_scale
from loss_slam_cli.segment.surface_rules import SurfaceRules, least_squares_plane

_PAPER_IMAGE = (480, 640)  # the frame size the pixel lengths are pixels of


@dataclass(frozen=True)
class MaskSplitRules:
    min_spread: float = 0.06  # m, depth MAD of a mask before it is looked at
    min_plane_share: float = 0.05  # of the mask's points on one room plane
    max_behind: float = 0.02  # share of the mask's and ring's points behind a room plane
    max_planes: int = 3
    triples: int = 256  # RANSAC hypotheses per plane
    triple_px: float = 12.0  # a triple's points within this many px of each other (640 x 480, scaled)
    ring_px: float = 8.0  # px at 640 x 480
    max_points: int = 1000  # points a hypothesis is scored on (a fixed subsample)
    min_points: int = 60


@dataclass
class SplitCounts:
    masks: int = 0  # masks cut (room planes inside, or a step in depth across them)
    parts: int = 0  # the instances they became
    room_only: int = 0  # cut masks with nothing left (were room surface)


def split_mixed(instances: list[Instance], depth: np.ndarray, K: np.ndarray, image_shape: tuple[int, int],
                min_area: int, erosion_kernel: int, rules: MaskSplitRules, surface: SurfaceRules,
                seed: int = 0) -> tuple[list[Instance], SplitCounts]:
    """The instances with every mixed mask replaced by its objects (module docstring), in order. Masks at load
    size; depth at any resolution with the image's field of view; K: the colour image's (image_shape)."""
    counts = SplitCounts()
    out: list[Instance] = []
    for inst in instances:
        parts = split_mask(inst, depth, K, image_shape, min_area, erosion_kernel, rules, surface, seed)
        if parts is None:
            out.append(inst)
            continue
        counts.masks += 1
        counts.parts += len(parts)
        counts.room_only += not parts
        out += parts
    return out, counts


def split_mask(inst: Instance, depth: np.ndarray, K: np.ndarray, image_shape: tuple[int, int], min_area: int,
               erosion_kernel: int, rules: MaskSplitRules, surface: SurfaceRules,
               seed: int = 0) -> list[Instance] | None:
    """The objects of one mask with its room planes removed, or None when it holds none (or is not looked at)."""
    shape = inst.mask.shape
    ring = max(int(round(rules.ring_px * length_scale(shape, _PAPER_IMAGE))), 1)
    x0, y0 = max(inst.bbox[0] - ring, 0), max(inst.bbox[1] - ring, 0)
    x1, y1 = min(inst.bbox[2] + ring, shape[1]), min(inst.bbox[3] + ring, shape[0])
    window = inst.mask[y0:y1, x0:x1]
    pts, valid = _window_points(depth, K, image_shape, shape, (y0, y1, x0, x1))
    inside = window & valid
    if inside.sum() < rules.min_points:
        return None
    z = pts[inside, 2]
    if float(np.median(np.abs(z - np.median(z)))) < rules.min_spread:
        return None
    import cv2

    grown = cv2.dilate(window.astype(np.uint8), np.ones((2 * ring + 1, 2 * ring + 1), np.uint8)).astype(bool)
    rng = np.random.default_rng([seed, inst.bbox[0], inst.bbox[1], inst.bbox[2], inst.bbox[3]])
    removed = _room_planes(pts, inside, grown & valid, ring, rules, surface, rng)
    rest = window & ~removed & ~_depth_steps(pts[..., 2], valid, surface)
    if erosion_kernel > 1:
        kernel = np.ones((erosion_kernel, erosion_kernel), np.uint8)
        rest = cv2.morphologyEx(rest.astype(np.uint8), cv2.MORPH_OPEN, kernel).astype(bool)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(rest.astype(np.uint8), connectivity=4)
    parts = []
    for j in range(1, n):
        area = int(stats[j, cv2.CC_STAT_AREA])
        if area < min_area:
            continue
        mask = np.zeros(shape, bool)
        mask[y0:y1, x0:x1] = labels == j
        bx, by = int(stats[j, cv2.CC_STAT_LEFT]) + x0, int(stats[j, cv2.CC_STAT_TOP]) + y0
        bbox = (bx, by, bx + int(stats[j, cv2.CC_STAT_WIDTH]), by + int(stats[j, cv2.CC_STAT_HEIGHT]))
        parts.append(Instance(mask, inst.cluster, area, bbox))
    if not removed.any() and len(parts) < 2:
        return None  # no room inside and no object in front of another: the mask stays whole
    return parts


def _depth_steps(z: np.ndarray, valid: np.ndarray, surface: SurfaceRules) -> np.ndarray:
    """bool (h, w): pixels next to a step in depth (to a 4-neighbour, by more than twice the depth tolerance):
    where one object ends in front of another, or of the room."""
    step = np.zeros(z.shape, bool)
    tol = 2.0 * surface.depth_tolerance(z)
    for a, b in (((slice(1, None), slice(None)), (slice(None, -1), slice(None))),  # vertical neighbours
                 ((slice(None), slice(1, None)), (slice(None), slice(None, -1)))):  # horizontal neighbours
        jump = valid[a] & valid[b] & (np.abs(z[a] - z[b]) > np.minimum(tol[a], tol[b]))
        step[a] |= jump
        step[b] |= jump
    return step


def _window_points(depth: np.ndarray, K: np.ndarray, image_shape: tuple[int, int], shape: tuple[int, int],
                   window: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points (h, w, 3) of the window's load-size pixels (depth sampled nearest) and their validity."""
    y0, y1, x0, x1 = window
    depth = np.asarray(depth)
    rows = nearest_index(shape[0], depth.shape[0])[y0:y1]
    cols = nearest_index(shape[1], depth.shape[1])[x0:x1]
    z = depth[np.ix_(rows, cols)].astype(np.float64)
    valid = np.isfinite(z) & (z > 0)
    z = np.where(valid, z, 0.0)
    Kl = rescaled_intrinsics(K, shape[1] / image_shape[1], shape[0] / image_shape[0])
    u = np.arange(x0, x1, dtype=np.float64)[None, :]
    v = np.arange(y0, y1, dtype=np.float64)[:, None]
    x = (u - Kl[0, 2]) / Kl[0, 0] * z
    y = (v - Kl[1, 2]) / Kl[1, 1] * z
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1), valid


def _room_planes(pts: np.ndarray, inside: np.ndarray, around: np.ndarray, reach: int, rules: MaskSplitRules,
                 surface: SurfaceRules, rng: np.random.Generator) -> np.ndarray:
    """bool (h, w): the pixels of `inside` on up to max_planes room planes (module docstring, step 2)."""
    h, w = inside.shape
    flat = pts.reshape(-1, 3)
    every = np.flatnonzero(around.ravel())
    probe = every if every.size <= rules.max_points else rng.choice(every, rules.max_points, replace=False)
    probe_in = inside.ravel()[probe]
    q = flat[probe]
    tol_q = surface.depth_tolerance(q[:, 2])
    removed = np.zeros(h * w, bool)
    total = int(inside.sum())
    radius = max(int(round(rules.triple_px * reach / max(rules.ring_px, 1e-9))), 2)
    for _ in range(rules.max_planes):
        left = inside.ravel() & ~removed
        if left.sum() < rules.min_points or left.sum() < rules.min_plane_share * total:
            break
        plane = _best_plane(flat, left, (h, w), q, probe_in & ~removed[probe], tol_q, radius, int(probe_in.sum()),
                            rules, rng)
        if plane is None:
            break
        n, d = plane
        cand = np.flatnonzero(left)
        p = flat[cand]
        on = np.abs(p @ n - d) <= surface.depth_tolerance(p[:, 2])
        removed[cand[on]] = True
    return removed.reshape(h, w)


def _best_plane(flat: np.ndarray, left: np.ndarray, shape: tuple[int, int], q: np.ndarray, q_left: np.ndarray,
                tol_q: np.ndarray, radius: int, probe_inside: int, rules: MaskSplitRules,
                rng: np.random.Generator) -> tuple[np.ndarray, float] | None:
    """The room plane holding most of the remaining probe points, refitted on its inliers (None: none passes).
    probe_inside: the probe points inside the mask (the plane's share is of these)."""
    h, w = shape
    anchors = rng.choice(np.flatnonzero(left), rules.triples)
    ay, ax = np.divmod(anchors, w)
    offs = rng.integers(-radius, radius + 1, size=(2, rules.triples, 2))
    by, bx = np.clip(ay + offs[..., 0], 0, h - 1), np.clip(ax + offs[..., 1], 0, w - 1)
    partners = by * w + bx  # (2, S)
    ok = left[partners].all(axis=0)
    p0, p1, p2 = flat[anchors[ok]], flat[partners[0, ok]], flat[partners[1, ok]]
    normals = np.cross(p1 - p0, p2 - p0)
    length = np.linalg.norm(normals, axis=1)
    good = length > 1e-9
    if not good.any():
        return None
    normals = normals[good] / length[good, None]
    d = np.einsum("ij,ij->i", normals, p0[good])
    flip = d > 0  # the camera's side positive: n . 0 - d > 0
    normals[flip], d[flip] = -normals[flip], -d[flip]
    # (probe, hypotheses); a C-ordered right operand: numpy's matmul takes BLAS then (an F-ordered one, normals.T,
    # ran a generic loop ~15x slower), the same values
    signed = q.astype(np.float32) @ np.ascontiguousarray(normals.T, dtype=np.float32) - d.astype(np.float32)
    tol = tol_q.astype(np.float32)[:, None]
    behind = np.count_nonzero(signed < -tol, axis=0) / len(q)
    np.abs(signed, out=signed)
    on = signed <= tol
    score = np.count_nonzero(on[q_left], axis=0)
    passing = (behind <= rules.max_behind) & (score >= max(rules.min_plane_share * probe_inside, 3))
    if not passing.any():
        return None
    best = int(np.argmax(np.where(passing, score, -1)))
    inl = q[on[:, best] & q_left]
    n, off = _refit(inl, normals[best], float(d[best]))
    signed = q @ n - off
    if (signed < -tol_q).mean() > rules.max_behind:
        return None
    return n, off


def _refit(points: np.ndarray, n: np.ndarray, d: float) -> tuple[np.ndarray, float]:
    """Least-squares plane through `points`, its normal on n's side (n, d when too few points)."""
    if len(points) < 3:
        return n, d
    m, off = least_squares_plane(points)
    return (m, off) if m @ n >= 0 else (-m, -off)
