"""The closed-set baseline: external masks / boxes + class ids -> detections with one-hot latents."""

import json

import cv2
import numpy as np
import pytest
from segment_helpers import MemorySequence, paint_frame, write_store

from loss_slam_cli.config import SegmentConfig
from loss_slam_cli.detections import read_detections
from loss_slam_cli.errors import InputError
from loss_slam_cli.segment.closed_set import (
    closed_set_frame,
    decode_rle,
    match_frames,
    object_mask,
    read_external_detections,
)
from loss_slam_cli.segment.lift import lift_mask


def rle_counts(mask):
    """Uncompressed COCO RLE of a mask: column-major runs, starting with background."""
    flat = mask.reshape(-1, order="F").astype(np.int8)
    change = np.flatnonzero(np.diff(flat)) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    runs = np.diff(bounds).tolist()
    return runs if flat[0] == 0 else [0] + runs


def rle_string(counts):
    """pycocotools' compressed string (its rleToString), written independently of the decoder."""
    out = []
    for i, x in enumerate(counts):
        if i > 2:
            x -= counts[i - 2]
        more = True
        while more:
            c = x & 0x1F
            x >>= 5
            more = (x != -1) if (c & 0x10) else (x != 0)
            if more:
                c |= 0x20
            out.append(chr(c + 48))
    return "".join(out)


@pytest.fixture
def frame():
    return paint_frame(seed=21)


def write_jsonl(path, header, frames):
    lines = ([json.dumps(header)] if header is not None else []) + [json.dumps(f) for f in frames]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_rle_round_trip_both_encodings(frame):
    mask = frame.ids == 2  # the disk
    h, w = mask.shape
    counts = rle_counts(mask)
    np.testing.assert_array_equal(decode_rle({"size": [h, w], "counts": counts}), mask)
    np.testing.assert_array_equal(decode_rle({"size": [h, w], "counts": rle_string(counts)}), mask)
    with pytest.raises(ValueError):
        decode_rle({"size": [h, w + 1], "counts": counts})


def test_masks_boxes_and_rle_give_the_open_set_lifting(tmp_path, frame):
    disk = frame.ids == 2
    cv2.imwrite(str(tmp_path / "disk.png"), disk.astype(np.uint8) * 255)
    h, w = disk.shape
    path = write_jsonl(
        tmp_path / "det.jsonl",
        {"schema": "loss-slam/external-detections", "version": 1, "num_classes": 5, "class_names": list("abcde")},
        [{"frame_index": 0, "objects": [
            {"class_id": 1, "score": 0.9, "mask": "disk.png"},
            {"class_id": 3, "score": 0.8, "mask": {"size": [h, w], "counts": rle_string(rle_counts(frame.ids == 1))}},
            {"class_id": 4, "score": 0.7, "bbox": [90, 150, 190, 205]},
            {"class_id": 2, "score": 0.1, "bbox": [0, 0, 10, 10]},
        ]}],
    )
    ext = read_external_detections(path)
    assert ext.num_classes == 5 and ext.class_names == list("abcde")
    dets, masks, dropped = closed_set_frame(ext.frames[0], (h, w), frame.depth, frame.K, ext, 7, min_score=0.5)
    assert [d.class_id for d in dets] == [1, 3, 4] and dropped == 0  # the 0.1 one is under min_score
    for det, truth_id, mask in zip(dets, (2, 1, 3), masks):
        np.testing.assert_array_equal(det.latent, np.eye(5)[det.class_id])
        expected = lift_mask(frame.ids == truth_id, frame.depth, frame.K, (h, w), 7)
        np.testing.assert_allclose(det.point, expected.point)  # the same lifting as the open-set path
        assert det.area == (frame.ids == truth_id).sum() and det.cluster == -1
        true_z = next(o.depth for o in frame.objects if o.id == truth_id)
        assert abs(det.point[2] - true_z) < 0.005
    assert dets[0].score == pytest.approx(0.9)


def test_timestamps_match_the_nearest_frame(tmp_path):
    path = write_jsonl(tmp_path / "d.jsonl", None, [
        {"timestamp": 0.405, "objects": [{"class_id": 0, "bbox": [0, 0, 5, 5]}]},
        {"frame_index": 0, "objects": []},
    ])
    ext = read_external_detections(path)
    assert ext.num_classes == 1  # max class_id + 1
    by_frame = match_frames(ext, np.arange(5) * 0.2, max_time_diff=0.02)
    assert sorted(by_frame) == [0, 2]
    with pytest.raises(InputError, match="matches no frame"):
        match_frames(ext, np.arange(5) * 0.2 + 0.05, max_time_diff=0.02)


def test_json_document_form(tmp_path):
    doc = {"num_classes": 3, "frames": [{"frame_index": 1, "objects": [{"class_id": 2, "bbox": [1, 1, 9, 9]}]}]}
    (tmp_path / "d.json").write_text(json.dumps(doc))
    ext = read_external_detections(tmp_path / "d.json")
    assert ext.num_classes == 3 and ext.frames[0].frame_index == 1
    m = object_mask(ext.frames[0].objects[0], (20, 20), ext.path)
    assert m.sum() == 64 and m[1:9, 1:9].all()


@pytest.mark.parametrize(
    "lines, problem",
    [
        (['{"frame_index": 0, "objects": [{"score": 1}]}'], "class_id"),
        (['{"frame_index": 0, "objects": [{"class_id": 1}]}'], "mask or a bbox"),
        (['{"num_classes": 2}', '{"frame_index": 0, "objects": [{"class_id": 2, "bbox": [0,0,2,2]}]}'], "num_classes"),
        (['{"frame_index": 0, "objects": []}', "not json"], "line 2"),
        (['{"objects": []}'], "frame_index or timestamp"),
        (['{"frame_index": 0, "objects": [{"class_id": 0, "bbox": [5, 5, 2, 9]}]}'], "bbox"),
    ],
)
def test_malformed_files_are_input_errors(tmp_path, lines, problem):
    path = tmp_path / "bad.jsonl"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=problem) as err:
        read_external_detections(path)
    assert str(path) in str(err.value)


def test_closed_set_run_without_features(tmp_path, frame):
    frames = [frame, paint_frame(seed=22)]
    seq = MemorySequence(frames)
    path = write_jsonl(tmp_path / "det.jsonl", {"num_classes": 4}, [
        {"timestamp": 0.2, "objects": [{"class_id": 2, "bbox": [30, 40, 110, 120]}]},
        {"frame_index": 0, "objects": [{"class_id": 1, "bbox": [30, 40, 110, 120]}, {"class_id": 3, "bbox": [90, 150, 190, 205]}]},
    ])
    cfg = SegmentConfig(external_detections=str(path), save_masks=True)
    run = tmp_path / "run"
    from loss_slam_cli.segment.run import segment_run

    report = segment_run(run, "memory", None, cfg, overlays_dir=run / "ov", progress=False, sequence=seq)
    assert report.path == run / "detections_closed_set.jsonl" and report.objects == 3
    out = read_detections(report.path)
    assert out.header["source"] == "closed-set" and out.latent_dim == 4
    assert [f.frame_index for f in out.frames] == [0, 1]
    assert [o.class_id for o in out.frames[0].objects] == [1, 3]
    assert (run / "ov" / "frame_000001.png").is_file()
    labels = cv2.imread(str(run / "masks_closed_set" / "frame_000000.png"), cv2.IMREAD_UNCHANGED)
    assert labels.dtype == np.uint16 and set(np.unique(labels)) == {0, 1, 2}
    again = segment_run(run, "memory", None, cfg, overlays_dir=run / "ov", progress=False, sequence=seq)
    assert again.reused == 2 and again.computed == 0


def test_closed_set_uses_the_feature_stores_frames(tmp_path, frame):
    frames = [frame, paint_frame(seed=23), paint_frame(seed=24)]
    run = tmp_path / "run"
    write_store(run, frames)
    path = write_jsonl(tmp_path / "det.jsonl", None, [{"frame_index": 1, "objects": [{"class_id": 0, "bbox": [30, 40, 110, 120]}]}])
    from loss_slam_cli.segment.run import segment_run

    report = segment_run(run, "memory", None, SegmentConfig(external_detections=str(path)), progress=False,
                         sequence=MemorySequence(frames))
    out = read_detections(report.path)
    assert [len(f.objects) for f in out.frames] == [0, 1, 0]  # every keyframe of the run, empty where no record
