"""segment_frame on hand-painted RGB-D frames with hand-built (oracle) features and known ground truth."""

import dataclasses

import numpy as np
import pytest
from segment_helpers import DEPTH_SIGMA, FLOOR, WALL, PaintedObject, features_for, iou, paint_frame

from loss_slam_cli.config import SegmentConfig
from loss_slam_cli.segment.size_rules import SizeRules, size_rules
from loss_slam_cli.segment.open_set import segment_frame
from loss_slam_cli.segment.oracle_features import load_shape_for, region_code
from loss_slam_cli.segment.presets import apply_preset
from loss_slam_cli.segment.resample import resize_nearest

PAPER = SegmentConfig()


def touches_border(mask):
    return mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any()


def check_against_ground_truth(frame, dets, debug, min_area_at_image):
    """Every object above the size limit found with IoU >= 0.8, border objects not, 3-D points on the surface."""
    h, w = frame.ids.shape
    expected = {
        o.id for o in frame.objects
        if (frame.ids == o.id).sum() >= min_area_at_image and not touches_border(frame.ids == o.id)
    }
    kept = [inst for inst, ok in zip(debug.instances, debug.lifted) if ok]
    assert len(kept) == len(dets)
    found = {}
    for inst, det in zip(kept, dets):
        mask = resize_nearest(inst.mask, (h, w))
        gt_id = int(np.bincount(np.maximum(frame.ids[mask], 0)).argmax())
        assert gt_id in expected, f"detection of {gt_id}, which touches the border or does not exist"
        assert gt_id not in found, f"object {gt_id} detected twice"
        found[gt_id] = (mask, det)
    assert set(found) == expected
    for gt_id, (mask, det) in found.items():
        truth = frame.ids == gt_id
        assert iou(mask, truth) >= 0.8
        true_z = next(o.depth for o in frame.objects if o.id == gt_id)
        # 3-D point: on the object's (fronto-parallel) surface within the depth noise, on the ray through
        # the mask centroid, which lies on the object
        assert abs(det.point[2] - true_z) <= DEPTH_SIGMA
        np.testing.assert_allclose(np.linalg.norm(det.bearing), 1.0)
        np.testing.assert_allclose(det.point, det.bearing * det.range, atol=1e-9)
        uvw = frame.K @ det.point
        u, v = uvw[0] / uvw[2], uvw[1] / uvw[2]
        np.testing.assert_allclose([u, v], det.pixel, atol=1e-6)
        ys, xs = np.nonzero(truth)
        assert abs(u - xs.mean()) < 2.0 and abs(v - ys.mean()) < 2.0
        assert det.depth_spread <= 2 * DEPTH_SIGMA
        # pixel quantities at image resolution
        assert det.area == mask.sum()
        x0, y0, x1, y1 = det.bbox
        assert mask[y0:y1, x0:x1].sum() == mask.sum()
    return found


@pytest.mark.parametrize("seed", [0, 1])
def test_recovers_every_object_at_the_paper_defaults(seed):
    frame = paint_frame(seed=seed)
    features = features_for(frame, frame_index=seed)
    dets, debug = segment_frame(frame.rgb, frame.depth, frame.K, features, PAPER)
    found = check_against_ground_truth(frame, dets, debug, PAPER.min_area)
    assert len(found) == 3  # object 4 touches the border
    assert debug.counts.dropped_border >= 1
    assert debug.dropped_no_depth == 0


def test_latent_is_the_centroid_of_the_detections_own_cluster():
    frame = paint_frame(seed=2)
    features = features_for(frame, frame_index=2)
    dets, debug = segment_frame(frame.rgb, frame.depth, frame.K, features, PAPER)
    assert dets
    codes = {i: region_code(i, 384, seed=2) for i in (WALL, FLOOR, 1, 2, 3, 4)}
    for det, inst in zip(dets, [i for i, ok in zip(debug.instances, debug.lifted) if ok]):
        np.testing.assert_allclose(det.latent, debug.clustering.centroids[det.cluster], atol=1e-7)
        np.testing.assert_allclose(np.linalg.norm(det.latent), 1.0, atol=1e-5)
        assert det.saliency == pytest.approx(debug.mean_saliency[det.cluster])
        assert det.saliency > PAPER.saliency_threshold
        # ... and that centroid is the code of the object the detection covers, not another cluster's
        gt = int(np.bincount(np.maximum(frame.ids[resize_nearest(inst.mask, frame.ids.shape)], 0)).argmax())
        best = max(codes, key=lambda i: float(codes[i] @ det.latent))
        assert best == gt


def test_paper_geometry_load_size_differs_from_the_image():
    """Smaller side resized to 350 as in the paper: masks go grid -> load size -> image resolution."""
    frame = paint_frame(seed=3)
    load = load_shape_for(frame.ids.shape, 350)
    assert load == (350, 467)
    features = features_for(frame, frame_index=3, load_shape=load)
    dets, debug = segment_frame(frame.rgb, frame.depth, frame.K, features, PAPER)
    assert debug.label_image.shape == load
    scale = (frame.ids.size / (load[0] * load[1]))
    check_against_ground_truth(frame, dets, debug, PAPER.min_area * scale)


def test_small_objects_are_dropped():
    # at this 240 x 320 load size min_area 1000 (paper, 350 x 467) is 470 px: 18 x 20 = 360 px goes
    objects = [PaintedObject(1, "rect", (40, 40, 120, 120), (200, 40, 40), 1.5),
               PaintedObject(2, "rect", (200, 60, 218, 80), (40, 60, 210), 1.2)]
    frame = paint_frame(objects=objects, seed=5)
    dets, debug = segment_frame(frame.rgb, frame.depth, frame.K, features_for(frame), PAPER)
    assert len(dets) == 1 and debug.counts.dropped_small >= 1
    check_against_ground_truth(frame, dets, debug, 470)


def test_size_rules_keep_what_the_paper_keeps_at_any_load_size():
    # 25 x 30 = 750 px at 240 x 320 covers the share of the frame that 1,596 px do at the paper's 350 x 467:
    # the paper keeps it there, so it is kept here (a fixed 1000-px rule would drop it)
    objects = [PaintedObject(1, "rect", (40, 40, 120, 120), (200, 40, 40), 1.5),
               PaintedObject(2, "rect", (200, 60, 225, 90), (40, 60, 210), 1.2)]
    frame = paint_frame(objects=objects, seed=5)
    small, _ = segment_frame(frame.rgb, frame.depth, frame.K, features_for(frame), PAPER)
    big, _ = segment_frame(frame.rgb, frame.depth, frame.K, features_for(frame, load_shape=(350, 467)), PAPER)
    assert len(small) == len(big) == 2
    assert size_rules((350, 467), 1000, 7, 24, 0) == SizeRules(1000, 7, 24, 0, 250)
    assert size_rules((240, 320), 1000, 7, 24, 0).min_area == 470


def test_same_inputs_same_detections():
    frame = paint_frame(seed=6)
    features = features_for(frame)
    a, _ = segment_frame(frame.rgb, frame.depth, frame.K, features, PAPER)
    b, _ = segment_frame(frame.rgb, frame.depth, frame.K, features, PAPER)
    assert [d.to_json() for d in a] == [d.to_json() for d in b]


@pytest.mark.parametrize("preset", ["paper", "authors"])
def test_grabcut_on_two_threads_gives_what_one_gives(preset):
    # the candidates' GrabCuts run on cfg.threads threads; each seeds its own thread's RNG, so masks and
    # detections are the same as on one thread
    frame = paint_frame(seed=8)
    features = features_for(frame)
    one, two = (dataclasses.replace(apply_preset(SegmentConfig(preset=preset)), threads=t) for t in (1, 2))
    a, debug_a = segment_frame(frame.rgb, frame.depth, frame.K, features, one)
    b, debug_b = segment_frame(frame.rgb, frame.depth, frame.K, features, two)
    assert [d.to_json() for d in a] == [d.to_json() for d in b] and len(a) >= 2
    assert len(debug_a.instances) == len(debug_b.instances)
    for x, y in zip(debug_a.instances, debug_b.instances):
        np.testing.assert_array_equal(x.mask, y.mask)


@pytest.mark.parametrize("cfg", [apply_preset(SegmentConfig(preset="fast")), SegmentConfig(elbow_pick="previous")])
def test_fast_preset_and_elbow_previous_also_recover_the_objects(cfg):
    frame = paint_frame(seed=7)
    dets, debug = segment_frame(frame.rgb, frame.depth, frame.K, features_for(frame), cfg)
    assert len(check_against_ground_truth(frame, dets, debug, cfg.min_area)) == 3


def test_keep_border_keeps_the_cut_object():
    frame = paint_frame(seed=8)
    cfg = dataclasses.replace(PAPER, drop_border=False)
    dets, debug = segment_frame(frame.rgb, frame.depth, frame.K, features_for(frame), cfg)
    assert debug.counts.dropped_border == 0
    assert any(d.bbox[2] == frame.ids.shape[1] for d in dets)


# ------------------------------------------------------------------------------------------------
# degenerate frames: zero objects, no crash

SMALL = dict(width=160, height=120)


def test_all_background():
    frame = paint_frame(objects=[], seed=9, **SMALL)
    dets, debug = segment_frame(frame.rgb, frame.depth, frame.K, features_for(frame), PAPER)
    assert dets == [] and debug.salient == []


def test_one_colour_image():
    frame = paint_frame(objects=[], seed=10, **SMALL)
    rgb = np.full_like(frame.rgb, 128)
    ids = np.full(frame.ids.shape, 1)  # one region, "salient" everywhere
    # the authors' whole-image GrabCut at the paper's load size; the region presets can keep a noise
    # fragment here (GrabCut's two colour models are the same grey), see docs/segment.md
    features = features_for(dataclasses.replace(frame, ids=ids), load_shape=(350, 467))
    dets, debug = segment_frame(rgb, frame.depth, frame.K, features, SegmentConfig(preset="authors"))
    assert dets == []
    assert debug.clustering.k <= 2  # one region (the "stop" pick may split it once)


def test_all_nan_depth():
    frame = paint_frame(seed=11)
    depth = np.full_like(frame.depth, np.nan)
    dets, debug = segment_frame(frame.rgb, depth, frame.K, features_for(frame), PAPER)
    assert dets == []
    assert debug.dropped_no_depth == 3  # found, then dropped for lack of depth, and counted


def test_single_cluster_without_noise():
    frame = paint_frame(seed=12, **SMALL, objects=[PaintedObject(1, "rect", (40, 30, 110, 90), (200, 40, 40), 1.5)])
    features = features_for(frame, descriptor_noise=0.0)
    features.descriptors[:] = features.descriptors[0, 0]  # every descriptor identical
    dets, debug = segment_frame(frame.rgb, frame.depth, frame.K, features, PAPER)
    assert debug.clustering.k == 1
    assert dets == []


def test_zero_saliency_and_tiny_image():
    frame = paint_frame(seed=13, width=32, height=24, objects=[])
    features = features_for(frame)
    features.saliency[:] = 0.0
    dets, debug = segment_frame(frame.rgb, frame.depth, frame.K, features, PAPER)
    assert dets == []


@pytest.mark.parametrize("preset, iterations, pixels, border", [("paper", 3, 8192, 8192), ("fast", 3, 2048, 2048)])
def test_candidates_on_the_border_are_refined_at_the_presets_size(monkeypatch, preset, iterations, pixels, border):
    # `paper` runs 3 GrabCut iterations at <= 8,192 px per candidate region, `fast` 3 at <= 2,048 px, a candidate
    # whose foreground seeds reach the border (object 4 here) too: no preset sets border_max_pixels (session 7)
    from loss_slam_cli.segment import instances

    calls, real = [], instances._grabcut

    def spy(image, labels, iterations, seed):
        calls.append((labels.shape, iterations))
        return real(image, labels, iterations, seed)

    frame = paint_frame(width=640, height=480, objects=[
        PaintedObject(1, "rect", (60, 80, 260, 280), (200, 40, 40), 1.5),
        PaintedObject(4, "rect", (520, 40, 640, 240), (40, 190, 60), 1.4)], seed=8)
    monkeypatch.setattr(instances, "_grabcut", spy)
    cfg = apply_preset(SegmentConfig(preset=preset))
    dets, debug = segment_frame(frame.rgb, frame.depth, frame.K, features_for(frame, load_shape=(350, 467)), cfg)
    sizes = sorted(h * w for (h, w), _ in calls)
    assert {it for _, it in calls} == {iterations}
    assert 0.8 * border < sizes[0] <= border * 1.05  # the border candidate
    assert 0.8 * pixels < sizes[-1] <= pixels * 1.05  # the inside one
    assert debug.counts.dropped_border >= 1
    assert len(check_against_ground_truth(frame, dets, debug, cfg.min_area)) == 1
