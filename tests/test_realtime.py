"""`slam --realtime`: the recording paced at its own rate; keyframes skipped (not queued) when the pipeline is
behind, the skipped ones simply not keyframes; with nothing skipped, the batch run's outputs byte for byte."""

from __future__ import annotations

import json
import shutil
import threading
import time

import numpy as np
import pytest

from loss_slam_cli import cli as entry
from loss_slam_cli.config import Config, ExtractConfig, SimConfig, SlamConfig
from loss_slam_cli.datasets import open_sequence
from loss_slam_cli.detections import read_detections, within_range
from loss_slam_cli.errors import UsageError
from loss_slam_cli.feature_store import FeatureStore
from loss_slam_cli.odometry import resolve_keyframe_odometry
from loss_slam_cli.pipeline.backend_loop import odometry_noise
from loss_slam_cli.pipeline.realtime import NewestSlot, RealtimeOptions, Replay, notice
from loss_slam_cli.pipeline.slam_run import focal_from_header, run_slam, slam_params
from loss_slam_cli.sim.generate import generate
from loss_slam_cli.slam.backend import Backend
from loss_slam_cli.trajectory import format_tum

OPTS = ("--encoder", "classic", "--odometry", "noisy-gt:2", "--no-progress")
CFG = Config(extract=ExtractConfig(encoder="classic"), slam=SlamConfig(odometry="noisy-gt:2"))


def run_cli(capsys, *args) -> tuple[int, str, str]:
    try:
        entry.main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


def outputs(run) -> dict[str, bytes]:
    names = ("trajectory.tum", "odometry.tum", "landmarks.json", "detections.jsonl")
    return {name: (run / name).read_bytes().replace(str(run).encode(), b"RUN") for name in names}


def rows(path) -> np.ndarray:
    return np.loadtxt(path, comments="#", ndmin=2)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    out = tmp_path_factory.mktemp("world") / "room"
    generate(out, SimConfig(seed=31, frames=10, width=160, height=120, objects=8))
    return out


@pytest.fixture(scope="module")
def batch_run(world, tmp_path_factory):
    """The same run as `slam WORLD --batch` + OPTS, through the Python API."""
    run = tmp_path_factory.mktemp("batch") / "run"
    run_slam(world, run, CFG, progress=False, stream=False)
    return run


def test_a_full_slot_drops_its_oldest_item_and_never_blocks():
    dropped: list[str] = []
    slot: NewestSlot[str] = NewestSlot(1, dropped.append)
    for item in "abc":
        slot.offer(item)
    assert dropped == ["a", "b"] and slot.take() == "c"
    two: NewestSlot[str] = NewestSlot(2, dropped.append)
    for item in "xyz":
        two.offer(item)
    two.close()
    assert dropped[-1] == "x" and [two.take(), two.take(), two.take()] == ["y", "z", None]


def test_the_player_offers_each_keyframe_at_its_stamp_over_the_rate():
    stamps = {i: 100.0 + 0.5 * i for i in range(4)}
    replay = Replay(stamps, RealtimeOptions(rate=5.0))  # 0.1 s apart
    seen: list[tuple[int, float]] = []
    slot: NewestSlot = NewestSlot(4, lambda item: None)
    start = time.perf_counter()
    replay.play(list(stamps), lambda i: f"frame {i}", slot, skip=lambda i: None)
    while (item := slot.take()) is not None:
        seen.append(item)
    assert [i for i, _ in seen] == [0, 1, 2, 3] and seen[2][1] == "frame 2"
    offsets = [replay.available[i] - replay._t0 for i in range(4)]
    assert offsets == pytest.approx([0.0, 0.1, 0.2, 0.3], abs=1e-9)
    assert time.perf_counter() - start >= 0.3


def test_a_slow_consumer_skips_keyframes_and_the_lag_stays_bounded():
    stamps = {i: 0.01 * i for i in range(60)}  # 100 Hz offered to a consumer that takes 50 ms each
    replay = Replay(stamps, RealtimeOptions(rate=1.0, depth=1))
    skipped: list[int] = []
    slot: NewestSlot = NewestSlot(1, lambda item: replay.dropped(item[0], skipped.append))
    player = threading.Thread(target=replay.play, args=(list(stamps), lambda i: i, slot, skipped.append))
    player.start()
    while (item := slot.take()) is not None:
        time.sleep(0.05)
        replay.estimate_made(item[0])
    player.join()
    summary = replay.summary()
    assert summary["skipped"] == len(skipped) == 60 - len(replay.estimated) and summary["skipped"] > 30
    assert 59 in replay.estimated  # the last keyframe is never replaced
    # never more than the one in work and the one waiting: the lag is about two consumer steps, not the recording
    assert summary["lag_s"]["max"] < 0.5 and "skipped (the pipeline fell behind)" in notice(summary)


def test_a_reader_slower_than_the_pace_skips_keyframes_unread_and_keeps_the_schedule():
    stamps = {i: 0.02 * i for i in range(30)}  # 50 Hz, each read takes 50 ms
    replay = Replay(stamps, RealtimeOptions(rate=1.0, depth=2))
    read: list[int] = []
    unread: list[int] = []
    slot: NewestSlot = NewestSlot(30, lambda item: None)  # nothing taken: only the player skips here

    def slow_read(i: int) -> int:
        time.sleep(0.05)
        read.append(i)
        return i

    replay.play(list(stamps), slow_read, slot, unread.append)
    assert sorted(read + unread) == list(range(30)) and 29 in read and len(read) < 20
    assert sorted(replay.skipped) == unread and sorted(replay.available) == read
    late = [time.perf_counter() - replay.due(29)]  # the player ends near the recording's end, not 30 reads later
    assert late[0] < 0.5


def test_bad_realtime_options_are_one_line_errors(world, tmp_path, capsys):
    with pytest.raises(UsageError, match="realtime-rate"):
        RealtimeOptions(rate=0.0)
    code, _, err = run_cli(capsys, "slam", world, "--run", tmp_path / "a", "--realtime", "--batch", *OPTS)
    assert code == 2 and "drop --batch" in err and len(err.strip().splitlines()) == 1
    code, _, err = run_cli(capsys, "slam", world, "--run", tmp_path / "b", "--realtime", "--detections", "oracle", *OPTS)
    assert code == 2 and "given detections" in err
    code, _, err = run_cli(capsys, "slam", world, "--run", tmp_path / "c", "--realtime-rate", "-1", *OPTS)
    assert code == 2 and "realtime_rate" in err and "Traceback" not in err


def test_with_nothing_skipped_the_realtime_run_gives_the_batch_outputs(world, batch_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(batch_run, run)  # features and segments cached: each keyframe takes far less than its period
    for name in ("trajectory.tum", "odometry.tum", "landmarks.json", "report.json"):
        (run / name).unlink()
    code, _, err = run_cli(capsys, "slam", world, "--run", run, "--realtime-rate", "0.1", *OPTS)  # 2 s apart
    assert code == 0, err
    report = json.loads((run / "report.json").read_text())
    assert report["realtime"]["skipped"] == 0, "the machine was too slow for this test's pace"
    assert outputs(run) == outputs(batch_run)
    assert report["keyframes"]["total"] == 10 and report["keyframes"]["skipped_realtime"] == 0
    assert 0 <= report["realtime"]["lag_s"]["median"] <= report["realtime"]["lag_s"]["max"] < 2 * 2.0
    assert "real-time replay at 0.1x: 0 of 10 keyframes skipped, lag median" in err


def test_skipped_keyframes_are_simply_not_keyframes(world, batch_run, tmp_path, capsys):
    run = tmp_path / "run"
    code, _, err = run_cli(capsys, "slam", world, "--run", run, "--realtime-rate", "50", *OPTS)  # 10 frames in 40 ms
    assert code == 0, err
    report = json.loads((run / "report.json").read_text())
    rt = report["realtime"]
    kept = [f.frame_index for f in read_detections(run / "detections.jsonl").frames]
    assert rt["skipped"] == len(rt["skipped_frames"]) > 0 and rt["keyframes"] == 10
    assert sorted(kept + rt["skipped_frames"]) == list(range(10)) and kept[-1] == 9
    assert report["keyframes"] == {"total": 10, "used": len(kept), "skipped_no_odometry": 0, "skipped_realtime": rt["skipped"]}
    assert f"{rt['skipped']} of 10 keyframes skipped (the pipeline fell behind)" in err
    manifest = json.loads((run / "features" / "manifest.json").read_text())
    assert manifest["complete"] is False  # a later run completes the store
    assert not any(FeatureStore(run).frame_path(i).is_file() for i in rt["skipped_frames"])  # never encoded
    # the odometry of the kept keyframes is the batch run's at the same stamps (the steps between them compose)
    np.testing.assert_array_equal(rows(run / "odometry.tum"), rows(batch_run / "odometry.tum")[kept])
    # and the estimate is what the back end makes of the kept keyframes alone, with the run's odometry noise
    batch = read_detections(batch_run / "detections.jsonl")
    frames = [batch.frames[i] for i in kept]
    assert [f.to_json() for f in frames] == [f.to_json() for f in read_detections(run / "detections.jsonl").frames]
    with open_sequence(world) as seq:
        full = resolve_keyframe_odometry(seq, np.array([f.timestamp for f in batch.frames]), CFG.dataset, CFG.slam)
        focal = focal_from_header(CFG.slam, {}, seq.K)
    backend = Backend(slam_params(CFG.slam, focal, batch.header), batch.latent_dim, odometry_noise(full))
    for k, f in zip(kept, frames):
        backend.add_keyframe(f.timestamp, full.poses[k], within_range(f.objects, CFG.dataset.max_depth), f.frame_index)
    body = [line for line in (run / "trajectory.tum").read_text().splitlines() if not line.startswith("#")]
    assert body == [line for line in format_tum(backend.finish().trajectory).splitlines() if not line.startswith("#")]


def test_the_replay_pace_is_not_remembered_by_the_run(world, batch_run, tmp_path, capsys):
    """`--realtime` is this command's choice: a later `slam --run RUN` runs at full speed, skipping nothing."""
    run = tmp_path / "run"
    code, _, err = run_cli(capsys, "slam", world, "--run", run, "--realtime-rate", "50", *OPTS)
    assert code == 0, err
    assert json.loads((run / "run.json").read_text())["config"]["slam"]["realtime"] is True  # recorded as run
    code, _, err = run_cli(capsys, "slam", "--run", run, *OPTS)
    assert code == 0, err
    report = json.loads((run / "report.json").read_text())
    assert not report.get("realtime") and report["keyframes"]["used"] == 10
