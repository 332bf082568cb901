"""The contract between the odometry stage (odometry/) and the back end (slam/): poses at the keyframes."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from loss_slam_cli.trajectory import Trajectory


@dataclass
class KeyframeOdometry:
    """Odometry poses T_world_cam at the keyframes that have one, with the noise of one keyframe step."""

    timestamps: np.ndarray  # (N,) all keyframe stamps
    poses: np.ndarray  # (N,4,4); undefined where ~valid
    valid: np.ndarray  # (N,) bool
    sigma_rotation: float  # rad per keyframe step
    sigma_translation: float  # m per keyframe step
    label: str  # the source: tf | topic:NAME | file | rgbd | noisy-gt:M:SEED | a TUM path
    details: dict[str, Any] = field(default_factory=dict)  # what report.json records about the source
    # 6x6 covariance of one keyframe step (rx, ry, rz, tx, ty, tz), where the source knows how its axes' errors
    # go together (the built-in VO); None: diagonal from the two sigmas
    covariance: np.ndarray | None = None

    def trajectory(self) -> Trajectory:
        return Trajectory.from_poses(self.timestamps[self.valid], self.poses[self.valid])
