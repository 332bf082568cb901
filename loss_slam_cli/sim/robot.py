"""The sim's robot as a real one records itself: a base on the floor, the camera on a mast, wheel odometry.

TF tree (REP 105 / REP 103 names): odom -> base_link (dynamic, noisy wheel odometry at `tf_rate` Hz on
/tf), base_link -> camera_link -> camera_color_optical_frame (static, on /tf_static). base_link is the
camera's ground point moved back by MOUNT_X along the heading, x forward, z up; camera_link is MOUNT_X
ahead of it at the camera's height; the optical frame is camera_link turned to x right, y down, z forward.
The odometry frame is where base_link started. The odometry's noise follows the paper's protocol
(odometry/noisy_gt.py) on every TF step, with a std scaled so that one 5 Hz keyframe step has the
keyframe std (0.001 x odom_noise per axis).

Motion capture (`mocap`): world -> odom on /tf at the same stamps, T_world_odom(t) = T_world_base(t)
T_odom_base(t)^-1 with the true base pose, so that the chain world -> odom -> base_link -> ... -> optical
frame is the camera's true pose (as a mocap-corrected localisation publishes map -> odom).
"""

from __future__ import annotations

import math

import numpy as np

from loss_slam_cli.datasets.write import TransformStream
from loss_slam_cli.odometry.noisy_gt import add_odometry_noise
from loss_slam_cli.trajectory import Trajectory
from loss_slam_cli.transforms import invert

WORLD, ODOM, BASE, CAMERA_LINK, OPTICAL = "world", "odom", "base_link", "camera_link", "camera_color_optical_frame"
MOUNT_X = 0.12  # m, camera ahead of the base's centre
KEYFRAME_RATE = 5.0
R_LINK_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # optical axes in camera_link


def mount(camera_height: float) -> tuple[np.ndarray, np.ndarray]:
    """(T_base_link, T_link_optical): the camera's static mounting."""
    T_base_link = np.eye(4)
    T_base_link[:3, 3] = (MOUNT_X, 0.0, camera_height)
    T_link_optical = np.eye(4)
    T_link_optical[:3, :3] = R_LINK_OPTICAL
    return T_base_link, T_link_optical


def base_poses(camera: np.ndarray, camera_height: float) -> np.ndarray:
    """T_world_base for camera poses T_world_optical."""
    T_base_link, T_link_optical = mount(camera_height)
    return camera @ invert(T_base_link @ T_link_optical)


def robot_transforms(camera_dense: Trajectory, camera_height: float, odom_noise: float, seed: int,
                     tf_rate: float) -> tuple[list[TransformStream], Trajectory]:
    """The TF streams of the drive (camera poses sampled at tf_rate) and the odometry T_odom_base."""
    base = base_poses(camera_dense.poses(), camera_height)
    odom_truth = Trajectory.from_poses(camera_dense.timestamps, invert(base[0])[None] @ base)
    std = 0.001 * math.sqrt(KEYFRAME_RATE / tf_rate)  # per TF step: one keyframe step has 0.001 x odom_noise
    odometry = add_odometry_noise(odom_truth, odom_noise, seed=seed, base_std=std)
    T_base_link, T_link_optical = mount(camera_height)
    t0 = camera_dense.timestamps[:1]
    static = [
        TransformStream(BASE, CAMERA_LINK, Trajectory.from_poses(t0, T_base_link[None]), static=True),
        TransformStream(CAMERA_LINK, OPTICAL, Trajectory.from_poses(t0, T_link_optical[None]), static=True),
    ]
    return [TransformStream(ODOM, BASE, odometry), *static], odometry


def mocap_transform(camera_dense: Trajectory, odometry: Trajectory, camera_height: float) -> TransformStream:
    """world -> odom at the odometry's stamps: the chain world -> camera is the true camera pose."""
    base = base_poses(camera_dense.poses(), camera_height)
    return TransformStream(WORLD, ODOM, Trajectory.from_poses(odometry.timestamps, base @ invert(odometry.poses())))
