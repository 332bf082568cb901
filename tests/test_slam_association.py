"""Spatial index, same-frame exclusivity, DA-quality metrics, odometry sources."""

import numpy as np
import pytest

from loss_slam_cli.errors import UsageError
from loss_slam_cli.slam.association import GateCounts, Hypothesis, exclusive_assignment
from loss_slam_cli.slam.da_quality import association_quality
from loss_slam_cli.odometry.keyframes import odometry_at_keyframes, parse_odometry_spec
from loss_slam_cli.slam.spatial_index import SpatialGrid
from loss_slam_cli.trajectory import Trajectory


def test_grid_query_equals_brute_force_after_moves():
    rng = np.random.default_rng(3)
    grid = SpatialGrid(1.5)
    pts = rng.uniform(-10, 10, (400, 3))
    for i, p in enumerate(pts):
        grid.set(i, p)
    pts[::3] += rng.normal(0, 2.0, pts[::3].shape)  # move a third of them, some across cells
    for i in range(0, 400, 3):
        grid.set(i, pts[i])
    assert len(grid) == 400
    for _ in range(50):
        c, r = rng.uniform(-10, 10, 3), rng.uniform(0.1, 3.0)
        expected = sorted(np.nonzero(np.linalg.norm(pts - c, axis=1) <= r)[0].tolist())
        assert grid.query(c, r) == expected


def test_grid_query_reads_only_nearby_cells():
    grid = SpatialGrid(1.0)
    for i in range(1000):
        grid.set(i, np.array([10.0 * i, 0.0, 0.0]))
    assert grid.query(np.array([5000.2, 0.0, 0.0]), 1.0) == [500]
    assert len(grid._cells) == 1000  # one cell per point: a query touches 27 of them, not 1000


def test_exclusive_assignment_gives_a_landmark_to_the_detection_it_fits_best():
    hyps = [
        [Hypothesis(7, d2=1.0, log_likelihood=-1.0), Hypothesis(8, d2=2.0, log_likelihood=-2.0)],
        [Hypothesis(7, d2=0.2, log_likelihood=-0.2)],
        [Hypothesis(8, d2=3.0, log_likelihood=-3.0)],
    ]
    counts = GateCounts()
    primary, remaining = exclusive_assignment(hyps, counts)
    assert primary == [8, 7, None]  # detection 2 loses landmark 8 to detection 0 (better fit): new landmark
    assert [h.landmark for h in remaining[0]] == [8] and remaining[0][0].weight == pytest.approx(1.0)
    assert remaining[2] == []
    assert counts.excluded_same_frame == 2


def test_da_quality_counts_merges_and_duplicates():
    perfect = association_quality([(0, 1)] * 5 + [(1, 2)] * 5)
    assert perfect["precision"] == perfect["recall"] == 1.0
    assert perfect["duplicate_landmarks_per_object"] == perfect["merged_objects_per_landmark"] == 0.0
    merged = association_quality([(0, 1)] * 6 + [(0, 2)] * 4)  # one landmark holds two objects
    assert merged["precision"] == pytest.approx(0.6) and merged["recall"] == 1.0
    assert merged["merged_objects_per_landmark"] == 1.0 and merged["landmarks_with_merged_objects"] == 1
    dup = association_quality([(0, 1)] * 6 + [(1, 1)] * 4)  # one object split over two landmarks
    assert dup["precision"] == 1.0 and dup["recall"] == pytest.approx(0.6)
    assert dup["duplicate_landmarks_per_object"] == 1.0 and dup["pairwise_precision"] == 1.0
    assert dup["pairwise_recall"] == pytest.approx((15 + 6) / 45)
    assert association_quality([(0, None), (1, None)]) is None


def test_odometry_spec_parsing():
    s = parse_odometry_spec("noisy-gt:3", default_seed=4)
    assert (s.kind, s.multiplier, s.seed, s.label) == ("noisy-gt", 3.0, 4, "noisy-gt:3:4")
    assert parse_odometry_spec("noisy-gt:0.5:7").seed == 7
    assert parse_odometry_spec("dataset").kind == "dataset"
    for bad in ["noisy-gt", "noisy-gt:x", "noisy-gt:1:2:3", "/no/such/file.tum"]:
        with pytest.raises(UsageError):
            parse_odometry_spec(bad)


def test_odometry_at_keyframes_interpolates_short_gaps_and_skips_long_ones():
    t = np.array([0.0, 0.2, 0.4, 1.0, 3.0, 3.2])  # gaps: 0.6 s (short), 2.0 s (long)
    pos = np.stack([t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    traj = Trajectory(t, pos, np.tile([0, 0, 0, 1.0], (len(t), 1)))
    stamps = np.array([0.0, 0.2, 0.7, 1.0, 2.0, 3.0, 3.21, 3.5])
    poses, valid = odometry_at_keyframes(traj, stamps, max_gap=1.0)
    assert valid.tolist() == [True, True, True, True, False, True, True, False]
    assert poses[2][0, 3] == pytest.approx(0.7)  # interpolated inside the short gap
    assert poses[6][0, 3] == pytest.approx(3.2)  # 10 ms past the end: the end sample


def test_propagated_joint_marginal_equals_isam2_after_the_odometry_step():
    import gtsam
    from gtsam.symbol_shorthand import L, X

    from loss_slam_cli.slam.association import predicted_joint_covariance
    from loss_slam_cli.slam.graph import IncrementalGraph

    graph = IncrementalGraph(0.01, 1)
    x0 = gtsam.Pose3(gtsam.Rot3.Ypr(0.2, 0.05, -0.1), gtsam.Point3(0.5, -0.2, 0.3))
    graph.add_factor(gtsam.PriorFactorPose3(X(0), x0, gtsam.noiseModel.Diagonal.Sigmas(np.array([0.01, 0.02, 0.03, 0.1, 0.05, 0.02]))))
    graph.add_value(X(0), x0)
    for j, p in enumerate([np.array([3.0, 1.0, 0.5]), np.array([2.0, -1.5, 0.2])]):
        b = x0.transformTo(p)
        graph.add_factor(gtsam.BearingRangeFactor3D(X(0), L(j), gtsam.Unit3(b), float(np.linalg.norm(b)),
                                                    gtsam.noiseModel.Diagonal.Sigmas(np.array([0.01, 0.01, 0.1]))))
        graph.add_value(L(j), p)
    graph.update()
    step = gtsam.Pose3(gtsam.Rot3.Ypr(0.3, -0.02, 0.04), gtsam.Point3(0.4, 0.1, -0.05))
    Q = np.diag(np.array([0.02, 0.01, 0.03, 0.05, 0.04, 0.02]) ** 2)
    S_xx, S_xl, S_ll = predicted_joint_covariance(graph, 0, step, Q, [0, 1])
    graph.add_factor(gtsam.BetweenFactorPose3(X(0), X(1), step, gtsam.noiseModel.Gaussian.Covariance(Q)))
    graph.add_value(X(1), graph.pose(0).compose(step))
    graph.update()
    joint = graph.joint_marginal([X(1), L(0), L(1)])
    assert np.allclose(S_xx, joint.at(X(1), X(1)), rtol=1e-6, atol=1e-12)
    for j in (0, 1):
        assert np.allclose(S_xl[j], joint.at(X(1), L(j)), rtol=1e-6, atol=1e-12)
        assert np.allclose(S_ll[j], joint.at(L(j), L(j)), rtol=1e-6, atol=1e-12)


def test_the_gates_chi_square_quantile_is_scipy_stats_to_the_bit():
    from scipy.stats import chi2

    from loss_slam_cli.slam.chi_square import chi2_quantile

    for p in (1e-6, 0.01, 0.5, 0.9, 0.95, 0.99, 0.999, 1 - 1e-9):
        for dof in (1, 2, 3, 6):
            assert chi2_quantile(p, dof) == float(chi2.ppf(p, dof))
    for p in (0.0, 1.0, float("nan")):
        with pytest.raises(ValueError):
            chi2_quantile(p, 3)
