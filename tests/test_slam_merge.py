"""Duplicate merging on worlds made for it: a duplicate that must merge, same-looking neighbours that must not."""

import numpy as np
import pytest

from loss_slam_cli.slam.da_quality import association_quality
from slam_helpers import corridor, landmark_of, noisy_odometry, obj, restyle, run, view_latents


def viewpoint_world():
    """One object whose look changes with the viewpoint: front (u) for 20 keyframes, side (w, cos(u, w) = 0.7,
    under the latent gate: a second landmark is made), then in between (passes the gate to both)."""
    u, w, m = view_latents(0.7)
    gt, dets = corridor([obj(1, 1, 1.0, 2.5)], 60, step=0.05)
    return gt, restyle(dets, lambda k, d: u if k < 20 else (w if k < 40 else m))


@pytest.mark.parametrize("backend", ["em", "ml"])
def test_a_viewpoint_duplicate_is_merged_in_the_graph_and_the_map(backend):
    gt, dets = viewpoint_world()
    odometry = noisy_odometry(gt, 2, seed=0)
    apart = run(dets, odometry, backend, merge=False)
    assert len(apart.landmarks) == 2  # the duplicate exists without merging
    # the latent path (coincident: below)
    result = run(dets, odometry, backend, merge_coincident_extent=0.0, merge_coincident_share=0.0)
    assert len(result.landmarks) == 1 and result.lifecycle["merged"] == 1
    (merge,) = result.merges
    survivor = result.landmarks[0]
    # merged once the in-between views pulled the latents together: the latent gate passed
    assert survivor.id == merge["kept"] and merge["merged"] != merge["kept"] and merge["cosine"] > 0.8
    # every detection now sits on the survivor, in the map and in the graph (no factor on the merged key)
    n_detections = sum(len(f.objects) for f in dets)
    assert survivor.observations == n_detections
    assert all(o.landmark == survivor.id and merge["merged"] not in o.hypotheses for o in result.observations)
    assert result.n_factors == 1 + (len(dets) - 1) + n_detections  # prior, odometry steps, one per detection
    assert np.linalg.norm(survivor.position - np.array([1.0, 2.5, 0.1])) < 0.1  # odometry x2 drifts the map frame
    q = association_quality((o.landmark, o.gt_object_id) for o in result.observations)
    assert q["recall"] == 1.0 and q["duplicate_landmarks_per_object"] == 0.0


def test_merging_rebuilds_the_mixtures_that_named_the_duplicate():
    gt, dets = viewpoint_world()
    result = run(dets, noisy_odometry(gt, 2, seed=0), "em", merge_coincident_extent=0.0, merge_coincident_share=0.0)
    assert result.association_counts()["mixture"] > 0  # in-between views were ambiguous between the two
    gone = result.merges[0]["merged"]
    mixtures = [o for o in result.observations if o.kind == "mixture"]
    assert all(gone not in o.hypotheses for o in mixtures)
    assert all(o.components is None or len(o.components.landmark_keys) == len(o.hypotheses) for o in mixtures)


def test_same_looking_objects_1m_apart_are_not_merged():
    # one appearance, 1 m apart (inside the search radius), never in view together: only the position gate
    # on the joint marginal can tell them apart
    A, B = obj(1, 5, 0.5, 2.5), obj(2, 5, 1.5, 2.5)
    gt, dets = corridor([A, B], 60, step=0.07, visible=lambda i, o: (o.id == 1) == (i < 30))
    result = run(dets, noisy_odometry(gt, 2, seed=0), "em")
    assert len(result.landmarks) == 2 and result.merges == []
    assert landmark_of(result, 1).isdisjoint(landmark_of(result, 2))
    counts = result.merge_counts
    assert counts["rejected_position"] > 0 and counts["rejected_latent"] == 0 and counts["merged"] == 0


def test_objects_seen_side_by_side_are_never_merged():
    # two look-alikes 25 cm apart with a large assumed pixel noise: the position gate alone would pass them,
    # but a keyframe that saw both as two detections says they are two objects
    A, B = obj(1, 1, 1.0, 2.5, 0.15), obj(2, 1, 1.25, 2.5, 0.15)
    gt, dets = corridor([A, B], 60, step=0.07)
    result = run(dets, noisy_odometry(gt, 2, seed=0), "em", pixel_sigma=10.0)
    assert len(result.landmarks) == 2 and result.merges == []
    assert result.merge_counts["rejected_co_observed"] > 0


def test_one_place_never_seen_twice_at_once_is_one_object_whatever_its_look():
    # one object whose look jumps at keyframe 30 to a latent far under the latent gate (cos 0.3) and never comes
    # back: a second landmark at the same place, never in view beside the first; within the coincident extent
    # it merges without the latent test, and a look-alike elsewhere still needs it
    u, w, _ = view_latents(0.3)
    gt, dets = corridor([obj(1, 1, 1.0, 2.5)], 60, step=0.05)
    dets = restyle(dets, lambda k, d: u if k < 30 else w)
    odometry = noisy_odometry(gt, 2, seed=0)
    strict = run(dets, odometry, "em", merge_coincident_extent=0.0, merge_coincident_share=0.0)
    assert len(strict.landmarks) == 2 and strict.merges == []
    assert strict.merge_counts["rejected_latent"] > 0
    result = run(dets, odometry, "em")
    # each new look that the merged landmark's mean latent turns away is merged again: one landmark at the end
    assert len(result.landmarks) == 1 and result.lifecycle["merged"] >= 1 and result.merges[0]["cosine"] < 0.5
    assert all(m["gt_object_kept"] == m["gt_object_merged"] == 1 for m in result.merges)
    assert landmark_of(result, 1) == {result.landmarks[0].id}


def test_different_looks_a_hand_apart_stay_two():
    # two objects 0.2 m apart (beyond the coincident extent, within the part extent), never in view together,
    # with latents under the gate: the latent test still keeps them apart
    u, w, _ = view_latents(0.3)
    A, B = obj(1, 1, 1.0, 2.5), obj(2, 2, 1.2, 2.5)
    gt, dets = corridor([A, B], 60, step=0.05, visible=lambda i, o: (o.id == 1) == (i < 30))
    dets = restyle(dets, lambda k, d: u if d.gt_object_id == 1 else w)
    result = run(dets, noisy_odometry(gt, 2, seed=0), "em")
    assert len(result.landmarks) == 2 and result.merges == []
    assert landmark_of(result, 1).isdisjoint(landmark_of(result, 2))
