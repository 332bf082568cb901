"""Oracle detections: ground-truth sim objects seen from each keyframe, as a front end would report them.

Lets the back end be built, tested and measured without the DINO front end. For every keyframe pose
(T_world_cam, camera optical frame: x right, y down, z forward) each visible object gives one
`Detection` whose 3-D point is the object's centre with measurement noise:

- bearing: the centre is projected with K, Gaussian pixel noise (`pixel_sigma`, px, per axis) is added
  and the noisy pixel is back-projected to a unit ray;
- range: Euclidean distance to the centre plus Gaussian noise with std
  `range_sigma + range_sigma_quadratic * r**2` (metres; depth sensors degrade quadratically with depth);
- latent: the object's appearance prototype (a seeded random unit vector per `appearance_id`, shared by all
  objects of that appearance) plus isotropic Gaussian noise of expected norm `latent_noise`, re-normalised;
- gt_object_id: the object's id.

Visibility, by default: the centre is in front of the camera within [min_range, max_range], the object's
projected box lies inside the image (objects cut by the border are dropped, as `segment` drops them),
its projected box is at least `min_area` pixels, and no other object's box cuts the line of sight to its
centre before it. `visibility` may instead be one instance-id mask per keyframe (HxW ints holding the
`SimObject.id` at each pixel, any other value is background; replaces the box, area and occlusion tests,
pixel/bbox/area then come from the mask) or a callable `visible(frame_index, obj) -> bool` (replaces the
occlusion test only).

Objects are duck-typed like `sim.world.SimObject`: `id`, `appearance_id`, `center` (3, world, m), `size`
(3, full extents, m) and `yaw` (rad, about the world z axis).
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from loss_slam_cli.detections import Detection, FrameDetections
from loss_slam_cli.transforms import invert

Visibility = Sequence[np.ndarray] | Callable[[int, Any], bool] | None

DEFAULT_LATENT_DIM = 64


def appearance_prototypes(appearance_ids: Sequence[int], latent_dim: int, seed: int) -> dict[int, np.ndarray]:
    """One unit latent vector per appearance id; the same (id, dim, seed) always gives the same vector."""
    out = {}
    for a in sorted(set(int(x) for x in appearance_ids)):
        v = np.random.default_rng((int(seed), 0x0A7E, a)).standard_normal(latent_dim)
        out[a] = v / np.linalg.norm(v)
    return out


def oracle_header(K: np.ndarray, **noise: Any) -> dict[str, Any]:
    """Extra header fields for `write_detections(..., source="oracle", **oracle_header(K, ...))`.

    The intrinsics let `slam` turn pixel noise into bearing noise without opening the dataset.
    """
    K = np.asarray(K, dtype=float)
    return {"intrinsics": [K[0, 0], K[1, 1], K[0, 2], K[1, 2]], "oracle_noise": dict(noise)}


def _box_corners(obj: Any) -> np.ndarray:
    """(8,3) world corners of the object's yawed box."""
    half = np.asarray(obj.size, dtype=float) / 2.0
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    c, s = np.cos(obj.yaw), np.sin(obj.yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(obj.center, dtype=float) + (signs * half) @ Rz.T


def _segment_box_entry(origin: np.ndarray, target: np.ndarray, obj: Any) -> float:
    """Parameter t in [0, 1] where the segment origin->target enters the object's box, inf if it misses."""
    c, s = np.cos(obj.yaw), np.sin(obj.yaw)
    Rz_T = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    center = np.asarray(obj.center, dtype=float)
    o = Rz_T @ (origin - center)
    d = Rz_T @ (target - origin)
    half = np.asarray(obj.size, dtype=float) / 2.0
    t0, t1 = 0.0, 1.0
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if abs(o[k]) > half[k]:
                return np.inf
            continue
        a, b = (-half[k] - o[k]) / d[k], (half[k] - o[k]) / d[k]
        lo, hi = min(a, b), max(a, b)
        t0, t1 = max(t0, lo), min(t1, hi)
        if t0 > t1:
            return np.inf
    return t0


def _occluded(cam: np.ndarray, target: Any, others: Sequence[Any]) -> bool:
    center = np.asarray(target.center, dtype=float)
    own_entry = _segment_box_entry(cam, center, target)
    for other in others:
        if other is target:
            continue
        if _segment_box_entry(cam, center, other) < own_entry - 1e-9:
            return True
    return False


def _project(K: np.ndarray, p_cam: np.ndarray) -> np.ndarray:
    uvw = p_cam @ K.T
    return uvw[..., :2] / uvw[..., 2:3]


def oracle_detections(
    objects: Sequence[Any],
    timestamps: Sequence[float],
    poses_world_cam: np.ndarray,
    K: np.ndarray,
    image_size: tuple[int, int],
    seed: int,
    latent_dim: int = DEFAULT_LATENT_DIM,
    pixel_sigma: float = 1.0,
    range_sigma: float = 0.01,
    range_sigma_quadratic: float = 0.005,
    latent_noise: float = 0.3,
    min_range: float = 0.3,
    max_range: float = 8.0,
    min_area: int = 100,
    drop_border: bool = True,
    visibility: Visibility = None,
) -> list[FrameDetections]:
    """Ground-truth objects as noisy detections, one `FrameDetections` per keyframe (empty ones included).

    poses_world_cam: (N,4,4) camera optical frame poses in the world; image_size: (W, H) pixels.
    Deterministic in `seed`: prototypes and noise come from their own seeded streams.
    """
    poses = np.asarray(poses_world_cam, dtype=float).reshape(-1, 4, 4)
    stamps = np.asarray(timestamps, dtype=float).reshape(-1)
    if len(stamps) != len(poses):
        raise ValueError(f"{len(stamps)} timestamps but {len(poses)} poses")
    K = np.asarray(K, dtype=float)
    W, H = int(image_size[0]), int(image_size[1])
    masks = None
    if visibility is not None and not callable(visibility):
        # a sequence is indexed frame by frame (a lazy mask folder stays lazy); any other iterable is listed
        masks = visibility if hasattr(visibility, "__getitem__") and hasattr(visibility, "__len__") else list(visibility)
    if masks is not None and len(masks) != len(poses):
        raise ValueError(f"{len(masks)} visibility masks but {len(poses)} poses")
    objects = list(objects)
    prototypes = appearance_prototypes([o.appearance_id for o in objects], latent_dim, seed)
    corners = [_box_corners(o) for o in objects]
    rng = np.random.default_rng((int(seed), 0xDE7))
    frames: list[FrameDetections] = []
    for i, (t, T_wc) in enumerate(zip(stamps, poses)):
        T_cw = invert(T_wc)
        cam = T_wc[:3, 3]
        dets: list[Detection] = []
        frame_mask = masks[i] if masks is not None else None
        for obj, box in zip(objects, corners):
            p = T_cw[:3, :3] @ np.asarray(obj.center, dtype=float) + T_cw[:3, 3]
            r_true = float(np.linalg.norm(p))
            if p[2] < min_range or r_true > max_range:
                continue
            if frame_mask is not None:
                ys, xs = np.nonzero(frame_mask == obj.id)
                if len(xs) < min_area:
                    continue
                x0, y0, x1, y1 = xs.min(), ys.min(), xs.max() + 1, ys.max() + 1
                if drop_border and (x0 == 0 or y0 == 0 or x1 == W or y1 == H):
                    continue
                area = int(len(xs))
            else:
                box_cam = box @ T_cw[:3, :3].T + T_cw[:3, 3]
                if np.any(box_cam[:, 2] <= 1e-3):
                    continue
                uv = _project(K, box_cam)
                x0, y0 = np.floor(uv.min(axis=0)).astype(int)
                x1, y1 = np.ceil(uv.max(axis=0)).astype(int)
                inside = x0 > 0 and y0 > 0 and x1 < W and y1 < H
                if drop_border and not inside:
                    continue
                x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
                area = int(max(x1 - x0, 0) * max(y1 - y0, 0))
                if area < min_area:
                    continue
                if callable(visibility):
                    if not visibility(i, obj):
                        continue
                elif _occluded(cam, obj, objects):
                    continue
            uv_noisy = _project(K, p) + rng.normal(0.0, pixel_sigma, 2)
            ray = np.linalg.solve(K, np.array([uv_noisy[0], uv_noisy[1], 1.0]))
            bearing = ray / np.linalg.norm(ray)
            rng_sigma = range_sigma + range_sigma_quadratic * r_true**2
            measured_range = max(r_true + rng.normal(0.0, rng_sigma), 1e-3)
            latent = prototypes[int(obj.appearance_id)] + rng.normal(0.0, latent_noise / np.sqrt(latent_dim), latent_dim)
            latent /= np.linalg.norm(latent)
            dets.append(
                Detection(
                    latent=latent,
                    pixel=(float(uv_noisy[0]), float(uv_noisy[1])),
                    bbox=(int(x0), int(y0), int(x1), int(y1)),
                    area=area,
                    bearing=bearing,
                    range=float(measured_range),
                    point=bearing * measured_range,
                    gt_object_id=int(obj.id),
                )
            )
        frames.append(FrameDetections(frame_index=i, timestamp=float(t), objects=dets, image_size=(W, H)))
    return frames
