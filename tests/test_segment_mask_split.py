"""A mask grown over two objects and the floor between them is cut into the two objects
(segment/mask_split.py), on the sim's rendered RGB-D (Kinect-like depth, photographed room surfaces); a mask
of one object stays one instance."""

import dataclasses

import cv2
import numpy as np
import pytest

import loss_slam_cli.segment.open_set as open_set
from loss_slam_cli.config import SegmentConfig
from loss_slam_cli.segment.instances import Instance
from loss_slam_cli.segment.mask_split import MaskSplitRules, split_mask
from loss_slam_cli.segment.open_set import segment_frame
from loss_slam_cli.segment.oracle_features import oracle_features
from loss_slam_cli.segment.presets import apply_preset, region_rules
from loss_slam_cli.segment.resample import resize_nearest
from loss_slam_cli.segment.surface_rules import SurfaceRules
from sim_helpers import photo_room_view

WIDTH, HEIGHT = 320, 240
LOAD = (350, 467)
LEFT, RIGHT = 16, 17  # two objects side by side on the floor, ~30 px of floor between them in this view
MIXED = 990  # the id of the region that covers both and the floor between


@pytest.fixture(scope="module")
def view():
    """World 7 with photographed room surfaces, keyframe 18 of a 20-frame loop."""
    _, _, K, rgb, depth, ids = photo_room_view(18, WIDTH, HEIGHT)
    return rgb, depth, ids, K


def _hull(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    hull = cv2.convexHull(np.stack([xs, ys], axis=1).astype(np.int32))
    out = np.zeros(mask.shape, np.uint8)
    cv2.fillConvexPoly(out, hull, 1)
    return out.astype(bool)


def _found(rgb, depth, ids, K, regions, cfg):
    """Per lifted instance: the share of its pixels on each id of `ids` (0 = room)."""
    dets, debug = segment_frame(rgb, depth, K, oracle_features(regions, load_shape=LOAD, seed=3), cfg)
    masks = [resize_nearest(i.mask, ids.shape) for i, ok in zip(debug.instances, debug.lifted) if ok]
    assert len(masks) == len(dets)
    out = []
    for m in masks:
        g, n = np.unique(ids[m], return_counts=True)
        out.append({int(a): float(b) / m.sum() for a, b in zip(g, n)})
    return out, debug


def _over_both(found):
    return [f for f in found if f.get(LEFT, 0) >= 0.15 and f.get(RIGHT, 0) >= 0.15]


def test_the_view_has_two_objects_with_floor_between(view):
    rgb, depth, ids, K = view
    both = _hull((ids == LEFT) | (ids == RIGHT))
    assert (ids[both] == 0).mean() > 0.15  # the region holds room surface between the two objects
    assert (ids == LEFT).sum() > 1500 and (ids == RIGHT).sum() > 1000


def test_a_mask_over_two_objects_and_the_floor_becomes_the_two_objects(view, monkeypatch):
    """One salient region over both objects and the floor between them: without the cut it is one instance
    over both (its point between them); with it (the `paper` preset) the two objects, each pure."""
    rgb, depth, ids, K = view
    both = _hull((ids == LEFT) | (ids == RIGHT))
    regions = np.where(both, MIXED, ids)
    cfg = apply_preset(SegmentConfig())
    found, debug = _found(rgb, depth, ids, K, regions, cfg)
    for g in (LEFT, RIGHT):  # without the cut: one instance, 30-50 % of it each object
        assert any(f.get(g, 0) >= 0.75 for f in found), (g, found)
    assert not _over_both(found), found
    assert debug.split.masks >= 1 and debug.split.parts >= 2
    assert debug.summary()["split_masks"] == debug.split.masks

    paper = region_rules("paper")
    monkeypatch.setattr(open_set, "region_rules", lambda preset: dataclasses.replace(paper, mask_split=None))
    whole, debug = _found(rgb, depth, ids, K, regions, cfg)
    assert debug.split.masks == 0 and _over_both(whole), whole
    assert not any(f.get(RIGHT, 0) >= 0.75 for f in whole), whole


def test_one_object_with_floor_around_it_stays_one_instance(view):
    rgb, depth, ids, K = view
    grown = cv2.dilate((ids == LEFT).astype(np.uint8), np.ones((15, 15), np.uint8)).astype(bool)
    regions = np.where(grown, MIXED, ids)
    found, _ = _found(rgb, depth, ids, K, regions, apply_preset(SegmentConfig()))
    assert len([f for f in found if max(f, key=f.get) == LEFT]) == 1, found
    assert not [f for f in found if max(f, key=f.get) == 0], found


def test_a_single_object_mask_is_not_cut_and_the_cut_is_deterministic(view):
    rgb, depth, ids, K = view
    rules, surface = MaskSplitRules(), SurfaceRules()

    def instance(mask):
        m = resize_nearest(mask, LOAD)
        ys, xs = np.nonzero(m)
        return Instance(m, 0, int(m.sum()), (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1))

    for g in (LEFT, RIGHT):
        assert split_mask(instance(ids == g), depth, K, ids.shape, 470, 7, rules, surface) is None
    mixed = instance(_hull((ids == LEFT) | (ids == RIGHT)))
    first = split_mask(mixed, depth, K, ids.shape, 470, 7, rules, surface)
    again = split_mask(mixed, depth, K, ids.shape, 470, 7, rules, surface)
    assert first is not None and len(first) == 2
    assert all(np.array_equal(a.mask, b.mask) and a.bbox == b.bbox for a, b in zip(first, again))


def test_the_segment_stage_counts_the_cut_masks(view, tmp_path):
    """Through segment_run (run folder, per-frame cache, detections.jsonl): the report counts the cut masks and
    their instances, and a cached frame's summary keeps them."""
    from types import SimpleNamespace

    from segment_helpers import MemorySequence, write_store

    from loss_slam_cli.segment.run import segment_run

    rgb, depth, ids, K = view
    frame = SimpleNamespace(rgb=rgb, depth=depth, K=K, ids=np.where(_hull((ids == LEFT) | (ids == RIGHT)), MIXED, ids))
    write_store(tmp_path / "run", [frame], load_shape=LOAD)
    report = segment_run(tmp_path / "run", "memory", None, SegmentConfig(), progress=False,
                         sequence=MemorySequence([frame]))
    assert report.split_masks >= 1 and report.split_parts >= 2 and report.computed == 1
    again = segment_run(tmp_path / "run", "memory", None, SegmentConfig(), progress=False,
                        sequence=MemorySequence([frame]))
    assert again.reused == 1 and (again.split_masks, again.split_parts) == (report.split_masks, report.split_parts)
