"""T_body_cam: where the camera sits on the body a pose topic (odometry or ground truth) moves.

`--extrinsics x,y,z,qx,qy,qz,qw` when given, else the static TF chain body -> camera, else the identity when
the body is the camera frame itself; anything else is a one-line error asking for `--extrinsics`.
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
