"""segment/lift.py: an object seen from opposite sides gives points that agree (object_centre), where the
visible surface's median depth gives two points about its diameter apart."""

from __future__ import annotations

import numpy as np
import pytest

from loss_slam_cli.detections import FrameDetections
from loss_slam_cli.segment.lift import CENTRE_FACTOR, frame_centres, lift_mask, object_centre

W, H, F = 320, 240, 262.5
K = np.array([[F, 0.0, (W - 1) / 2], [0.0, F, (H - 1) / 2], [0.0, 0.0, 1.0]])


def look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """T_world_cam of a camera at `position` looking at `target`, image y along world +y (down)."""
    z = (target - position) / np.linalg.norm(target - position)
    x = np.cross(np.array([0.0, 1.0, 0.0]), z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = position
    return T


def render(T: np.ndarray, shape: str, centre: np.ndarray, radius: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """(mask, depth) of a sphere or of a cylinder with its axis along world y, seen by camera T_world_cam."""
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    rays = np.stack([(u - K[0, 2]) / F, (v - K[1, 2]) / F, np.ones_like(u)], -1) @ T[:3, :3].T  # z = 1 in the camera
    o = T[:3, 3] - centre
    axes = [0, 1, 2] if shape == "sphere" else [0, 2]
    a = (rays[..., axes] ** 2).sum(-1)
    b = 2.0 * (rays[..., axes] * o[axes]).sum(-1)
    c = float((o[axes] ** 2).sum()) - radius**2
    disc = b**2 - 4 * a * c
    s = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0.0))) / (2 * a), np.nan)
    if shape == "cylinder":
        y = o[1] + s * rays[..., 1]
        s = np.where(np.abs(y) <= height / 2, s, np.nan)
    mask = np.isfinite(s) & (s > 0)
    return mask, np.where(mask, s, np.nan).astype(np.float32)  # s is the depth: the camera ray has z = 1


def world_points(T: np.ndarray, shape: str, centre: np.ndarray, radius: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """(surface median point, estimated centre) in the world, from one view."""
    mask, depth = render(T, shape, centre, radius, height)
    lifted = lift_mask(mask, depth, K, (H, W), 5)
    assert lifted is not None
    det = lifted.detection(np.ones(4) / 2)
    to_world = lambda p: T[:3, :3] @ p + T[:3, 3]  # noqa: E731
    return to_world(det.point), to_world(object_centre(det, F).point)


@pytest.mark.parametrize("shape, radius, height", [("sphere", 0.2, 0.0), ("cylinder", 0.18, 0.6)])
def test_opposite_views_agree_on_the_centre(shape: str, radius: float, height: float) -> None:
    centre = np.array([0.4, 0.1, 2.5])
    cameras = [np.array([0.0, 0.0, 0.0]), 2 * centre - np.array([0.0, 0.0, 0.0]) + np.array([0.0, -0.2, 0.0])]
    cameras.append(centre + np.array([2.2, -0.1, 0.3]))  # a third view from the side
    surface, estimate = zip(*(world_points(look_at(p, centre), shape, centre, radius, height) for p in cameras))
    spread = lambda pts: max(np.linalg.norm(a - b) for a in pts for b in pts)  # noqa: E731
    # the surface points are 1.4 (sphere) to 1.7 (cylinder) radii apart; the centres agree to a few cm (the
    # factor is a sphere's: a cylinder's centre stays 0.16 radii behind)
    assert spread(surface) > 1.2 * radius
    assert spread(estimate) < 0.3 * spread(surface)
    for p in estimate:
        assert np.linalg.norm(p - centre) < 0.3 * radius
    for p in surface:
        assert np.linalg.norm(p - centre) > 0.5 * radius


def test_object_centre_moves_along_the_ray_only() -> None:
    mask, depth = render(look_at(np.zeros(3), np.array([0.3, 0.0, 2.0])), "sphere", np.array([0.3, 0.0, 2.0]), 0.25, 0.0)
    det = lift_mask(mask, depth, K, (H, W), 5).detection(np.ones(4) / 2)
    moved = object_centre(det, F)
    half_width = 0.5 * (det.bbox[2] - det.bbox[0]) * det.point[2] / F
    assert moved.range == pytest.approx(det.range + CENTRE_FACTOR * half_width)
    assert np.allclose(moved.bearing, det.bearing) and np.allclose(moved.point, moved.bearing * moved.range)
    assert moved.pixel == det.pixel and moved.bbox == det.bbox and moved.area == det.area
    assert object_centre(det, F, factor=0.0) is det
    frame = frame_centres(FrameDetections(3, 1.5, [det, det], (W, H), 1), F)
    assert [o.range for o in frame.objects] == [moved.range] * 2
    assert (frame.frame_index, frame.timestamp, frame.image_size, frame.dropped_no_depth) == (3, 1.5, (W, H), 1)


def test_segment_moves_points_only_with_centre_points(tmp_path) -> None:
    """[segment] centre_points: the same cached segmentation, the points moved by object_centre; off: surface."""
    from segment_helpers import MemorySequence, paint_frame, write_store

    from loss_slam_cli.config import SegmentConfig
    from loss_slam_cli.detections import read_detections
    from loss_slam_cli.segment.run import segment_run

    frames = [paint_frame(seed=40 + i) for i in range(2)]
    run = tmp_path / "run"
    write_store(run, frames)
    plain = read_detections(segment_run(run, "memory", None, SegmentConfig(preset="fast"), progress=False,
                                        sequence=MemorySequence(frames)).path)
    moved = segment_run(run, "memory", None, SegmentConfig(preset="fast", centre_points=True), progress=False,
                        sequence=MemorySequence(frames))
    assert moved.reused == 2 and moved.computed == 0  # no new segmentation
    centred = read_detections(moved.path)
    fx = float(frames[0].K[0, 0])
    pairs = [(a, b) for fa, fb in zip(plain.frames, centred.frames) for a, b in zip(fa.objects, fb.objects)]
    assert pairs
    for a, b in pairs:
        assert b.range == pytest.approx(object_centre(a, fx).range, abs=2e-6) and b.range > a.range
        assert np.allclose(a.bearing, b.bearing, atol=1e-8) and a.bbox == b.bbox
