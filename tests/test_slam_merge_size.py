"""Merging scaled with the object's size: a landmark knows how large its object looks (the median width of its
detections' boxes), and one place seen from another side is one object within a share of that size."""

import dataclasses

import numpy as np
import pytest

from loss_slam_cli.config import SlamConfig
from loss_slam_cli.detections import FrameDetections
from loss_slam_cli.errors import UsageError
from loss_slam_cli.slam.landmark_map import LandmarkMap, detection_width
from slam_helpers import corridor, landmark_of, noisy_odometry, obj, params, restyle, run, view_latents


def shifted(frames: list[FrameDetections], offset: np.ndarray, since: int) -> list[FrameDetections]:
    """The detections from keyframe `since` on with their points moved by `offset` (camera frame, m): what a
    centroid of another side of the object, or a mask cut differently, gives."""
    out = []
    for k, f in enumerate(frames):
        objs = []
        for d in f.objects:
            if k >= since:
                p = np.asarray(d.point, dtype=float) + offset
                r = float(np.linalg.norm(p))
                d = dataclasses.replace(d, point=p, range=r, bearing=p / r)
            objs.append(d)
        out.append(FrameDetections(f.frame_index, f.timestamp, objs, f.image_size))
    return out


def another_side(size: float, offset: float = 0.1):
    """One object of `size`, seen in keyframes 0-19 and again in 40-43 (a later pass) with another look (cos 0.3,
    under the latent gate) and its detected point `offset` m sideways: a second landmark beside the first, never
    in view with it."""
    u, w, _ = view_latents(0.3)
    gt, dets = corridor([obj(1, 1, 1.0, 2.5, size)], 60, step=0.05, visible=lambda i, o: i < 20 or 40 <= i < 44)
    dets = restyle(dets, lambda k, d: u if k < 30 else w)
    return gt, shifted(dets, np.array([offset, 0.0, 0.0]), 30)


def test_a_detections_width_is_its_box_at_its_depth():
    assert detection_width((10, 0, 60, 20), 2.0, 250.0) == pytest.approx(0.4)
    assert detection_width((10, 0, 60, 20), 2.0, 0.0) is None  # no focal length: no size


def test_a_landmarks_size_is_the_median_width_and_a_merge_keeps_both_sides_widths():
    m = LandmarkMap(2, 1.0)
    a = m.create(np.array([1.0, 0.0]), np.zeros(3), 0, 0.0, 0.3)
    m.observe(a, np.array([1.0, 0.0]), 1, 0.2, 0.5)
    m.observe(a, np.array([1.0, 0.0]), 2, 0.4, 2.0)  # a box that took in the background: the median ignores it
    b = m.create(np.array([0.0, 1.0]), np.ones(3), 3, 0.6)  # no width given
    assert m.size(a) == pytest.approx(0.5) and m.size(b) == 0.0
    m.merge(a, b, 4)
    assert m.size(a) == pytest.approx(0.5)


def test_one_place_seen_from_another_side_is_one_object_within_a_share_of_its_size():
    # a 0.5 m object, the second look's landmark 10 cm off (beyond merge_coincident_extent, within 0.3 x its
    # size) and inside the position gate: merged without the latent test; with the share off it stays a duplicate
    gt, dets = another_side(0.5)
    odometry = noisy_odometry(gt, 2, seed=0)
    fixed = run(dets, odometry, "em")
    assert len(fixed.landmarks) == 2 and fixed.merges == [] and fixed.merge_counts["rejected_latent"] > 0
    result = run(dets, odometry, "em", merge_coincident_share=0.3)
    assert len(result.landmarks) == 1 and len(result.merges) == 1 and result.merges[0]["cosine"] < 0.5
    assert all(m["gt_object_kept"] == m["gt_object_merged"] == 1 for m in result.merges)
    assert landmark_of(result, 1) == {result.landmarks[0].id}


def test_the_same_offset_on_a_small_object_is_two_places():
    # 10 cm is most of a 0.15 m object: 0.3 x its size is under 10 cm, so the latent test stands
    gt, dets = another_side(0.15)
    result = run(dets, noisy_odometry(gt, 2, seed=0), "em", merge_coincident_share=0.3)
    assert len(result.landmarks) == 2 and result.merges == []
    assert result.merge_counts["rejected_latent"] > 0


def test_a_negative_share_is_a_usage_error():
    with pytest.raises(UsageError, match="merge_coincident_share"):
        params("em", merge_coincident_share=-0.1)
    assert SlamConfig().merge_coincident_share == 0.0 and SlamConfig().merge_part_extent == 0.0


def test_a_duplicate_made_after_the_last_check_is_merged_at_the_end():
    # 58 keyframes, checks after keyframes 4, 9, ..., 54: the second look (keyframes 55-57) comes after the last
    # one; finish() checks what the keyframes since saw
    u, w, _ = view_latents(0.3)
    gt, dets = corridor([obj(1, 1, 1.0, 2.5, 0.5)], 58, step=0.05, visible=lambda i, o: i < 20 or i >= 55)
    dets = shifted(restyle(dets, lambda k, d: u if k < 30 else w), np.array([0.1, 0.0, 0.0]), 30)
    result = run(dets, noisy_odometry(gt, 2, seed=0), "em", merge_coincident_share=0.3)
    assert len(result.landmarks) == 1 and [m["keyframe"] for m in result.merges] == [57]
    assert landmark_of(result, 1) == {result.landmarks[0].id}


def test_look_alikes_seen_side_by_side_now_and_then_must_pass_the_position_gate():
    # one appearance, 20 cm apart (within merge_part_extent, off by default, on here), in view together in 6
    # keyframes (under merge_max_co_observed): the part rule waives the position gate only for a pair never
    # seen side by side
    A, B = obj(1, 5, 1.0, 2.5, 0.15), obj(2, 5, 1.2, 2.5, 0.15)
    gt, dets = corridor([A, B], 60, step=0.05, visible=lambda i, o: i < 26 if o.id == 1 else i >= 20)
    result = run(dets, noisy_odometry(gt, 2, seed=0), "em", merge_part_extent=0.25)
    assert len(result.landmarks) == 2 and result.merges == []
    assert landmark_of(result, 1).isdisjoint(landmark_of(result, 2))
    assert result.merge_counts["rejected_position"] > 0
