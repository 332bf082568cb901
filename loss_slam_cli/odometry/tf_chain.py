"""Odometry of the camera from a recording's TF tree: T_odom_cam(t) = T_odom_base(t) T_base_cam.

The chain runs from the odometry frame (`odom`, `--odom-frame`) to the camera frame (the images' header
frame_id) through whatever the tree holds: the wheel odometry's dynamic odom -> base_link on /tf and the
camera's static mounting on /tf_static. Every edge is interpolated at the keyframe stamp (datasets/tf_tree.py).
"""

from __future__ import annotations

import numpy as np

from loss_slam_cli.datasets.tf_tree import TfBuffer, TfError


def tf_chain_available(tf: TfBuffer | None, odom_frame: str, camera_frame: str) -> str | None:
    """Why the chain cannot serve odometry (one line), or None when it can."""
    if not tf:
        return "the recording has no /tf or /tf_static"
    if not camera_frame:
        return "the images have no header frame_id (the camera frame); pass --camera-frame"
    if not tf.has_frame(odom_frame):
        return f"no frame {odom_frame!r} in the TF tree (frames: {', '.join(tf.frames)}); see --odom-frame"
    try:
        tf.chain(odom_frame, camera_frame)
    except TfError as exc:
        return str(exc)
    if tf.is_static(odom_frame, camera_frame):
        return f"the TF chain {tf.describe_chain(odom_frame, camera_frame)} is all static: it does not move"
    return None


def tf_chain_poses(tf: TfBuffer, odom_frame: str, camera_frame: str, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,4,4) T_odom_cam at the stamps and which the buffer covers (the others are skipped keyframes)."""
    return tf.lookup_where(odom_frame, camera_frame, np.asarray(stamps, dtype=float))
