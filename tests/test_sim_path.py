"""The robot's loops: camera optical frame, horizontal and forward-looking, 5 Hz keyframes."""

import numpy as np

from loss_slam_cli.sim.path import WEAVE_AMPLITUDE, loop_trajectory


def test_camera_optical_frame_looks_forward_horizontally():
    traj = loop_trajectory(300, 3, axes=(2.4, 1.6), height=0.7)
    P = traj.poses()
    R = P[:, :3, :3]
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, :, 1], [0, 0, -1], atol=1e-9)  # image y points down
    assert np.allclose(R[:, 2, 2], 0, atol=1e-9)  # optical axis horizontal
    assert np.allclose(P[:, 2, 3], 0.7)
    step = np.diff(P[:, :3, 3], axis=0)
    forward = np.einsum("ni,ni->n", step / np.linalg.norm(step, axis=1, keepdims=True), R[:-1, :, 2])
    assert forward.min() > 0.99  # the camera looks where the robot drives
    speed = np.linalg.norm(step, axis=1)
    assert speed.max() / speed.min() < 1.01  # constant speed


def test_five_hertz_three_loops_on_the_ellipse():
    traj = loop_trajectory(600, 3, axes=(2.4, 1.6))
    assert np.allclose(np.diff(traj.timestamps), 0.2, atol=1e-6)
    assert traj.timestamps[0] > 1e9
    P = traj.poses()
    heading = np.unwrap(np.arctan2(P[:, 1, 2], P[:, 0, 2]))
    turns = (heading[-1] - heading[0]) / (2 * np.pi)
    assert 2.9 < turns < 3.0  # counter-clockwise, the last keyframe one step short of closing the third loop
    x, y = P[:, 0, 3], P[:, 1, 3]
    ellipse = np.hypot(x / 2.4, y / 1.6)
    assert np.all(np.abs(ellipse - 1) < 1.2 * WEAVE_AMPLITUDE / 1.6)
    # the loops revisit the same places, but not on identical paths
    assert not np.allclose(P[:200, :3, 3], P[200:400, :3, 3], atol=1e-3)
    assert np.linalg.norm(P[0, :3, 3] - P[200, :3, 3]) < 0.3
