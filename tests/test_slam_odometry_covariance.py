"""A full 6x6 odometry covariance (the built-in VO's, whose axes' errors go together) reaches the between factors
and the gate, and stating the correlation a source really has makes the estimate better than a diagonal."""

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from slam_helpers import corridor, obj, run

from loss_slam_cli.errors import UsageError
from loss_slam_cli.keyframe_odometry import KeyframeOdometry
from loss_slam_cli.pipeline.accuracy import ape_rmse
from loss_slam_cli.pipeline.backend_loop import odometry_noise
from loss_slam_cli.slam.backend import OdometryNoise
from loss_slam_cli.transforms import invert

SD = np.array([0.0004, 0.0006, 0.0003, 0.004, 0.003, 0.002])  # rad, m per keyframe step
CORRELATION = np.eye(6)
for a, b, c in [(0, 4, 0.95), (1, 3, -0.8), (1, 5, -0.5)]:  # pitch-vertical, yaw-sideways, yaw-forward (as the VO's)
    CORRELATION[a, b] = CORRELATION[b, a] = c
COVARIANCE = CORRELATION * np.outer(SD, SD)


def test_the_step_model_is_the_covariance_times_the_keyframe_periods():
    noise = OdometryNoise(0.001, 0.01, 0.2, COVARIANCE)
    model, covariance = noise.step_model(0.41)  # two nominal periods
    assert np.allclose(covariance, 2 * COVARIANCE)
    assert isinstance(model, gtsam.noiseModel.Gaussian)
    assert np.allclose(model.covariance(), 2 * COVARIANCE)
    diagonal, cov = OdometryNoise(0.001, 0.01, 0.2).step_model(0.2)
    assert np.allclose(diagonal.sigmas(), [0.001] * 3 + [0.01] * 3) and np.allclose(cov, np.diag(diagonal.sigmas() ** 2))


def test_a_covariance_that_is_not_positive_definite_is_a_one_line_error_naming_the_source():
    bad = COVARIANCE.copy()
    bad[0, 4] = bad[4, 0] = 2 * SD[0] * SD[4]  # correlation 2
    with pytest.raises(UsageError, match="odometry covariance of odometry rgbd: must be a symmetric positive definite 6x6") as err:
        odometry_noise(KeyframeOdometry(np.array([0.0, 0.2]), np.stack([np.eye(4)] * 2), np.ones(2, bool), 0.001, 0.01,
                                        "rgbd", covariance=bad))
    assert "\n" not in str(err.value)
    with pytest.raises(UsageError, match="of my VO"):
        OdometryNoise(0.001, 0.01, 0.2, np.eye(3), source="my VO")


def test_the_covariance_is_checked_once_not_on_every_keyframe(monkeypatch):
    """The check runs where the covariance enters (OdometryNoise); the per-keyframe step model reuses its model."""
    import loss_slam_cli.slam.backend as backend

    checks = []
    real = backend.checked_odometry_covariance
    monkeypatch.setattr(backend, "checked_odometry_covariance", lambda C, source: checks.append(source) or real(C, source))
    noise = OdometryNoise(0.001, 0.01, 0.2, COVARIANCE)
    models = [noise.step_model(0.2 * (1 + k % 2)) for k in range(50)]
    assert len(checks) == 1
    assert models[0][0] is models[2][0] and np.allclose(models[1][1], 2 * COVARIANCE)


def _correlated_odometry(gt, seed: int) -> np.ndarray:
    """Ground-truth keyframe steps, each times Exp(e), e ~ N(0, COVARIANCE) (rx, ry, rz, tx, ty, tz)."""
    rng = np.random.default_rng(seed)
    G = gt.poses()
    L = np.linalg.cholesky(COVARIANCE)
    poses = [G[0]]
    for i in range(1, len(G)):
        e = L @ rng.standard_normal(6)
        E = np.eye(4)
        E[:3, :3], E[:3, 3] = Rotation.from_rotvec(e[:3]).as_matrix(), e[3:]
        poses.append(poses[-1] @ invert(G[i - 1]) @ G[i] @ E)
    return np.stack(poses)


def test_stating_the_cross_axis_correlation_beats_the_diagonal_of_its_sigmas():
    objects = [obj(k + 1, k + 1, -0.8 + 0.7 * k, 2.5 + 0.3 * (k % 2), 0.25) for k in range(6)]
    gt, frames = corridor(objects, n_frames=40, step=0.06)
    sigma_r, sigma_t = np.sqrt(np.mean(SD[:3] ** 2)), np.sqrt(np.mean(SD[3:] ** 2))
    full, diagonal = [], []
    for seed in range(6):
        poses = _correlated_odometry(gt, seed)
        valid = np.ones(len(gt), bool)
        for out, covariance in ((full, COVARIANCE), (diagonal, None)):
            odometry = KeyframeOdometry(gt.timestamps, poses, valid, sigma_r, sigma_t, "test", covariance=covariance)
            out.append(ape_rmse(gt, run(frames, odometry).trajectory, align=False))
    assert np.mean(full) < 0.95 * np.mean(diagonal), (full, diagonal)  # 0.916 here; identical if it were ignored
