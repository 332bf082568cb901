"""The robot's drive: loops around the room's centre, a forward-looking horizontal camera, keyframes at 5 Hz.

The trajectory is the pose of the **camera optical frame** (x right, y down, z forward) in the world
(z up), like TUM RGB-D's groundtruth.txt; there is no separate body frame. The robot drives
counter-clockwise along the ellipse x^2/a^2 + y^2/b^2 = 1 at constant speed, with a smooth sideways
weave (a few cm) whose phase differs from loop to loop, so the loops revisit the same places
from slightly different viewpoints.
"""

from __future__ import annotations

import math

import numpy as np

from loss_slam_cli.trajectory import Trajectory

START_STAMP_NS = 1_700_000_000 * 10**9  # a plausible epoch; never 0 (an empty ROS header stamp)
WEAVE_AMPLITUDE = 0.08  # m
WEAVE_CYCLES_PER_LOOP = 2.7  # not an integer: each loop weaves differently


def camera_pose(x: float, y: float, heading: float, height: float) -> np.ndarray:
    """T_world_cam of a horizontal camera at (x, y, height) looking along `heading` (rad from +x)."""
    c, s = math.cos(heading), math.sin(heading)
    T = np.eye(4)
    # columns: camera x (right), y (down), z (forward) in world coordinates
    T[:3, 0] = (s, -c, 0.0)
    T[:3, 1] = (0.0, 0.0, -1.0)
    T[:3, 2] = (c, s, 0.0)
    T[:3, 3] = (x, y, height)
    return T


def keyframe_stamps(n_frames: int, rate: float = 5.0) -> np.ndarray:
    """Timestamps (s) of n_frames keyframes at `rate` Hz, on whole nanoseconds."""
    step_ns = round(1e9 / rate)
    return (START_STAMP_NS + step_ns * np.arange(n_frames, dtype=np.int64)) / 1e9


def loop_trajectory(
    n_frames: int,
    loops: int = 3,
    axes: tuple[float, float] = (2.4, 1.6),
    height: float = 0.7,
    rate: float = 5.0,
    weave_phase: float = 0.0,
) -> Trajectory:
    """n_frames keyframe poses spread evenly (by arc length) over `loops` laps of the weaving ellipse.

    weave_phase (rad) shifts the sideways weave: each world seed drives its own variant of the loops."""
    if n_frames < 2:
        raise ValueError("a trajectory needs at least 2 frames")
    if loops < 1:
        raise ValueError("loops must be >= 1")
    a, b = axes
    dense = 4096 * loops
    th = np.linspace(0.0, 2 * math.pi * loops, dense + 1)
    ex, ey = a * np.cos(th), b * np.sin(th)
    # outward normal of the ellipse, for the weave
    nx, ny = b * np.cos(th), a * np.sin(th)
    norm = np.hypot(nx, ny)
    weave = WEAVE_AMPLITUDE * np.sin(th * WEAVE_CYCLES_PER_LOOP + weave_phase)
    px, py = ex + weave * nx / norm, ey + weave * ny / norm
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
    # keyframes at equal arc-length steps, the last one a step short of the start (the next lap would begin there)
    s = np.arange(n_frames) * (arc[-1] / n_frames)
    th_k = np.interp(s, arc, th)
    x = np.interp(th_k, th, px)
    y = np.interp(th_k, th, py)
    dx, dy = np.gradient(px), np.gradient(py)
    heading = np.arctan2(np.interp(th_k, th, dy), np.interp(th_k, th, dx))
    poses = np.stack([camera_pose(xi, yi, hi, height) for xi, yi, hi in zip(x, y, heading)])
    return Trajectory.from_poses(keyframe_stamps(n_frames, rate), poses)
