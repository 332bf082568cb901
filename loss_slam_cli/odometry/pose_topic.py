"""Odometry of the camera from a pose topic: nav_msgs/Odometry, PoseStamped, PoseWithCovarianceStamped,
TransformStamped (or one edge of a tf topic).

The message moves a body frame (Odometry / TransformStamped: its child_frame_id); the camera's pose is
T_odom_cam = T_odom_body(t) T_body_cam, with T_body_cam from datasets/extrinsics.py (`--extrinsics`, else
the static TF chain body -> camera, else the identity when the body is the camera frame itself). A
PoseStamped names no body: it needs `--extrinsics` unless the recording has no other frame than the camera's.

Noise: where the messages carry a covariance, the per-keyframe-step variances are the median growth of
the covariance diagonal between consecutive keyframes (a dead-reckoning covariance grows along the
drive), or the diagonal itself where it does not grow (a driver's constant per-message covariance).
"""

from __future__ import annotations

import numpy as np

from loss_slam_cli.datasets.sequence import PoseStream


def topic_poses(stream: PoseStream, T_body_cam: np.ndarray, poses_at_stamps: np.ndarray) -> np.ndarray:
    """T_odom_cam = T_odom_body T_body_cam for the body poses interpolated at the keyframes."""
    return poses_at_stamps @ T_body_cam


def covariance_sigmas(stream: PoseStream, stamps: np.ndarray) -> tuple[float, float] | None:
    """(rotation rad, translation m) per keyframe step from the messages' covariances, None where unset."""
    if stream.covariance is None:
        return None
    ts = stream.trajectory.timestamps
    idx = np.clip(np.searchsorted(ts, stamps), 0, len(ts) - 1)
    cov = stream.covariance[idx]
    growth = np.diff(cov, axis=0)
    if len(growth) and np.median(growth[:, :3].sum(axis=1)) > 0:
        var = np.median(np.clip(growth, 0.0, None), axis=0)
    else:
        var = np.median(cov, axis=0)
    sigma_t, sigma_r = float(np.sqrt(var[:3].mean())), float(np.sqrt(var[3:].mean()))
    if not (sigma_t > 0 and sigma_r > 0):
        return None
    return sigma_r, sigma_t
