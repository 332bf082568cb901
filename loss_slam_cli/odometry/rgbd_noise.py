"""The noise model the built-in RGB-D odometry states: one keyframe step's 6x6 covariance, measured.

The VO's errors are neither independent between axes nor from step to step (docs/odometry.md, measured with
bench/vo_em.py against the sim's ground truth):
- between axes: a registration that tilts the camera also lifts it (pitch rx and vertical ty correlate at
  0.78), and one that turns it slides it sideways and forwards (yaw ry against tx and tz, -0.54 and -0.37):
  the point-to-plane ICP in front of a floor and far walls trades one for the other;
- in time: the errors are slow biases; over a window of 10 keyframe steps their variance is 3.4-5.9 times
  what 10 independent steps would give (1.3-1.7 times over 2 steps), so a model of independent steps
  overstates how well the VO holds over the many keyframes a landmark is re-observed across.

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
    [2.06, 0.182, 0.519, 0.0782, 4.75, 0.491],
    [0.182, 1.27, -0.246, -2.29, -0.43, -1.13],
    [0.519, -0.246, 2.14, 0.175, 0.884, 0.117],
    [0.0782, -2.29, 0.175, 14.1, 3.6, -3],
    [4.75, -0.43, 0.884, 3.6, 18, 3.34],
    [0.491, -1.13, 0.117, -3, 3.34, 7.26],
])
# The window: of 5 (1 s), 10 and 20 keyframe steps, and of one factor for all axes (2 to 12), the model whose EM
# estimate was the least worse than the VO at its worst over the tuning seeds (em / vo 0.909 at most, 0.769 median).
WINDOW = 10  # keyframe steps (2 s at 5 Hz)
BIAS_INFLATION = np.array([4.21, 3.69, 3.56, 3.86, 5.91, 3.44])  # per axis, at WINDOW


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
