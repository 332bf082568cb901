"""Landmark lifecycle: tentative until re-observed in time, unconfirmed ones leave the map; outputs stay deterministic
and the incremental back end fed keyframe by keyframe writes the same bytes as the batch loop."""

import dataclasses
import json

import numpy as np
import pytest

from loss_slam_cli.pipeline.backend_loop import odometry_noise
from loss_slam_cli.pipeline.outputs import landmarks_document
from loss_slam_cli.slam.backend import Backend
from loss_slam_cli.trajectory import format_tum
from slam_helpers import LATENT_DIM, corridor, loop_world, noisy_odometry, obj, params, run, with_extra


def spurious(frames, k, point, seed):
    """A one-off detection of nothing: a random latent at `point` (camera frame) in keyframe k."""
    template = next(d for f in frames for d in f.objects)
    v = np.random.default_rng(seed).standard_normal(LATENT_DIM)
    p = np.asarray(point, dtype=float)
    return dataclasses.replace(template, latent=v / np.linalg.norm(v), point=p, bearing=p / np.linalg.norm(p),
                               range=float(np.linalg.norm(p)), gt_object_id=None)


@pytest.fixture(scope="module")
def corridor_world():
    return corridor([obj(1, 1, 0.6, 2.5), obj(2, 2, 1.4, 2.5)], 50, step=0.05)


def test_a_one_off_detection_never_reaches_the_map_and_leaves_the_graph(corridor_world):
    gt, dets = corridor_world
    odometry = noisy_odometry(gt, 2, seed=0)
    noisy = with_extra(dets, {10: [spurious(dets, 10, [0.3, -0.2, 2.0], 1)], 30: [spurious(dets, 30, [-0.4, 0.1, 1.5], 2)]})
    clean, result = run(dets, odometry, "em"), run(noisy, odometry, "em")
    assert len(result.landmarks) == 2 and {lm.id for lm in result.landmarks} == {lm.id for lm in result.landmarks if lm.observations > 2}
    assert result.lifecycle == {"created": 4, "confirmed": 2, "tentative_at_end": 0, "discarded_unconfirmed": 2, "merged": 0, "revived": 0}
    assert result.n_factors == clean.n_factors  # the discarded landmarks' factors were removed
    assert np.allclose(result.trajectory.positions, clean.trajectory.positions, atol=1e-6)
    doc = landmarks_document(result, LATENT_DIM)
    assert all(item["gt_object_id"] in (1, 2) for item in doc["landmarks"])


def test_confirmation_needs_the_count_within_the_window():
    # the object is in view at keyframes 20 and 30 only: 2 s apart at 5 Hz
    gt, dets = corridor([obj(1, 1, 1.0, 2.5)], 40, step=0.05, visible=lambda i, o: i in (20, 30))
    odometry = noisy_odometry(gt, 1, seed=0)
    short = run(dets, odometry, "em", confirm_window=1.5, revive_window=0.0)
    assert short.landmarks == [] and short.lifecycle["discarded_unconfirmed"] == 2  # one made at 20, one at 30
    long = run(dets, odometry, "em", confirm_window=2.5, revive_window=0.0)
    assert len(long.landmarks) == 1 and long.landmarks[0].observations == 2 and long.lifecycle["confirmed"] == 1
    three = run(dets, odometry, "em", confirm_window=2.5, confirm_observations=3, revive_window=0.0)
    assert three.landmarks == [] and three.lifecycle["discarded_unconfirmed"] == 1
    # the default: the landmark made at 20 was dormant, the one made at 30 revives it (tests/test_slam_lifecycle_revival.py)
    revived = run(dets, odometry, "em", confirm_window=1.5)
    assert len(revived.landmarks) == 1 and revived.landmarks[0].observations == 2 and revived.lifecycle["revived"] == 1


def test_discarding_a_landmark_with_two_observations_removes_its_influence(corridor_world):
    gt, dets = corridor_world
    odometry = noisy_odometry(gt, 2, seed=0)
    twice = {k: [spurious(dets, k, [0.3, -0.2, 2.0 - 0.05 * (k - 10)], 1)] for k in (10, 11)}
    result = run(with_extra(dets, twice), odometry, "em", confirm_observations=3)
    clean = run(dets, odometry, "em", confirm_observations=3)
    assert result.lifecycle["discarded_unconfirmed"] == 1 and len(result.landmarks) == 2
    assert result.n_factors == clean.n_factors
    assert np.allclose(result.trajectory.positions, clean.trajectory.positions, atol=1e-5)


def _bytes(result) -> tuple[bytes, bytes, list]:
    return (format_tum(result.trajectory).encode(), json.dumps(landmarks_document(result, LATENT_DIM)).encode(),
            [(o.landmark, o.kind, o.hypotheses) for o in result.observations])


@pytest.mark.parametrize("backend", ["em", "mm"])
def test_incremental_equals_batch_and_runs_repeat_exactly(backend):
    gt, dets = loop_world(seed=4, n_objects=10, frames=150)
    odometry = noisy_odometry(gt, 3, seed=2)
    noisy = with_extra(dets, {k: [spurious(dets, k, [0.2, 0.1, 1.0 + 0.02 * k], k)] for k in range(5, 150, 17)})
    batch = run(noisy, odometry, backend)
    assert batch.lifecycle["discarded_unconfirmed"] >= 8  # the lifecycle (and merging) ran
    backend_ = Backend(params(backend), LATENT_DIM, odometry_noise(odometry))
    for f, frame in enumerate(noisy):
        estimate = backend_.add_keyframe(frame.timestamp, odometry.poses[f], frame.objects, frame.frame_index)
        assert estimate.keyframe == f
    incremental = backend_.finish()
    assert _bytes(incremental) == _bytes(batch)
    assert _bytes(run(noisy, odometry, backend)) == _bytes(batch)
