"""Small hand-made worlds and exact (float64) geometry for the sim tests."""

import numpy as np

from loss_slam_cli.sim.path import camera_pose, loop_trajectory
from loss_slam_cli.sim.render import RenderParams, default_intrinsics, render
from loss_slam_cli.sim.world import Appearance, SimObject, World, make_world

NOISE_FREE = RenderParams(rgb_noise=0.0, depth_noise=(0.0, 0.0, 0.4), dropout=0.0, edge_dropout=0.0,
                          grazing_angle=90.0, max_range=20.0, min_range=0.0, disparity_step=0.0)


def photo_room_view(keyframe: int, width: int, height: int):
    """Sim world 7 with photographed room surfaces seen from keyframe `keyframe` of a 20-frame loop:
    (world, pose, K, rgb, depth, ids as int64)."""
    world = make_world(7, room_texture="photo")
    K = default_intrinsics(width, height)
    pose = loop_trajectory(20, loops=1).poses()[keyframe]
    rgb, depth, ids = render(world, pose, K, width, height, np.random.default_rng(4))
    return world, pose, K, rgb, depth, ids.astype(np.int64)


def one_object_world(obj: SimObject | None, pattern: str = "checker") -> World:
    app = Appearance(1, pattern, np.array([[0.9, 0.1, 0.1], [0.1, 0.1, 0.9]]), 0.1, np.array([0.6, 0.0, 0.8]))
    return World([] if obj is None else [obj], np.array([8.0, 6.0, 2.6]), [app], seed=0)


def look(x: float, y: float, z: float, heading: float = 0.0) -> np.ndarray:
    return camera_pose(x, y, heading, z)


def pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)


def surface_distance(obj: SimObject, p_world: np.ndarray) -> np.ndarray:
    """Signed distance of world points (N,3) to the object's surface (exact SDF)."""
    R = obj.rotation()
    p = (p_world - obj.center) @ R
    h = obj.half_size
    if obj.shape == "sphere":
        return np.linalg.norm(p, axis=1) - h[0]
    if obj.shape == "cylinder":
        d = np.stack([np.hypot(p[:, 0], p[:, 1]) - h[0], np.abs(p[:, 2]) - h[2]], axis=1)
    else:
        d = np.abs(p) - h
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=1)
    return outside + np.minimum(d.max(axis=1), 0.0)
