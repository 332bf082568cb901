"""The noise model the built-in RGB-D odometry states: one keyframe step's 6x6 covariance, measured.

The VO's errors are neither independent between axes nor from step to step (docs/odometry.md, measured with
bench/vo_em.py against the sim's ground truth):
- between axes: a registration that tilts the camera also lifts it (pitch rx and vertical ty correlate at
  0.92), and one that turns it slides it sideways and forwards (yaw ry against tx and tz, -0.51 and -0.56):
  the point-to-plane ICP in front of a floor and far walls trades one for the other;
- in time: the errors are slow biases; over a window of n keyframe steps their variance grows faster
  than n (pitch and vertical about 0.85 n^2), so a model of independent steps overstates how well the VO
  holds over the many keyframes a landmark is re-observed across.

So the stated covariance of a step over n frames is n * D M D: M the per-frame second moment of the
keyframe-step error (bias included), D = diag(sqrt(BIAS_INFLATION)), the variance ratio of the error over
a window of WINDOW keyframe steps to WINDOW independent steps, per axis. A fallback (constant-velocity)
frame counts `fallback_inflation` frames. Order: gtsam's Pose3 tangent (rx, ry, rz, tx, ty, tz), the
camera optical frame (x right, y down, z forward) at the step's end.
"""

from __future__ import annotations

import numpy as np

# Measured on sim seeds 5131-5135 (30 Hz, 300 frames, drive 0.15: the shape of tests/test_odometry_rgbd.py; used
# by no test or default): `python bench/vo_em.py measure --seeds 5131,5132,5133,5134,5135`
# (bench/results/vo_em_measure.json). Re-measure whenever the VO's registration changes.
FRAME_SECOND_MOMENT = 1e-8 * np.array([  # rad^2, rad m, m^2 per frame
    [2.28, -0.333, 0.745, 4.20, 7.90, 1.75],
    [-0.333, 4.00, -0.526, -7.27, -2.62, -4.88],
    [0.745, -0.526, 2.31, 2.48, 4.51, 1.36],
    [4.20, -7.27, 2.48, 51.0, 15.3, -3.27],
    [7.90, -2.62, 4.51, 15.3, 32.5, 10.2],
    [1.75, -4.88, 1.36, -3.27, 10.2, 19.2],
])
# The window: of 5 (1 s), 10 and 20 keyframe steps, and of one factor for all axes (2 to 12), the model whose EM
# estimate was the least worse than the VO at its worst over the tuning seeds (em / vo 0.909 at most, 0.769 median).
WINDOW = 10  # keyframe steps (2 s at 5 Hz)
BIAS_INFLATION = np.array([8.49, 2.91, 2.98, 4.61, 8.50, 5.10])  # per axis, at WINDOW


def keyframe_step_covariance(fallback_frames: list[int], frame_stamps: np.ndarray, keyframe_stamps: np.ndarray,
                             fallback_inflation: float) -> np.ndarray:
    """The stated 6x6 covariance of one keyframe step: the mean frame count of the run's keyframe steps
    (fallback frames weighted) times the inflated per-frame moment."""
    weight = np.ones(len(frame_stamps))
    weight[fallback_frames] = fallback_inflation
    cum = np.concatenate([[0.0], np.cumsum(weight[1:])])
    idx = np.clip(np.searchsorted(frame_stamps, keyframe_stamps), 0, len(frame_stamps) - 1)
    per_step = np.diff(cum[idx])
    frames = float(np.mean(per_step)) if len(per_step) and np.mean(per_step) > 0 else 1.0
    d = np.sqrt(BIAS_INFLATION)
    return frames * FRAME_SECOND_MOMENT * np.outer(d, d)


def step_sigmas(covariance: np.ndarray) -> tuple[float, float]:
    """(rotation, translation): the root of the mean variance per axis, what report.json names."""
    v = np.diag(covariance)
    return float(np.sqrt(v[:3].mean())), float(np.sqrt(v[3:].mean()))
