"""Bad input corpus: what a later hunt over the newer options found (view, eval's outputs, slam --odometry,
batch --ray and its done-markers), each a traceback or a silently poorer result before it was fixed."""

from __future__ import annotations

import contextlib
import json
import shutil

import pytest
from bad_input_helpers import assert_clean_error, run_cli, sim_dataset, write

from loss_slam_cli.pipeline.batch import BATCH_DONE


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return sim_dataset(tmp_path_factory.mktemp("hunt"))


@pytest.fixture(scope="module")
def run(world):
    """A finished slam run (oracle detections), made from the dataset's folder with a relative dataset path."""
    from loss_slam_cli import cli

    with contextlib.chdir(world.parent):
        try:
            cli.main(["slam", world.name, "--run", "run", "--detections", "oracle", "--no-progress", "--no-map-png"])
        except SystemExit as exc:
            assert not exc.code
    return world.parent / "run"


def copy_run(run, tmp_path):
    return shutil.copytree(run, tmp_path / "run")


def _edit(path, change):
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


VIEW_FILES = {
    "landmarks.json a list": ("landmarks.json", lambda p: p.write_text("[]")),
    "landmarks.json item a number": ("landmarks.json", lambda p: _edit(p, lambda d: d.update(landmarks=[5]))),
    "report.json of another structure": ("report.json", lambda p: p.write_text('{"dataset": 5}')),
    "report.json detections a string": ("report.json", lambda p: _edit(p, lambda d: d.update(detections="x"))),
    "run.json a list": ("run.json", lambda p: p.write_text("[]")),
}


@pytest.mark.parametrize("case", list(VIEW_FILES))
def test_view_of_a_run_with_a_malformed_file(run, tmp_path, capsys, case):
    name, damage = VIEW_FILES[case]
    copy = copy_run(run, tmp_path)
    damage(copy / name)
    assert_clean_error(run_cli(capsys, "view", copy, "--png"), name)
    assert not (copy / "map.png").exists()


def test_view_from_another_working_folder_finds_the_dataset(run, world, tmp_path, monkeypatch):
    """report.json names the dataset as slam was given it (here relative): run.json's record is used."""
    from loss_slam_cli.views.run_folder import RunFolder

    assert json.loads((run / "report.json").read_text())["dataset"] == world.name
    monkeypatch.chdir(tmp_path)
    folder = RunFolder(run)
    assert folder.dataset == world.resolve() and folder.objects and folder.groundtruth is not None


def test_view_of_a_run_whose_dataset_is_gone_says_so(run, tmp_path, capsys):
    copy = copy_run(run, tmp_path)
    gone = tmp_path / "moved_away"
    _edit(copy / "run.json", lambda d: d["dataset"].update(path=str(gone)))
    _edit(copy / "report.json", lambda d: d.update(dataset=str(gone)))
    r = run_cli(capsys, "view", copy, "--png")
    assert r.code == 0, r.stderr
    notes = [ln for ln in r.stderr.splitlines() if ln.startswith("loss-slam: note:")]
    assert len(notes) == 1 and str(gone) in notes[0] and "no keyframe images" in notes[0]


@pytest.mark.parametrize("option", ["--save-results", "--json", "--plot"])
def test_eval_output_that_is_a_folder_is_named_not_its_temp_file(run, world, tmp_path, capsys, option):
    (tmp_path / "out").mkdir()
    line = assert_clean_error(run_cli(capsys, "eval", run / "trajectory.tum", world / "groundtruth.txt", option,
                                      tmp_path / "out"), f"{tmp_path / 'out'}: is a folder")
    assert ".tmp" not in line


def test_view_mcap_that_is_a_folder_is_named_not_its_temp_file(run, tmp_path, capsys):
    copy = copy_run(run, tmp_path)
    (copy / "map.mcap").mkdir()
    line = assert_clean_error(run_cli(capsys, "view", copy, "--mcap", "--no-images"), "map.mcap: is a folder")
    assert ".partial" not in line


def test_slam_noisy_gt_with_a_negative_seed(world, tmp_path, capsys):
    r = run_cli(capsys, "slam", world, "--run", tmp_path / "run", "--detections", "oracle", "--odometry",
                "noisy-gt:1:-3", "--no-progress")
    assert_clean_error(r, "--odometry", "seed")
    assert r.code == 2 and not (tmp_path / "run" / "trajectory.tum").exists()


def test_batch_ray_address_nobody_answers_on_fails_at_once(world, tmp_path, capsys):
    r = run_cli(capsys, "batch", world, "--runs", tmp_path / "runs", "--detections", "oracle", "--ray", "127.0.0.1:1",
                "--no-progress")
    assert_clean_error(r, "--ray 127.0.0.1:1", "no Ray head answers")


@pytest.mark.parametrize("summary", ["x", {"run": "x"}, {"keyframes": -1, "landmarks": 0, "ape_unaligned_m": None,
                                                          "run": "x"}])
def test_batch_with_a_damaged_done_marker_runs_the_recording_again(world, tmp_path, capsys, summary):
    args = ["batch", world, "--runs", tmp_path / "runs", "--detections", "oracle", "--no-progress"]
    assert run_cli(capsys, *args).code == 0
    marker = tmp_path / "runs" / world.name / BATCH_DONE
    _edit(marker, lambda d: d.update(summary=summary))
    r = run_cli(capsys, *args)
    assert r.code == 0, r.stderr
    assert json.loads(marker.read_text())["summary"]["keyframes"] == 12  # run again and marked done afresh


def test_run_record_that_is_a_list(world, tmp_path, capsys):
    write(tmp_path / "run" / "run.json", "[]")
    assert_clean_error(run_cli(capsys, "slam", "--run", tmp_path / "run", "--detections", "oracle", "--no-progress"),
                       "run.json", "not a loss-slam run record")


def test_slam_odom_frame_not_in_the_tf_tree_is_an_error_not_a_fallback(tmp_path, capsys):
    """--odom-frame named by the user and missing from the recording's TF tree: the run used to fall back to
    RGB-D odometry without a word."""
    from loss_slam_cli.config import SimConfig
    from loss_slam_cli.sim.generate import generate

    bag = tmp_path / "robot"
    generate(bag, SimConfig(seed=3, frames=6, width=64, height=48, objects=6, format="mcap", robot="tf"))
    recording = next(bag.glob("*.mcap"))
    r = run_cli(capsys, "slam", recording, "--run", tmp_path / "run", "--detections", "oracle", "--odom-frame",
                "odm", "--no-progress")
    assert_clean_error(r, "--odom-frame odm", "no frame 'odm' in the TF tree")
    assert not (tmp_path / "run" / "trajectory.tum").exists()


@pytest.mark.parametrize("command", [["info"], ["slam", "--detections", "oracle", "--no-progress"]])
@pytest.mark.parametrize("option", [["--rgb-topic", "/camera/rgb/image_color"], ["--odometry-topic", "/odom"],
                                    ["--typestore", "ROS2_HUMBLE"], ["--groundtruth-frame", "world"]])
def test_a_recording_option_on_a_tum_folder_is_refused(world, tmp_path, capsys, command, option):
    """It used to be ignored without a word (the run used rgb.txt's images while the user meant a topic)."""
    run = ["--run", tmp_path / "run"] if command[0] == "slam" else []
    error = assert_clean_error(run_cli(capsys, command[0], world, *option, *run, *command[1:]), option[0], "TUM")
    assert str(world) in error


def test_eval_topic_with_nothing_before_the_colon(world, tmp_path, capsys):
    """`--ref-topic :odom,base_link` was taken for /tf without a word."""
    est = write(tmp_path / "est.txt", "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 2 0 0 0 0 0 1\n")
    assert_clean_error(run_cli(capsys, "eval", est, world / "groundtruth.txt", "--ref-topic", ":odom,base_link"),
                       "--ref-topic", "empty topic")
