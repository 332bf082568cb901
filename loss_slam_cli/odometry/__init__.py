"""The odometry stage: the camera's motion between keyframes, from whatever the recording offers.

    odometry = resolve_keyframe_odometry(sequence, keyframe_stamps, cfg.dataset, cfg.slam)   # -> KeyframeOdometry
    check_odometry_available(sequence, cfg.dataset, cfg.slam)                               # -> "tf", fails fast

resolve.py (the choice, see its docstring) over the sources: tf_chain.py (TF chain odom -> camera),
pose_topic.py (Odometry / Pose topics + extrinsics + covariances), rgbd.py (OpenCV RGB-D visual
odometry on every frame), keyframes.py (TUM files, `--odometry` specs), noisy_gt.py (the paper's protocol).
"""

from loss_slam_cli.keyframe_odometry import KeyframeOdometry
from loss_slam_cli.odometry.resolve import check_odometry_available, choose_odometry, resolve_keyframe_odometry

__all__ = ["KeyframeOdometry", "check_odometry_available", "choose_odometry", "resolve_keyframe_odometry"]
