"""Umeyama, RPE pair selection, rotation angles and statistics, each against evo or exact values."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eval_helpers import ground_truth, perturbed
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.evaluate import (
    DeltaUnit,
    PoseRelation,
    align_poses,
    ape_errors,
    error_statistics,
    rpe_pairs,
    umeyama,
)
from loss_slam_cli.evaluate.metrics import parse_delta_unit, parse_pose_relation, rotation_angles

from evo.core import filters, geometry
from evo.core import metrics as evo_metrics


@pytest.mark.parametrize("with_scale", [False, True])
def test_umeyama_equals_evo(with_scale):
    rng = np.random.default_rng(0)
    for _ in range(20):
        src = rng.normal(size=(50, 3))
        R = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
        dst = 1.7 * src @ R.T + rng.normal(size=3) + rng.normal(0, 0.05, (50, 3))
        r, t, s = umeyama(src, dst, with_scale)
        r_evo, t_evo, s_evo = geometry.umeyama_alignment(src.T, dst.T, with_scale)
        assert np.allclose(r, r_evo, rtol=0, atol=1e-12)
        assert np.allclose(t, t_evo, rtol=1e-10, atol=1e-12)
        assert s == pytest.approx(s_evo, rel=1e-12)


def test_umeyama_recovers_a_known_similarity_exactly():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(10, 3))
    R = Rotation.from_euler("zyx", [30, -20, 10], degrees=True).as_matrix()
    dst = 0.25 * src @ R.T + [1.0, -2.0, 3.0]
    r, t, s = umeyama(src, dst, True)
    assert (
        np.allclose(r, R, atol=1e-12) and np.allclose(t, [1, -2, 3], atol=1e-12) and s == pytest.approx(0.25, rel=1e-12)
    )


@pytest.mark.parametrize("points", ["axis-line", "coincident"])
def test_umeyama_of_degenerate_points_fails_where_evo_fails(points):
    # evo's rank test is absolute (singular values > machine eps), so exactly degenerate sets fail
    src = np.outer(np.arange(10.0), [1.0, 0.0, 0.0]) if points == "axis-line" else np.ones((10, 3))
    with pytest.raises(geometry.GeometryException):
        geometry.umeyama_alignment(src.T, (src + 1).T)
    with pytest.raises(InputError, match="degenerate"):
        umeyama(src, src + 1, False)


def test_alignment_needs_three_poses():
    poses = ground_truth(10).poses()
    with pytest.raises(InputError, match="at least 3"):
        align_poses(poses[:2], poses[:2], align=True)
    with pytest.raises(InputError, match="at least 3"):
        align_poses(poses, poses, correct_scale=True, n_to_align=2)
    with pytest.raises(UsageError):
        align_poses(poses, poses, align=True, align_origin=True)


def test_scale_only_alignment_scales_positions_and_keeps_rotations():
    gt = ground_truth(60)
    est = perturbed(gt, seed=2, scale=3.0, rigid=False, position_noise=0.0, angle_noise=0.0)
    aligned, alignment = align_poses(gt.poses(), est.poses(), correct_scale=True)
    assert alignment.method == "scale" and alignment.scale == pytest.approx(1 / 3, rel=1e-9)
    assert np.allclose(aligned[:, :3, 3], gt.positions, atol=1e-9)
    assert np.array_equal(aligned[:, :3, :3], est.poses()[:, :3, :3])


def test_rotation_angles_are_accurate_near_zero_and_pi():
    for angle in (1e-9, 1e-6, 0.3, np.pi - 1e-7, np.pi):
        R = Rotation.from_rotvec(angle * np.array([0.6, 0.0, 0.8])).as_matrix()
        assert rotation_angles(R[None])[0] == pytest.approx(angle, rel=1e-7, abs=1e-15)


def test_ape_of_identical_trajectories_is_zero_for_every_relation():
    poses = ground_truth(30).poses()
    for relation in (
        PoseRelation.TRANSLATION,
        PoseRelation.ROTATION_ANGLE_DEG,
        PoseRelation.FULL,
        PoseRelation.ROTATION_PART,
    ):
        assert np.max(ape_errors(poses, poses, relation)) < 1e-12
    with pytest.raises(UsageError, match="RPE"):
        ape_errors(poses, poses, PoseRelation.POINT_DISTANCE_RATIO)


def _standing_still_poses():
    """A path with stops (repeated positions), where the nearest path distance has ties."""
    poses = ground_truth(120, seed=3).poses()
    poses[20:35, :3, 3] = poses[20, :3, 3]
    poses[70:90] = poses[70]
    return poses


@pytest.mark.parametrize("all_pairs", [False, True])
@pytest.mark.parametrize("delta", [0.25, 0.6, 2.0])
def test_path_pairs_equal_evo_with_stops(all_pairs, delta):
    poses = _standing_still_poses()
    theirs = filters.filter_pairs_by_path(list(poses), delta, delta * 0.1, all_pairs)
    ours = rpe_pairs(poses, delta, DeltaUnit.METRES, all_pairs, 0.1)
    assert [tuple(p) for p in ours.tolist()] == theirs


@pytest.mark.parametrize("all_pairs", [False, True])
@pytest.mark.parametrize("delta", [1, 4, 25])
def test_frame_pairs_equal_evo(all_pairs, delta):
    poses = ground_truth(53).poses()
    assert [tuple(p) for p in rpe_pairs(poses, delta, DeltaUnit.FRAMES, all_pairs).tolist()] == (
        filters.filter_pairs_by_index(list(poses), delta, all_pairs)
    )


@pytest.mark.parametrize("all_pairs", [False, True])
def test_angle_pairs_equal_evo(all_pairs):
    poses = _standing_still_poses()
    for delta_deg in (5.0, 30.0):
        theirs = filters.filter_pairs_by_angle(list(poses), delta_deg, delta_deg * 0.1, True, all_pairs)
        ours = rpe_pairs(poses, delta_deg, DeltaUnit.DEGREES, all_pairs, 0.1)
        assert [tuple(p) for p in ours.tolist()] == theirs


def test_rpe_delta_problems():
    poses = ground_truth(10).poses()
    with pytest.raises(InputError, match="no pose pairs"):
        rpe_pairs(poses, 20, DeltaUnit.FRAMES)
    with pytest.raises(UsageError, match="whole number"):
        rpe_pairs(poses, 1.5, DeltaUnit.FRAMES)
    with pytest.raises(UsageError, match="within"):
        rpe_pairs(poses, 200, DeltaUnit.DEGREES)


def test_statistics_equal_evo():
    rng = np.random.default_rng(4)
    for n in (1, 2, 7, 1000):
        errors = np.abs(rng.normal(0, 0.1, n))
        metric = evo_metrics.APE()
        metric.error = errors
        theirs = metric.get_all_statistics()
        ours = error_statistics(errors).as_dict()
        for key, value in theirs.items():
            assert ours[key] == pytest.approx(float(value), rel=1e-12, abs=0), key
        assert ours["count"] == n


def test_statistics_definitions():
    s = error_statistics(np.array([3.0, 4.0]))
    assert (s.rmse, s.mean, s.median, s.std, s.min, s.max, s.sse) == (
        pytest.approx(np.sqrt(12.5)),
        3.5,
        3.5,
        0.5,
        3.0,
        4.0,
        25.0,
    )
    with pytest.raises(ValueError):
        error_statistics(np.array([]))


def test_relation_and_unit_names():
    assert parse_pose_relation("trans") is PoseRelation.TRANSLATION
    assert parse_pose_relation("rot") is PoseRelation.ROTATION_ANGLE_DEG
    assert parse_pose_relation("angle_rad") is PoseRelation.ROTATION_ANGLE_RAD  # evo's -r spelling
    assert parse_pose_relation("full_transformation") is PoseRelation.FULL
    with pytest.raises(UsageError, match="unknown pose relation"):
        parse_pose_relation("rotation")
    assert parse_delta_unit("m") is DeltaUnit.METRES and parse_delta_unit("frames") is DeltaUnit.FRAMES
    with pytest.raises(UsageError):
        parse_delta_unit("km")
