"""The paper's noisy-odometry protocol: per-axis step errors with the requested std, chained from the first pose."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loss_slam_cli.odometry.noisy_gt import add_odometry_noise
from loss_slam_cli.sim.path import loop_trajectory
from loss_slam_cli.transforms import invert

GT = loop_trajectory(3001, 3)


def step_errors(gt, odom):
    """Per step: inv(gt step) @ odometry step, as (x, y, z, roll, pitch, yaw)."""
    P, O = gt.poses(), odom.poses()
    gt_steps = invert(P[:-1]) @ P[1:]
    od_steps = invert(O[:-1]) @ O[1:]
    E = invert(gt_steps) @ od_steps
    return np.hstack([E[:, :3, 3], Rotation.from_matrix(E[:, :3, :3]).as_euler("xyz")])


@pytest.mark.parametrize("multiplier", [1.0, 4.0])
def test_step_errors_have_the_requested_std_per_axis(multiplier):
    odom = add_odometry_noise(GT, multiplier, seed=3)
    err = step_errors(GT, odom)
    std = 0.001 * multiplier
    n = len(err)
    assert np.allclose(err.std(axis=0), std, rtol=0.08)  # 3000 samples: the std's own spread is ~1.3 %
    assert np.all(np.abs(err.mean(axis=0)) < 4 * std / np.sqrt(n))
    assert np.abs(np.corrcoef(err.T) - np.eye(6)).max() < 0.1  # independent axes
    assert np.array_equal(odom.timestamps, GT.timestamps)
    assert np.allclose(odom.poses()[0], GT.poses()[0], atol=1e-12)  # chained from the first GT pose


def test_base_std_scales_and_the_realisation_is_shared_across_multipliers():
    e1 = step_errors(GT, add_odometry_noise(GT, 1.0, seed=9))
    e3 = step_errors(GT, add_odometry_noise(GT, 3.0, seed=9))
    assert np.allclose(e3[:, :3], 3 * e1[:, :3], atol=1e-9)
    e_base = step_errors(GT, add_odometry_noise(GT, 1.0, seed=9, base_std=0.01))
    assert np.allclose(e_base.std(axis=0), 0.01, rtol=0.08)


def test_multiplier_zero_is_the_ground_truth_exactly():
    odom = add_odometry_noise(GT, 0.0, seed=1)
    assert np.array_equal(odom.positions, GT.positions)
    assert np.array_equal(odom.quaternions, GT.quaternions)
    assert np.array_equal(odom.timestamps, GT.timestamps)


def test_seeded_and_drifting():
    a = add_odometry_noise(GT, 2.0, seed=1)
    b = add_odometry_noise(GT, 2.0, seed=1)
    c = add_odometry_noise(GT, 2.0, seed=2)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.quaternions, b.quaternions)
    assert not np.allclose(a.positions, c.positions)
    drift = np.linalg.norm(a.positions - GT.positions, axis=1)
    assert drift[-1] > drift[10]  # errors accumulate along the chain
    with pytest.raises(ValueError):
        add_odometry_noise(GT, -1.0, seed=0)
