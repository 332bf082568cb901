"""The run loop (cache, resume, outputs) and the `loss-slam segment` command."""

import json
import os
import subprocess
import sys
import threading

import cv2
import numpy as np
import pytest
from segment_helpers import MemorySequence, paint_frame, write_store

from loss_slam_cli.config import SegmentConfig
from loss_slam_cli.detections import read_detections
from loss_slam_cli.feature_store import FeatureStore
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.frame import Frame
from loss_slam_cli.segment.run import FrameHooks, segment_run

FAST = SegmentConfig(preset="fast")


@pytest.fixture(scope="module")
def frames():
    return [paint_frame(seed=30 + i) for i in range(3)]


def run_dir(tmp_path, frames, name="run"):
    run = tmp_path / name
    write_store(run, frames)
    return run


class Interrupting(MemorySequence):
    """Raises KeyboardInterrupt when frame `at` is loaded, as Ctrl-C would (once `wait_for` is set, if given)."""

    def __init__(self, frames, at, wait_for: threading.Event | None = None):
        super().__init__(frames)
        self.at, self.wait_for = at, wait_for

    def __getitem__(self, index: int) -> Frame:
        if index == self.at:
            if self.wait_for is not None:
                assert self.wait_for.wait(60)
            raise KeyboardInterrupt
        return super().__getitem__(index)


class Shifted(MemorySequence):
    """Another recording of the same frames: its stamps are 5 s later."""

    def __getitem__(self, index: int) -> Frame:
        f = super().__getitem__(index)
        return Frame(f.timestamp + 5.0, f.rgb, f.depth, f.K)


def test_interrupted_run_resumes_and_matches_a_fresh_run(tmp_path, frames, monkeypatch):
    """Ctrl-C while frame 1 is being segmented (frames in flight): frame 1 still finishes and is cached. The
    interrupt waits until frame 1's segmentation has started: before it, the frame would be cancelled, not lost."""
    import loss_slam_cli.segment.open_set as open_set  # segment_run imports segment_frame from it when it runs

    started, second_started, real = [], threading.Event(), open_set.segment_frame

    def observed_segment_frame(*args, **kwargs):
        started.append(1)
        if len(started) == 2:
            second_started.set()
        return real(*args, **kwargs)

    monkeypatch.setattr(open_set, "segment_frame", observed_segment_frame)
    run = run_dir(tmp_path, frames)
    with pytest.raises(KeyboardInterrupt):
        segment_run(run, "memory", None, FAST, progress=False, sequence=Interrupting(frames, 2, second_started))
    assert not (run / "detections.jsonl").exists()  # only written once every frame is done
    assert sorted(p.name for p in (run / "segments" / "open-set").iterdir()) == ["frame_000000.json", "frame_000001.json"]
    resumed = segment_run(run, "memory", None, FAST, progress=False, sequence=MemorySequence(frames))
    assert (resumed.computed, resumed.reused, resumed.frames) == (1, 2, 3)

    fresh_run = run_dir(tmp_path, frames, "fresh")
    fresh = segment_run(fresh_run, "memory", None, FAST, progress=False, sequence=MemorySequence(frames))
    assert fresh.path.read_bytes() == resumed.path.read_bytes()
    out = read_detections(resumed.path)
    assert out.header["source"] == "segment" and out.latent_dim == 384
    assert out.header["encoder"] == {"name": "oracle"} and out.header["segment"]["grabcut_roi_margin"] == 24  # the preset
    assert [len(f.objects) for f in out.frames] == [3, 3, 3]
    assert [f.timestamp for f in out.frames] == pytest.approx([0.0, 0.2, 0.4])


class Logging(MemorySequence):
    """Writes down each frame read and the thread that read it."""

    def __init__(self, frames, log):
        super().__init__(frames)
        self.log = log

    def __getitem__(self, index: int) -> Frame:
        self.log.append(("read", index, threading.current_thread().name))
        return super().__getitem__(index)


@pytest.mark.parametrize("in_flight", [1, 2])
def test_frames_in_flight_are_read_in_order_and_handed_over_in_order(tmp_path, frames, in_flight):
    """Up to [segment] threads frames are segmented at once (here 2, the fast preset's), after the first, which is
    segmented alone (the first result waited for): the dataset is read on the calling thread in order, the
    detections are handed over in order, and the output is the one-at-a-time run's."""
    log: list[tuple] = []
    hooks = FrameHooks(before=lambda index: None, after=lambda fd: log.append(("after", fd.frame_index)), in_flight=in_flight)
    report = segment_run(run_dir(tmp_path, frames, f"in_flight_{in_flight}"), "memory", None, FAST, progress=False,
                         sequence=Logging(frames, log), hooks=hooks)
    assert [e[1] for e in log if e[0] == "after"] == [0, 1, 2]
    assert [e[1] for e in log if e[0] == "read"] == [0, 1, 2]
    assert {e[2] for e in log if e[0] == "read"} == {threading.current_thread().name}
    order = [e[:2] for e in log]
    assert order.index(("after", 0)) < order.index(("read", 1))
    assert order.index(("read", 2)) < order.index(("after", 1)) if in_flight == 2 else order.index(("after", 1)) < order.index(("read", 2))
    one_at_a_time = segment_run(run_dir(tmp_path, frames, "serial"), "memory", None, FAST, progress=False,
                                sequence=MemorySequence(frames), hooks=FrameHooks(lambda index: None, lambda fd: None))
    assert report.path.read_bytes() == one_at_a_time.path.read_bytes()


def test_cache_follows_parameters_and_damage(tmp_path, frames):
    run = run_dir(tmp_path, frames[:2])
    seq = MemorySequence(frames[:2])
    first = segment_run(run, "memory", None, FAST, progress=False, sequence=seq)
    assert first.computed == 2
    again = segment_run(run, "memory", None, FAST, progress=False, sequence=seq)
    assert (again.computed, again.reused) == (0, 2)
    # a parameter that changes results redoes every frame; one that does not (save_masks off) does not
    changed = segment_run(run, "memory", None, SegmentConfig(preset="fast", min_area=500), progress=False, sequence=seq)
    assert changed.computed == 2
    (run / "segments" / "open-set" / "frame_000001.json").write_text("{trunc")
    repaired = segment_run(run, "memory", None, SegmentConfig(preset="fast", min_area=500), progress=False, sequence=seq)
    assert (repaired.computed, repaired.reused) == (1, 1)
    # new features for a frame (re-extraction) redo that frame
    store = FeatureStore(run)
    f = store.read(1)
    f.saliency = f.saliency * 0.9
    store.write(f)
    refeatured = segment_run(run, "memory", None, SegmentConfig(preset="fast", min_area=500), progress=False, sequence=seq)
    assert (refeatured.computed, refeatured.reused) == (1, 1)


def test_overlays_and_masks_are_written_even_for_cached_frames(tmp_path, frames):
    run = run_dir(tmp_path, frames[:1])
    seq = MemorySequence(frames[:1])
    segment_run(run, "memory", None, FAST, progress=False, sequence=seq)
    cfg = SegmentConfig(preset="fast", save_masks=True)
    report = segment_run(run, "memory", None, cfg, overlays_dir=tmp_path / "ov", progress=False, sequence=seq)
    assert report.computed == 1
    png = cv2.imread(str(tmp_path / "ov" / "frame_000000.png"))
    assert png.shape[1] == 3 * 320 and png.shape[0] > 240
    labels = cv2.imread(str(run / "masks" / "frame_000000.png"), cv2.IMREAD_UNCHANGED)
    assert labels.dtype == np.uint16 and labels.shape == (240, 320)
    out = read_detections(report.path)
    for j, det in enumerate(out.frames[0].objects, start=1):
        assert (labels == j).sum() == det.area


def test_dataset_problems_are_clear_errors(tmp_path, frames):
    run = run_dir(tmp_path, frames[:1])
    with pytest.raises(UsageError, match="give the DATASET"):
        segment_run(run, None, None, FAST, progress=False, sequence=MemorySequence(frames[:1]))
    with pytest.raises(InputError, match="another dataset"):  # frame 0 of this dataset is at t = 5 s, not 0
        segment_run(run, "memory", None, FAST, progress=False, sequence=Shifted(frames[:1]))
    with pytest.raises(InputError, match="no feature store"):
        segment_run(tmp_path / "empty", "memory", None, FAST, progress=False, sequence=MemorySequence(frames))


def test_train_min_is_off_in_the_presets_wins_when_set_and_recomputes_the_cache(tmp_path, frames):
    from dataclasses import replace

    from loss_slam_cli.segment.presets import apply_preset

    assert apply_preset(SegmentConfig()).train_min == 0 and apply_preset(FAST).train_min == 0
    assert apply_preset(SegmentConfig(preset="fast", train_min=600)).train_min == 600
    with pytest.raises(UsageError, match="--train-min -1"):
        apply_preset(SegmentConfig(train_min=-1))
    run = run_dir(tmp_path, frames[:1])
    seq = MemorySequence(frames[:1])
    assert segment_run(run, "memory", None, FAST, progress=False, sequence=seq).computed == 1
    lowered = segment_run(run, "memory", None, replace(FAST, train_min=10_000), progress=False, sequence=seq)
    assert lowered.computed == 1  # another training set: the cached frame is not reused
    assert read_detections(lowered.path).header["segment"]["train_min"] == 10_000


def test_unknown_preset_is_a_usage_error(tmp_path, frames):
    with pytest.raises(UsageError, match="preset"):
        segment_run(run_dir(tmp_path, frames[:1]), "memory", None, SegmentConfig(preset="turbo"), progress=False,
                    sequence=MemorySequence(frames[:1]))


# ------------------------------------------------------------------------------------------------
# the command line, on a TUM folder written by the datasets writer


def cli(*args):
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-m", "loss_slam_cli", *args], capture_output=True, text=True, env=env)


def test_segment_command_on_a_tum_folder(tmp_path, frames):
    from loss_slam_cli.datasets import write
    from loss_slam_cli.datasets import open_sequence

    dataset = tmp_path / "tum"
    stamp0 = 1000.0
    write.write_sequence(
        dataset, [Frame(stamp0 + 0.2 * i, f.rgb, f.depth, f.K) for i, f in enumerate(frames[:2])], "tum", frames[0].K
    )
    seq = open_sequence(dataset)
    run = tmp_path / "run"
    store = write_store(run, frames[:2], dataset_path=dataset, dataset_format="tum")
    for i in range(2):  # the features' stamps as extract records them: the dataset's
        f = store.read(i)
        f.timestamp = float(seq.timestamps[i])
        store.write(f)

    r = cli("segment", str(run), "--preset", "fast", "--overlays", str(tmp_path / "ov"), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "2 computed" in r.stdout and "detections.jsonl" in r.stdout
    out = read_detections(run / "detections.jsonl")
    assert [len(f.objects) for f in out.frames] == [3, 3]
    assert out.header["dataset"]["format"] == "tum"
    for det in out.frames[0].objects:  # TUM depth is millimetre-quantised: still on the surface
        assert min(abs(det.point[2] - z) for z in (1.2, 1.5, 1.8)) < 0.005
    assert (tmp_path / "ov" / "frame_000001.png").is_file()

    r = cli("segment", str(run), str(dataset), "--preset", "fast", "--no-progress")
    assert r.returncode == 0 and "2 from the cache" in r.stdout

    ext = tmp_path / "yolo.jsonl"
    ext.write_text(json.dumps({"frame_index": 1, "objects": [{"class_id": 7, "bbox": [30, 40, 110, 120]}]}) + "\n")
    r = cli("segment", str(run), "--detections", str(ext), "--num-classes", "80", "--no-progress")
    assert r.returncode == 0, r.stderr
    closed = read_detections(run / "detections_closed_set.jsonl")
    assert closed.latent_dim == 80 and closed.frames[1].objects[0].class_id == 7


def test_segment_command_errors_are_one_line(tmp_path):
    r = cli("segment", str(tmp_path / "nowhere"), "--no-progress")
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "extract" in r.stderr
    r = cli("segment", str(tmp_path), "--elbow-pick", "middle")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "--elbow-pick middle" in r.stderr
    r = cli("segment", str(tmp_path), "--train-min", "-1")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "train-min" in r.stderr
    r = cli("segment", str(tmp_path), "--detections", str(tmp_path / "missing.jsonl"))
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1 and "missing.jsonl" in r.stderr
