"""The batch back end: the incremental `slam.Backend` fed the keyframes of a detections file in order."""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from loss_slam_cli.detections import FrameDetections
from loss_slam_cli.errors import UsageError
from loss_slam_cli.slam.backend import Backend, KeyframeEstimate, OdometryNoise, SlamParams, SlamResult
from loss_slam_cli.keyframe_odometry import KeyframeOdometry


def backend_label(params: SlamParams, upper: bool = False) -> str:
    """"em", "ml geometric-only" ("EM", "ML geometric-only" for progress): how outputs name the back end."""
    name = params.backend.upper() if upper else params.backend
    return f"{name}{' geometric-only' if params.gates.geometric_only else ''}"


def odometry_noise(odometry: KeyframeOdometry) -> OdometryNoise:
    """The source's per-keyframe sigmas (or covariance); the nominal keyframe period is the median step of the valid stamps."""
    valid = odometry.timestamps[odometry.valid]
    period = float(np.median(np.diff(valid))) if len(valid) > 1 else 1.0
    return OdometryNoise(odometry.sigma_rotation, odometry.sigma_translation, period, odometry.covariance,
                         source=f"odometry {odometry.label}")


def run_backend(
    frames: Sequence[FrameDetections],
    odometry: KeyframeOdometry,
    params: SlamParams,
    latent_dim: int,
    progress: Callable[[int, KeyframeEstimate | None], None] | None = None,
) -> SlamResult:
    """Every frame with odometry becomes a keyframe; `progress(frames_done, estimate or None if skipped)`."""
    if len(frames) != len(odometry.timestamps):
        raise ValueError("one odometry entry per detections frame is expected")
    backend = Backend(params, latent_dim, odometry_noise(odometry))
    skipped: list[int] = []
    for f, frame in enumerate(frames):
        estimate = None
        if odometry.valid[f]:
            estimate = backend.add_keyframe(frame.timestamp, odometry.poses[f], frame.objects, frame.frame_index)
        else:
            skipped.append(f)
        if progress:
            progress(f + 1, estimate)
    if not len(backend):
        raise UsageError("no keyframe has odometry: nothing to optimise")
    result = backend.finish()
    result.skipped_keyframes = skipped
    return result
