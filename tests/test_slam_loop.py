"""The keyframe loop on small sim worlds with oracle detections: accuracy, association, robustness."""

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X

from loss_slam_cli.detections import FrameDetections
from loss_slam_cli.errors import OptimizationError
from loss_slam_cli.pipeline.accuracy import ape_rmse
from loss_slam_cli.slam.da_quality import association_quality
from loss_slam_cli.slam.graph import IncrementalGraph
from loss_slam_cli.odometry.keyframes import OdometrySpec, keyframe_odometry
from slam_helpers import corridor, landmark_of, loop_world, noisy_odometry, obj, run


@pytest.fixture(scope="module")
def room():
    return loop_world(seed=0, n_objects=12, frames=300)


def test_em_and_ml_beat_noisy_odometry(room):
    gt, dets = room
    odometry = noisy_odometry(gt, 3, seed=1)
    odo_ape = ape_rmse(gt, odometry.trajectory(), align=False)
    for backend in ("em", "ml"):
        result = run(dets, odometry, backend)
        ape = ape_rmse(gt, result.trajectory, align=False)
        assert ape < 0.5 * odo_ape, (backend, ape, odo_ape)
        quality = association_quality((o.landmark, o.gt_object_id) for o in result.observations)
        assert quality["precision"] == 1.0 and quality["recall"] > 0.95
        assert len(result.trajectory) == len(gt)


def test_same_inputs_give_identical_results(room):
    gt, dets = room
    a = run(dets[:120], noisy_odometry(gt.subset(np.arange(120)), 2, seed=5), "em")
    b = run(dets[:120], noisy_odometry(gt.subset(np.arange(120)), 2, seed=5), "em")
    assert np.array_equal(a.trajectory.positions, b.trajectory.positions)
    assert [o.landmark for o in a.observations] == [o.landmark for o in b.observations]


def test_geometric_only_merges_close_objects_that_the_latent_gate_separates():
    # B stands 10 cm behind A (along the line of sight); A is seen first, then only B
    A, B = obj(1, 1, 1.0, 2.5, 0.15), obj(2, 2, 1.0, 2.6, 0.15)
    gt, dets = corridor([A, B], 60, step=0.07, visible=lambda i, o: (o.id == 1) == (i < 30))
    odometry = noisy_odometry(gt, 2, seed=0)
    open_set = run(dets, odometry, "em")
    assert landmark_of(open_set, 1).isdisjoint(landmark_of(open_set, 2))
    assert len(open_set.landmarks) == 2 and open_set.gate_counts.rejected_latent > 0
    geometric = run(dets, odometry, "em", geometric_only=True)
    assert landmark_of(geometric, 1) == landmark_of(geometric, 2)  # both objects on one landmark
    q = association_quality((o.landmark, o.gt_object_id) for o in geometric.observations)
    assert q["merged_objects_per_landmark"] > 0 and q["precision"] < 0.7


def test_repeated_appearance_far_apart_does_not_merge():
    # same appearance, 1.2 m apart: inside the search radius, so the Mahalanobis gate must keep them apart
    A, B = obj(1, 5, 0.5, 2.5), obj(2, 5, 1.7, 2.5)
    gt, dets = corridor([A, B], 60, step=0.07, visible=lambda i, o: (o.id == 1) == (i < 30))
    result = run(dets, noisy_odometry(gt, 2, seed=0), "em")
    assert len(landmark_of(result, 1)) == 1 and len(landmark_of(result, 2)) == 1
    assert landmark_of(result, 1) != landmark_of(result, 2)
    assert result.gate_counts.rejected_mahalanobis > 0 and result.gate_counts.rejected_latent == 0


@pytest.mark.parametrize("backend", ["mm", "em"])
def test_ambiguous_detections_become_mixtures_and_still_land_on_their_object(backend):
    # two objects of one appearance 25 cm apart, with a large assumed pixel noise: some detections
    # (those seen while the twin is out of view) pass both gates and get a mixture factor
    A, B = obj(1, 1, 1.0, 2.5, 0.15), obj(2, 1, 1.25, 2.5, 0.15)
    gt, dets = corridor([A, B], 60, step=0.07)
    result = run(dets, noisy_odometry(gt, 2, seed=0), backend, pixel_sigma=10.0)
    assert result.association_counts()["mixture"] > 0
    q = association_quality((o.landmark, o.gt_object_id) for o in result.observations)
    assert q["precision"] == 1.0 and q["recall"] == 1.0 and len(result.landmarks) == 2


def test_an_observation_without_hypothesis_creates_exactly_one_landmark():
    A, B = obj(1, 1, 1.0, 2.5), obj(2, 2, 1.3, 2.5)  # B appears later, next to A, with another appearance
    gt, dets = corridor([A, B], 50, step=0.06, visible=lambda i, o: o.id == 1 or i >= 25)
    result = run(dets, noisy_odometry(gt, 1, seed=0), "ml")
    first = [o for o in result.observations if o.kind == "new"]
    assert [o.gt_object_id for o in first] == [1, 2]
    b_first = next(i for i, f in enumerate(dets) if any(d.gt_object_id == 2 for d in f.objects))
    assert first[1].keyframe == b_first  # every frame has odometry, so pose index = frame index
    assert len(result.landmarks) == 2
    assert result.landmarks[1].observations == sum(1 for f in dets for d in f.objects if d.gt_object_id == 2)


def test_frames_without_detections_and_odometry_gaps_do_not_break_the_loop(room):
    gt, dets = room
    dets = [FrameDetections(f.frame_index, f.timestamp, [] if 40 <= k < 70 else f.objects, f.image_size)
            for k, f in enumerate(dets)]
    noisy = noisy_odometry(gt, 2, seed=3).trajectory()
    # odometry with a short hole (0.6 s: interpolated) and a long one (3 s: keyframes skipped)
    keep = np.ones(len(noisy), dtype=bool)
    keep[100:102] = False
    keep[150:164] = False
    file_like = noisy.subset(np.nonzero(keep)[0])
    odometry = keyframe_odometry(OdometrySpec("dataset"), gt.timestamps, dataset_odometry=file_like, groundtruth=None,
                                 sigma_rotation=0.002, sigma_translation=0.002, noisy_gt_base_std=0.001, max_gap=1.0)
    assert odometry.valid[100:102].all() and not odometry.valid[150:164].any()
    result = run(dets, odometry, "em")
    assert result.skipped_keyframes == list(range(150, 164))
    assert len(result.trajectory) == len(gt) - 14
    assert ape_rmse(gt, result.trajectory, align=False) < ape_rmse(gt, file_like, align=False)


def test_indeterminant_system_is_one_line_naming_the_variable():
    graph = IncrementalGraph(0.01, 1, lambda kind, i: f"{'pose' if kind == 'x' else 'landmark'} {i} (test)")
    pose = gtsam.Pose3()
    graph.add_factor(gtsam.PriorFactorPose3(X(0), pose, gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))
    graph.add_value(X(0), pose)
    # a bearing without a range leaves the landmark's depth free
    graph.add_factor(gtsam.BearingFactor3D(X(0), L(2), gtsam.Unit3(np.array([0.0, 0.0, 1.0])),
                                           gtsam.noiseModel.Isotropic.Sigma(2, 0.01)))
    graph.add_value(L(2), np.array([0.0, 0.0, 3.0]))
    with pytest.raises(OptimizationError) as info:
        graph.update()
    message = str(info.value)
    assert "indeterminant linear system near landmark 2 (test)" in message
    assert "\n" not in message
