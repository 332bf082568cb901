"""segment attaches the ground-truth object id to each detection when the dataset has instance masks."""

import cv2
import numpy as np
from segment_helpers import MemorySequence, paint_frame, write_store

from loss_slam_cli.config import SegmentConfig
from loss_slam_cli.detections import read_detections
from loss_slam_cli.segment.ground_truth import find_ground_truth, ground_truth_id
from loss_slam_cli.segment.run import segment_run


def write_masks(folder, frames, dt=0.2, skip=()):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "masks").mkdir()
    lines = ["# instance masks: uint16, 0 = room, else the object id"]
    for i, f in enumerate(frames):
        if i in skip:
            continue
        cv2.imwrite(str(folder / "masks" / f"{i:06d}.png"), np.where(f.ids > 0, f.ids, 0).astype(np.uint16))
        lines.append(f"{i * dt:.6f} masks/{i:06d}.png")
    (folder / "masks.txt").write_text("\n".join(lines) + "\n")


def test_detections_carry_the_object_they_show(tmp_path):
    frames = [paint_frame(seed=40 + i) for i in range(3)]
    dataset = tmp_path / "dataset"
    write_masks(dataset, frames, skip=(2,))
    run = tmp_path / "run"
    write_store(run, frames)
    report = segment_run(run, dataset, None, SegmentConfig(preset="fast"), progress=False,
                         sequence=MemorySequence(frames))
    got = read_detections(report.path).frames
    checked = 0
    for f, fd in zip(frames, got):
        assert fd.objects
        for det in fd.objects:
            if fd.frame_index == 2:  # no mask for this frame: no id
                assert det.gt_object_id is None
                continue
            x0, y0, x1, y1 = det.bbox
            u, v = int(round(det.pixel[0])), int(round(det.pixel[1]))
            assert det.gt_object_id is not None and det.gt_object_id > 0
            assert f.ids[v, u] == det.gt_object_id  # the painted objects are convex: the centroid is on them
            checked += 1
    assert checked >= 4


def test_no_masks_no_ids(tmp_path):
    frames = [paint_frame(seed=50)]
    run = tmp_path / "run"
    write_store(run, frames)
    (tmp_path / "dataset").mkdir()
    report = segment_run(run, tmp_path / "dataset", None, SegmentConfig(preset="fast"), progress=False,
                         sequence=MemorySequence(frames))
    got = read_detections(report.path).frames
    assert got[0].objects and all(d.gt_object_id is None for d in got[0].objects)
    assert find_ground_truth(tmp_path / "dataset") is None


def test_majority_rule():
    truth = np.zeros((10, 10), np.uint16)
    truth[:, :6] = 3
    mask = np.zeros((10, 10), bool)
    mask[:, 2:8] = True  # 40 px of object 3, 20 of room
    assert ground_truth_id(mask, truth) == 3
    mask[:, :] = False
    mask[:, 4:10] = True  # 20 of 60 px: mostly room
    assert ground_truth_id(mask, truth) is None
    assert ground_truth_id(np.ones((5, 5), bool), truth) == 3  # any resolution, nearest


def test_the_id_is_read_on_the_masks_box_as_on_the_whole_image():
    """ground_truth_id looks only at the mask's box at the truth's size: the same pixels as the whole mask
    resampled there, so the same id, for masks smaller, equal and larger than the truth image."""
    from loss_slam_cli.segment.resample import resize_nearest

    rng = np.random.default_rng(5)
    truth = np.zeros((48, 64), np.uint16)
    truth[10:30, 5:25], truth[20:40, 30:60], truth[0:8, 50:64] = 3, 7, 9
    for shape in ((35, 47), (48, 64), (97, 131)):
        for _ in range(40):
            mask = np.zeros(shape, bool)
            y, x = rng.integers(0, shape[0]), rng.integers(0, shape[1])
            mask[y:y + rng.integers(1, shape[0]), x:x + rng.integers(1, shape[1])] = True
            ids = truth[resize_nearest(mask, truth.shape)]
            values, counts = np.unique(ids, return_counts=True)
            best = values[np.argmax(counts)]
            want = int(best) if best > 0 and counts.max() >= 0.5 * ids.size else None
            assert ground_truth_id(mask, truth) == want
