"""`loss-slam info`: the summary table, --json, the shared dataset options and the config file.

One test runs the real subprocess; the others call the CLI entry point in-process (same code path,
without paying the interpreter start-up each time).
"""

from __future__ import annotations

import json

import pytest

from datasets_helpers import K, run_cli, synthetic
from loss_slam_cli.datasets.write import write_sequence


@pytest.fixture()
def cli(capsys):
    """loss-slam in-process: (exit code, stdout, stderr)."""
    from loss_slam_cli.cli import main

    def run(*args: str) -> tuple[int, str, str]:
        with pytest.raises(SystemExit) as exit_info:
            main(list(args))
        captured = capsys.readouterr()
        return exit_info.value.code, captured.out, captured.err

    return run


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    data = synthetic(n=6, seed=31)
    root = tmp_path_factory.mktemp("info")
    return data, write_sequence(root / "run.bag", data.frames(), "rosbag1", K, groundtruth=data.groundtruth)


def test_json_summary(bag):
    data, path = bag
    r = run_cli("info", str(path), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["format"] == "rosbag1" and summary["frames"] == 6
    assert summary["resolution"] == {"width": 32, "height": 24}
    assert summary["intrinsics"] == {"fx": 30.5, "fy": 31.0, "cx": 16.25, "cy": 12.0}
    assert summary["intrinsics_source"] == "/camera/rgb/camera_info"
    assert summary["start"] == pytest.approx(data.stamps[0], abs=1e-9)
    assert summary["duration_s"] == pytest.approx(data.stamps[-1] - data.stamps[0], abs=1e-9)
    assert summary["rate_hz"] == pytest.approx(5 / (data.stamps[-1] - data.stamps[0]))
    assert summary["groundtruth"]["poses"] == 6 and summary["groundtruth"]["source"] == "/groundtruth"
    assert summary["odometry"]["source"] == "/odom"
    roles = {s["name"]: (s["type"], s["count"], s["role"]) for s in summary["streams"]}
    assert roles["/camera/rgb/image_color"] == ("sensor_msgs/msg/Image", 6, "rgb")
    assert roles["/camera/depth/image"] == ("sensor_msgs/msg/Image", 6, "depth")
    assert roles["/camera/rgb/camera_info"][2] == "camera_info"
    assert summary["sync"] == {"rgb": 6, "depth": 6, "pairs": 6, "tolerance_s": 0.02}


def test_table_and_tum(tmp_path, cli):
    data = synthetic(n=3, seed=32)
    path = write_sequence(tmp_path / "rgbd_dataset_freiburg1_room", data.frames(with_odometry=False), "tum", K)
    (path / "calibration.txt").unlink()
    code, out, err = cli("info", str(path))
    assert code == 0, err
    for text in ("tum (TumSequence)", "frames", "32 x 24", "fx 517.3", "published TUM freiburg1 calibration",
                 "ground truth", "Files", "rgb.txt"):
        assert text in out, text


def test_options_and_config_file(bag, tmp_path, cli):
    _, path = bag
    cfg = tmp_path / "c.toml"
    cfg.write_text('[dataset]\nintrinsics = [100.0, 100.0, 16.0, 12.0]\nrgb_topic = "/nope"\n')
    code, _, err = cli("--config", str(cfg), "info", str(path), "--json")
    assert code == 2 and "--rgb-topic /nope: no such topic" in err  # the config file's topic is used
    code, out, err = cli("--config", str(cfg), "info", str(path), "--json", "--rgb-topic", "/camera/rgb/image_color",
                         "--intrinsics", "200,201,16,12", "--sync-tolerance", "0.001")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["intrinsics"]["fy"] == 201.0  # flags win over the config file
    assert summary["sync"]["tolerance_s"] == 0.001


@pytest.mark.parametrize(
    "args,message",
    [(["--format", "zip"], "--format zip: unknown format"), (["--intrinsics", "1,2,3"], "needs 4 numbers"),
     (["--sync-tolerance", "0"], "must be > 0")],
)
def test_bad_dataset_options(bag, cli, args, message):
    _, path = bag
    code, _, err = cli("info", str(path), *args)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_format_override_reads_a_ros2_mcap_folder_as_plain_mcap(tmp_path, cli):
    data = synthetic(n=2, seed=33)
    path = write_sequence(tmp_path / "b", data.frames(), "rosbag2-mcap", K)
    code, out, err = cli("info", str(path), "--format", "mcap", "--json")
    assert code == 0, err
    assert json.loads(out)["format"] == "mcap"
