"""Odometry of the camera from a pose topic: nav_msgs/Odometry, PoseStamped, PoseWithCovarianceStamped,
TransformStamped (or one edge of a tf topic).

The message moves a body frame (Odometry / TransformStamped: its child_frame_id); the camera's pose is
T_odom_cam = T_odom_body(t) T_body_cam, with T_body_cam from `--extrinsics x,y,z,qx,qy,qz,qw`, else the
static TF chain body -> camera, else the identity when the body is the camera frame itself. A
PoseStamped names no body: it needs `--extrinsics` unless the recording has no other frame than the camera's.

Noise: where the messages carry a covariance, the per-keyframe-step variances are the median growth of
the covariance diagonal between consecutive keyframes (a dead-reckoning covariance grows along the
drive), or the diagonal itself where it does not grow (a driver's constant per-message covariance).
"""

from __future__ import annotations

import numpy as np

from loss_slam_cli.datasets.sequence import PoseStream
from loss_slam_cli.datasets.tf_tree import TfBuffer, TfError
from loss_slam_cli.transforms import pose_matrix


def extrinsics_matrix(values: list[float]) -> np.ndarray:
    """T_base_cam from x,y,z,qx,qy,qz,qw (ValueError for anything else)."""
    if len(values) != 7 or not np.all(np.isfinite(values)):
        raise ValueError(f"expected 7 numbers x,y,z,qx,qy,qz,qw, got {len(values)}")
    q = np.asarray(values[3:], dtype=float)
    if np.linalg.norm(q) < 1e-9:
        raise ValueError("the quaternion qx,qy,qz,qw is zero")
    return pose_matrix(np.asarray(values[:3], dtype=float), q / np.linalg.norm(q))


def body_to_camera(stream: PoseStream, tf: TfBuffer | None, camera_frame: str, extrinsics: list[float]) -> tuple[np.ndarray, str]:
    """(T_body_cam, where it came from); ValueError (one line) when nothing gives it."""
    if extrinsics:
        return extrinsics_matrix(extrinsics), "--extrinsics"
    body = stream.child_frame
    if body and body == camera_frame:
        return np.eye(4), "identity (the topic moves the camera frame)"
    if body and tf and tf.has_frame(body) and camera_frame and tf.has_frame(camera_frame):
        try:
            if not tf.is_static(body, camera_frame):
                raise ValueError(f"the TF chain {tf.describe_chain(body, camera_frame)} is not static; pass --extrinsics")
            return tf.lookup(body, camera_frame, 0.0), f"TF {tf.describe_chain(body, camera_frame)}"
        except TfError as exc:
            raise ValueError(f"{exc}; pass --extrinsics x,y,z,qx,qy,qz,qw (T_{body}_{camera_frame})") from None
    frames = ", ".join(tf.frames) if tf else "none"
    moved = body or "an unnamed frame (PoseStamped)"
    raise ValueError(
        f"topic {stream.topic} moves {moved}, and no static TF chain links it to the camera frame "
        f"{camera_frame or '(unknown)'} (TF frames: {frames}); pass --extrinsics x,y,z,qx,qy,qz,qw (T_base_cam)"
    )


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
