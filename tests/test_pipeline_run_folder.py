"""The pipeline layer: a run folder remembers its inputs, stages line up, slam fails fast, and the incremental
back end gives the batch run's outputs byte for byte."""

from __future__ import annotations

import dataclasses
import json
import time

import numpy as np
import pytest

from loss_slam_cli import cli as entry
from loss_slam_cli.config import SimConfig, SlamConfig
from loss_slam_cli.datasets import open_sequence
from loss_slam_cli.datasets import ros_messages as rm
from loss_slam_cli.datasets.write import message_writer
from loss_slam_cli.detections import read_detections
from loss_slam_cli.pipeline.backend_loop import odometry_noise, run_backend
from loss_slam_cli.pipeline.slam_run import slam_params
from loss_slam_cli.sim.generate import generate
from loss_slam_cli.slam.backend import Backend
from loss_slam_cli.odometry.keyframes import OdometrySpec, keyframe_odometry
from loss_slam_cli.trajectory import format_tum

RGB_TOPIC = "/camera/color/image_raw"
FRONT_END = ("--encoder", "classic")


def run_cli(capsys, *args) -> tuple[int, str, str]:
    try:
        entry.main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


def one_line(err: str) -> str:
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("loss-slam: error:"), err
    return lines[0]


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    out = tmp_path_factory.mktemp("world") / "room"
    generate(out, SimConfig(seed=31, frames=10, width=160, height=120, objects=8))
    return out


@pytest.fixture(scope="module")
def bag(world, tmp_path_factory):
    """A ROS1 bag that needs options: two colour topics (so --rgb-topic) and no CameraInfo (so --intrinsics)."""
    path = tmp_path_factory.mktemp("bag") / "robot.bag"
    with open_sequence(world) as seq, message_writer(path, "rosbag1") as add:
        odometry = seq.odometry
        for i in range(len(seq)):
            f = seq[i]
            t = f.timestamp
            add("/odom", rm.ODOMETRY, rm.odometry_fields(t, "odom", "camera", odometry.poses()[i]), t)
            add(RGB_TOPIC, rm.IMAGE, rm.image_fields(t, "camera", f.rgb, "rgb8"), t)
            add("/camera/ir/image_raw", rm.IMAGE, rm.image_fields(t, "camera", f.rgb[..., ::-1].copy(), "rgb8"), t)
            add("/camera/depth/image_raw", rm.IMAGE, rm.depth_image_fields(t, "camera", f.depth, "32FC1"), t)
        K = seq.K
    return path, f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}"


def outputs(run) -> dict[str, bytes]:
    """The outputs, with the run folder's own path (named in headers) replaced."""
    names = ("trajectory.tum", "odometry.tum", "landmarks.json", "associations.jsonl", "detections.jsonl")
    return {name: (run / name).read_bytes().replace(str(run).encode(), b"RUN") for name in names}


def test_stages_given_only_the_run_folder_repeat_no_option_and_match_one_slam(bag, tmp_path, capsys):
    path, intrinsics = bag
    dataset_opts = ("--rgb-topic", RGB_TOPIC, "--intrinsics", intrinsics)
    code, _, err = run_cli(capsys, "extract", path, "--run", tmp_path / "staged", *dataset_opts, *FRONT_END, "--no-progress")
    assert code == 0, err
    code, _, err = run_cli(capsys, "segment", tmp_path / "staged", "--no-progress")
    assert code == 0, err
    code, _, err = run_cli(capsys, "slam", "--run", tmp_path / "staged", "--no-progress")
    assert code == 0, err
    code, _, err = run_cli(capsys, "slam", path, "--run", tmp_path / "one", *dataset_opts, *FRONT_END, "--no-progress")
    assert code == 0, err
    staged, one = outputs(tmp_path / "staged"), outputs(tmp_path / "one")
    for name in staged:
        assert staged[name] == one[name], name
    record = json.loads((tmp_path / "staged" / "run.json").read_text())
    assert record["dataset"]["format"] == "rosbag1" and record["config"]["dataset"]["rgb_topic"] == RGB_TOPIC
    assert set(record["stages"]) == {"dataset", "extract", "segment", "slam"}
    assert (tmp_path / "staged" / "config.toml").read_text().count("[dataset]") == 1


def test_without_the_options_the_bag_says_which_to_pass(bag, tmp_path, capsys):
    path, _ = bag
    code, _, err = run_cli(capsys, "extract", path, "--run", tmp_path / "r", *FRONT_END, "--no-progress")
    assert code == 2 and "--rgb-topic" in one_line(err)


def test_a_contradicting_option_is_one_line_and_overwrite_starts_afresh(bag, tmp_path, capsys):
    path, intrinsics = bag
    run = tmp_path / "run"
    opts = ("--rgb-topic", RGB_TOPIC, "--intrinsics", intrinsics, *FRONT_END, "--no-progress")
    assert run_cli(capsys, "extract", path, "--run", run, *opts)[0] == 0
    code, _, err = run_cli(capsys, "segment", run, "--rgb-topic", "/camera/ir/image_raw", "--no-progress")
    line = one_line(err)
    assert code == 2 and "--rgb-topic ([dataset] rgb_topic)" in line and RGB_TOPIC in line and "--overwrite" in line
    code, _, err = run_cli(capsys, "slam", "--run", run, "--every", "2", "--no-progress")
    assert code == 2 and "--every ([extract] every)" in one_line(err)
    features = sorted((run / "features").glob("frame_*.npz"))
    code, _, err = run_cli(capsys, "extract", "--run", run, "--every", "2", "--overwrite", "--no-progress")
    assert code == 0, err
    assert len(sorted((run / "features").glob("frame_*.npz"))) < len(features)
    assert json.loads((run / "run.json").read_text())["config"]["extract"]["every"] == 2


def test_slam_without_the_odometry_it_asks_for_fails_before_any_extraction(world, tmp_path, capsys):
    import shutil

    bare = tmp_path / "bare"  # neither odometry.txt nor ground truth
    shutil.copytree(world, bare, ignore=shutil.ignore_patterns("odometry.txt", "groundtruth.txt", "detections_oracle.jsonl"))
    for spec in ("noisy-gt:2", "tf"):
        started = time.perf_counter()
        code, _, err = run_cli(capsys, "slam", bare, "--odometry", spec, "--run", tmp_path / "run", "--no-progress")
        assert time.perf_counter() - started < 1.0, spec
        assert code != 0 and str(bare) in one_line(err), spec
        assert not (tmp_path / "run" / "features").exists()
    code, _, err = run_cli(capsys, "slam", bare, "--odometry", "noisy-gt:2", "--backend", "xx", "--run", tmp_path / "run")
    assert code == 2 and "--backend ([slam] backend)" in one_line(err)


def test_the_incremental_backend_fed_keyframe_by_keyframe_equals_the_batch_run(world):
    detections = read_detections(world / "detections_oracle.jsonl")
    with open_sequence(world) as seq:
        gt = seq.groundtruth
    stamps = np.array([f.timestamp for f in detections.frames])
    odometry = keyframe_odometry(OdometrySpec("noisy-gt", multiplier=3, seed=4), stamps, dataset_odometry=None,
                                 groundtruth=gt, sigma_rotation=0.0, sigma_translation=0.0, noisy_gt_base_std=0.001, max_gap=1.0)
    params = slam_params(dataclasses.replace(SlamConfig(), backend="em"), 150.0)
    batch = run_backend(detections.frames, odometry, params, detections.latent_dim)

    backend = Backend(params, detections.latent_dim, odometry_noise(odometry))
    poses = []
    for frame, T in zip(detections.frames, odometry.poses):
        estimate = backend.add_keyframe(frame.timestamp, T, frame.objects, frame.frame_index)
        assert len(estimate.decisions) == len(frame.objects) and estimate.pose.shape == (4, 4)
        poses.append(estimate.pose)
    live = backend.finish()
    assert format_tum(live.trajectory) == format_tum(batch.trajectory)
    assert [(o.landmark, o.kind) for o in live.observations] == [(o.landmark, o.kind) for o in batch.observations]
    assert [lm.position.tobytes() for lm in live.landmarks] == [lm.position.tobytes() for lm in batch.landmarks]
    assert np.allclose(poses[-1], live.trajectory.poses()[-1], atol=1e-6)
    with pytest.raises(Exception, match="stamps must increase"):
        backend.add_keyframe(stamps[0], odometry.poses[0], [])


def test_the_documented_live_example_runs(world):
    import subprocess
    import sys
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "live_backend.py"
    r = subprocess.run([sys.executable, str(example), str(world)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 11 and lines[-1].startswith("10 keyframes") and "landmarks" in lines[-1]


def test_the_streamed_front_and_back_end_give_the_batch_outputs(world, tmp_path, capsys):
    opts = ("--encoder", "classic", "--odometry", "noisy-gt:2", "--no-progress")
    code, _, err = run_cli(capsys, "slam", world, "--run", tmp_path / "batch", "--batch", *opts)
    assert code == 0, err
    code, _, err = run_cli(capsys, "slam", world, "--run", tmp_path / "stream", "--stream", *opts)
    assert code == 0, err
    batch, stream = outputs(tmp_path / "batch"), outputs(tmp_path / "stream")
    assert batch == stream
    report = json.loads((tmp_path / "stream" / "report.json").read_text())
    assert report["complete"] is True and "streamed" in report["detections"]["source"]
    code, _, err = run_cli(capsys, "slam", world, "--run", tmp_path / "stream", "--stream", *opts)  # resumes: all cached
    assert code == 0, err and outputs(tmp_path / "stream") == batch
