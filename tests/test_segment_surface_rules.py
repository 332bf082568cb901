"""Room surfaces are not objects (segment/surface_rules.py): a salient patch of a photographed floor or
wall is dropped, an object standing on that floor is kept, on the sim's rendered RGB-D (Kinect-like depth)."""

import dataclasses

import numpy as np
import pytest

import loss_slam_cli.sim.render as sim
from loss_slam_cli.config import SegmentConfig
from loss_slam_cli.segment.open_set import segment_frame
from loss_slam_cli.segment.oracle_features import oracle_features
from loss_slam_cli.segment.presets import apply_preset
from loss_slam_cli.segment.resample import resize_nearest
from loss_slam_cli.segment.surface_rules import SurfaceRules, fit_surface, is_room_surface, surface_rules
from sim_helpers import photo_room_view

WIDTH, HEIGHT = 320, 240
FLOOR, WEST, EAST = 4, 0, 1  # sim/render.py room faces
PATCH = 990  # the id given to the salient room patch


def _patch(face_mask: np.ndarray, size: int, clear: int = 0) -> np.ndarray:
    """A size x size square of the face, away from the border (and `clear` px from anything else), the one
    nearest the image's centre."""
    import cv2

    if clear:
        face_mask = cv2.erode(face_mask.astype(np.uint8), np.ones((2 * clear + 1, 2 * clear + 1), np.uint8)) > 0
    h, w = face_mask.shape
    best = None
    for y in range(8, h - size - 8, 4):
        for x in range(8, w - size - 8, 4):
            if face_mask[y:y + size, x:x + size].all():
                score = abs(x + size / 2 - w / 2) + 0.5 * abs(y + size / 2 - h / 2)
                if best is None or score < best[0]:
                    best = (score, y, x)
    assert best is not None, "no free square of room surface in this view"
    out = np.zeros_like(face_mask)
    out[best[1]:best[1] + size, best[2]:best[2] + size] = True
    return out


@pytest.fixture(scope="module")
def view():
    """World 7 with photographed room surfaces, a view with objects standing on the floor."""
    world, pose, K, rgb, depth, ids = photo_room_view(4, WIDTH, HEIGHT)
    face = sim.cast(world, pose, K, WIDTH, HEIGHT).face
    room = ids == 0
    return rgb, depth, ids, face, room, K


def test_floor_and_wall_patches_are_room_surface_objects_are_not(view):
    rgb, depth, ids, face, room, K = view
    rules = SurfaceRules()
    floor = _patch(room & (face == FLOOR), 44)
    fit = fit_surface(floor, depth, K, ids.shape, 5, rules)
    assert fit.planar >= 0.95 and fit.continued >= 0.8, fit
    assert is_room_surface(fit, rules)
    walls = room & ((face == WEST) | (face == EAST) | (face == 2) | (face == 3))
    wall = _patch(walls, 36)
    fit = fit_surface(wall, depth, K, ids.shape, 5, rules)
    assert is_room_surface(fit, rules), fit
    objects = [int(g) for g in np.unique(ids) if g > 0 and (ids == g).sum() >= 400]
    assert len(objects) >= 2
    for g in objects:
        fit = fit_surface(ids == g, depth, K, ids.shape, 5, rules)
        assert not is_room_surface(fit, rules), (g, fit)
        assert fit.behind > 0.3, (g, fit)  # it stands out: the ring around it is farther away


def test_a_salient_floor_patch_is_no_detection_the_object_on_that_floor_is(view, monkeypatch):
    """The same frame and features through segment_frame: with the `paper` preset the floor patch (made
    salient, as a textured floor can be) is dropped and counted, and everything else is found as without
    the rule (switched off here): the rule is what drops the patch, and it drops nothing else."""
    import loss_slam_cli.segment.open_set as open_set

    rgb, depth, ids, face, room, K = view
    floor = _patch(room & (face == FLOOR), 40, clear=16)  # GrabCut may grow a patch over a salient object it touches
    regions = np.where(floor, PATCH, ids)
    features = oracle_features(regions, load_shape=(350, 467), seed=3)
    cfg = apply_preset(SegmentConfig())

    def found():
        dets, debug = segment_frame(rgb, depth, K, features, cfg)
        masks = [resize_nearest(i.mask, ids.shape) for i, ok in zip(debug.instances, debug.lifted) if ok]
        assert len(masks) == len(dets)
        return sorted(int(np.bincount(regions[m].ravel()).argmax()) for m in masks), debug

    with_rule, debug = found()
    assert PATCH not in with_rule and debug.dropped_surface == 1
    assert debug.summary()["dropped_surface"] == 1
    assert [g for g in with_rule if g > 0]  # an object on that floor is found
    monkeypatch.setattr(open_set, "surface_rules", lambda preset: None)
    without, debug = found()
    assert debug.dropped_surface == 0 and sorted(with_rule + [PATCH]) == without


def test_sparse_depth_keeps_the_candidate(view):
    """No depth evidence is no reason to drop an object: a patch whose depth is nearly all holes stays."""
    rgb, depth, ids, face, room, K = view
    rules = SurfaceRules()
    floor = _patch(room & (face == FLOOR), 44)
    holes = depth.copy()
    holes[resize_nearest(floor, depth.shape)] = np.nan
    fit = fit_surface(floor, holes, K, ids.shape, 5, rules)
    assert fit.points < rules.min_points and not is_room_surface(fit, rules)


def test_presets_name_the_rule():
    assert surface_rules("authors") is None
    assert surface_rules("paper") == surface_rules("fast") == SurfaceRules()


def test_the_segment_stage_counts_room_surfaces_and_caches_under_the_rule(view, tmp_path):
    """Through segment_run (run folder, per-frame cache, detections.jsonl): the floor patch is no detection
    and the report counts it; the cache key holds the rule, so a cached frame is reused as it is."""
    from types import SimpleNamespace

    from segment_helpers import MemorySequence, write_store

    from loss_slam_cli.detections import read_detections
    from loss_slam_cli.segment.run import segment_run

    rgb, depth, ids, face, room, K = view
    floor = _patch(room & (face == FLOOR), 40, clear=16)
    frame = SimpleNamespace(rgb=rgb, depth=depth, K=K, ids=np.where(floor, PATCH, ids))
    write_store(tmp_path / "run", [frame], load_shape=(350, 467))
    report = segment_run(tmp_path / "run", "memory", None, SegmentConfig(), progress=False,
                         sequence=MemorySequence([frame]))
    assert report.dropped_surface == 1 and report.computed == 1
    patch_px = [d for d in read_detections(report.path).frames[0].objects
                if floor[int(round(d.pixel[1])), int(round(d.pixel[0]))]]
    assert read_detections(report.path).frames[0].objects and not patch_px
    again = segment_run(tmp_path / "run", "memory", None, SegmentConfig(), progress=False,
                        sequence=MemorySequence([frame]))
    assert again.reused == 1 and again.dropped_surface == 1  # the cached frame's summary keeps its count


def _whole_image_fit(mask, depth, K, image_shape, erosion_kernel, rules):
    """fit_surface as it was written first: resampling, erosion and dilation on the whole depth image."""
    from loss_slam_cli.datasets.intrinsics import rescaled_intrinsics
    from loss_slam_cli.segment.size_rules import length_scale
    from loss_slam_cli.segment.surface_rules import _PAPER_IMAGE, fit_at_depth

    dshape = depth.shape[:2]
    kernel = max(int(round(erosion_kernel * dshape[0] / mask.shape[0])), 1)
    width = max(int(round(rules.ring_px * length_scale(dshape, _PAPER_IMAGE))), 1)
    Kd = rescaled_intrinsics(K, dshape[1] / image_shape[1], dshape[0] / image_shape[0])
    return fit_at_depth(resize_nearest(mask, dshape), depth, Kd, (0, 0), kernel, width, rules)


@pytest.mark.parametrize("mask_shape", [(240, 320), (175, 233), (480, 640)])
def test_the_window_gives_the_whole_image_fit(view, mask_shape):
    """fit_surface works on the mask's box at the depth image's size grown by the ring: bit for bit the fit
    of the whole image, for objects, room patches, masks on the image border, at load sizes below, equal to
    and above the depth image's."""
    rgb, depth, ids, face, room, K = view
    rules = SurfaceRules()
    masks = [ids == g for g in np.unique(ids) if g > 0]
    masks += [_patch(room & (face == FLOOR), 44), room & (face == FLOOR), np.zeros_like(room)]
    border = np.zeros_like(room)
    border[:30, -50:] = True
    masks.append(border)
    assert any(m[0].any() or m[:, -1].any() for m in masks[:-2])  # some touch the border
    for mask in masks:
        small = resize_nearest(mask, mask_shape)
        fit = fit_surface(small, depth, K, ids.shape, 5, rules)
        want = _whole_image_fit(small, depth, K, ids.shape, 5, rules)
        assert np.array_equal(dataclasses.astuple(fit), dataclasses.astuple(want), equal_nan=True)
