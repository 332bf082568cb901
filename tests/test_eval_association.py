"""Timestamp association: the same pairs as evo's sync, including ties, many-to-one and unsorted stamps."""

from __future__ import annotations

import numpy as np
import pytest

from eval_helpers import ground_truth
from loss_slam_cli.errors import InputError
from loss_slam_cli.evaluate import associate_trajectories, nearest_time_matches
from loss_slam_cli.trajectory import Trajectory

from evo.core import sync


def _evo_pairs(query, target, max_diff, offset):
    a, b = sync.matching_time_indices(np.array(query, float), np.array(target, float), max_diff, offset)
    return list(a), list(b)


def _ours(query, target, max_diff, offset):
    a, b = nearest_time_matches(query, target, max_diff, offset)
    return a.tolist(), b.tolist()


def test_random_stamp_sets_match_evo_exactly():
    rng = np.random.default_rng(0)
    for trial in range(300):
        # binary-fraction grids make exact ties (half-way stamps, |diff| == max_diff) frequent
        grid = 1 / 64
        query = np.sort(rng.integers(0, 200, rng.integers(1, 40)) * grid) + 1e3 * (trial % 3)
        target = np.sort(rng.integers(0, 200, rng.integers(1, 40)) * grid) + 1e3 * (trial % 3)
        max_diff = float(rng.choice([0.0, grid / 2, grid, 2 * grid, 0.01]))
        offset = float(rng.choice([0.0, grid, -3 * grid, 0.013]))
        assert _ours(query, target, max_diff, offset) == _evo_pairs(query, target, max_diff, offset), trial


def test_half_way_stamp_takes_the_earlier_pose_like_evo():
    query, target = [1.5], [1.0, 2.0]
    assert _ours(query, target, 0.5, 0.0) == _evo_pairs(query, target, 0.5, 0.0) == ([0], [0])


def test_several_queries_may_share_one_target_like_evo():
    query, target = [0.99, 1.0, 1.01], [1.0, 5.0]
    assert _ours(query, target, 0.02, 0.0) == _evo_pairs(query, target, 0.02, 0.0) == ([0, 1, 2], [0, 0, 0])


def test_query_past_the_last_target_within_max_diff_matches_it():
    query, target = [2.005], [1.0, 2.0]
    assert _ours(query, target, 0.01, 0.0) == _evo_pairs(query, target, 0.01, 0.0) == ([0], [1])


def test_unsorted_target_falls_back_to_brute_force_like_evo():
    rng = np.random.default_rng(1)
    for trial in range(50):
        query = np.sort(rng.uniform(0, 10, 30))
        target = rng.uniform(0, 10, 25)
        target[3] = target[7]  # duplicate: the first minimum wins
        assert _ours(query, target, 0.2, 0.05) == _evo_pairs(query, target, 0.2, 0.05), trial


def _evo_trajectory(traj: Trajectory):
    from evo.core.trajectory import PoseTrajectory3D

    return PoseTrajectory3D(traj.positions, np.roll(traj.quaternions, 1, axis=1), traj.timestamps)


@pytest.mark.parametrize("n_ref, n_est", [(50, 80), (80, 50), (60, 60)])
def test_shorter_trajectory_is_the_query_and_offset_goes_to_the_estimate(n_ref, n_est):
    rng = np.random.default_rng(n_ref * 100 + n_est)
    gt = ground_truth(120, rate=30.0, seed=3)
    ref = gt.subset(np.sort(rng.choice(120, n_ref, replace=False)))
    est = gt.subset(np.sort(rng.choice(120, n_est, replace=False)))
    est = Trajectory(est.timestamps + 0.1 + rng.uniform(-0.004, 0.004, n_est), est.positions, est.quaternions)
    ours = associate_trajectories(ref, est, max_diff=0.02, offset=-0.1)
    evo_ref, evo_est = sync.associate_trajectories(
        _evo_trajectory(ref), _evo_trajectory(est), max_diff=0.02, offset_2=-0.1
    )
    assert np.array_equal(ours.reference.timestamps, evo_ref.timestamps)
    assert np.array_equal(ours.estimate.timestamps, evo_est.timestamps)
    assert np.array_equal(ours.reference.positions, evo_ref.positions_xyz)
    assert np.array_equal(ours.reference_indices, np.searchsorted(ref.timestamps, ours.reference.timestamps))


def test_equal_lengths_query_the_estimate_like_evo():
    ref = Trajectory([1.0, 2.0, 3.0], np.zeros((3, 3)), np.tile([0, 0, 0, 1.0], (3, 1)))
    est = Trajectory([1.0, 1.004, 5.0], np.zeros((3, 3)), np.tile([0, 0, 0, 1.0], (3, 1)))
    ours = associate_trajectories(ref, est, max_diff=0.01)
    evo_ref, evo_est = sync.associate_trajectories(_evo_trajectory(ref), _evo_trajectory(est), max_diff=0.01)
    assert ours.reference_indices.tolist() == [0, 0] and ours.estimate_indices.tolist() == [0, 1]
    assert np.array_equal(ours.estimate.timestamps, evo_est.timestamps)
    assert np.array_equal(ours.reference.timestamps, evo_ref.timestamps)


def test_time_range_crops_the_reference_and_indices_point_into_the_uncropped_one():
    gt = ground_truth(100, seed=4)
    t_start, t_end = gt.timestamps[10], gt.timestamps[60]
    a = associate_trajectories(gt, gt, t_start=t_start, t_end=t_end)
    assert a.reference_indices.tolist() == list(range(10, 61))
    assert np.array_equal(a.estimate.timestamps, gt.timestamps[10:61])


def test_no_overlap_is_an_input_error_that_names_both_spans():
    gt = ground_truth(20, seed=5)
    late = Trajectory(gt.timestamps + 100.0, gt.positions, gt.quaternions)
    with pytest.raises(InputError, match="no overlap in time"):
        associate_trajectories(gt, late)
    # the right offset makes them overlap again
    assert len(associate_trajectories(gt, late, offset=-100.0)) == 20


def test_time_range_without_reference_poses_is_an_input_error():
    gt = ground_truth(20, seed=6)
    with pytest.raises(InputError, match="no reference poses"):
        associate_trajectories(gt, gt, t_start=gt.timestamps[-1] + 1)
    with pytest.raises(InputError, match="after t_end"):
        associate_trajectories(gt, gt, t_start=5.0, t_end=1.0)
