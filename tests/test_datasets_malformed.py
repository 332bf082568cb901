"""Malformed inputs through the CLI: one stderr line naming the file and the problem, exit != 0, no traceback.

The cases are built once. The malformed inputs of the issue run as real `loss-slam info` subprocesses,
concurrently (each pays the interpreter start-up); the extra cases call the same entry point in-process.
"""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys
from pathlib import Path

import pytest

from datasets_helpers import K, synthetic
from loss_slam_cli.datasets import ros_messages as rm
from loss_slam_cli.datasets.write import message_writer, write_sequence


def _truncate(path: Path, keep: float = 0.5) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    return path


def _build_cases(root: Path) -> dict[str, tuple[Path, list[str], str]]:
    """case -> (the path the error must name, info arguments, expected problem text)."""
    data = synthetic(n=3, seed=21)
    cases: dict[str, tuple[Path, list[str], str]] = {}

    bag = _truncate(write_sequence(root / "truncated.bag", data.frames(), "rosbag1", K))
    cases["truncated bag"] = (bag, [str(bag)], "cannot open the bag")

    mcap = _truncate(write_sequence(root / "truncated.mcap", data.frames(), "mcap", K))
    cases["truncated mcap"] = (mcap, [str(mcap)], "truncated or corrupt MCAP")

    ros2 = write_sequence(root / "truncated_ros2", data.frames(), "rosbag2", K)
    db3 = next(ros2.glob("*.db3"))
    _truncate(db3, 0.3)
    cases["truncated ros2 bag"] = (ros2, [str(ros2)], "truncated_ros2")

    tum7 = write_sequence(root / "tum_7_columns", data.frames(), "tum", K, groundtruth=data.groundtruth)
    gt = tum7 / "groundtruth.txt"
    lines = gt.read_text().splitlines()
    lines[3] = " ".join(lines[3].split()[:7])
    gt.write_text("\n".join(lines) + "\n")
    cases["TUM line with 7 columns"] = (gt, [str(tum7)], "line 4: expected 8 space-separated columns")

    tum_nan = write_sequence(root / "tum_nan", data.frames(), "tum", K, groundtruth=data.groundtruth)
    gt = tum_nan / "groundtruth.txt"
    lines = gt.read_text().splitlines()
    fields = lines[2].split()
    fields[2] = "nan"
    lines[2] = " ".join(fields)
    gt.write_text("\n".join(lines) + "\n")
    cases["NaN in a trajectory file"] = (gt, [str(tum_nan)], "NaN")

    unsorted = write_sequence(root / "tum_unsorted", data.frames(), "tum", K)
    rgb_txt = unsorted / "rgb.txt"
    lines = rgb_txt.read_text().splitlines()
    lines[2], lines[3] = lines[3], lines[2]
    rgb_txt.write_text("\n".join(lines) + "\n")
    cases["unsorted stamps"] = (rgb_txt, [str(unsorted)], "not sorted")

    wrong = root / "depth_8UC3.bag"
    with message_writer(wrong, "rosbag1") as add:
        for i, t in enumerate(data.stamps):
            add("/camera/rgb/camera_info", rm.CAMERA_INFO, rm.camera_info_fields(t, "c", K, 32, 24), t)
            add("/camera/rgb/image_color", rm.IMAGE, rm.image_fields(t, "c", data.rgb[i], "rgb8"), t)
            fake = rm.image_fields(t, "c", data.rgb[i], "rgb8") | {"encoding": "8UC3"}
            add("/camera/depth/image", rm.IMAGE, fake, t)
    cases["depth of the wrong encoding"] = (wrong, [str(wrong)], "/camera/depth/image: depth encoding '8UC3' is not supported")

    good = write_sequence(root / "good.mcap", data.frames(), "mcap", K)
    cases["missing topic"] = (good, [str(good), "--rgb-topic", "/no/such/topic"], "--rgb-topic /no/such/topic: no such topic")

    empty = root / "empty_folder"
    empty.mkdir()
    cases["empty folder"] = (empty, [str(empty)], "empty folder")

    ambiguous = root / "two_cameras.bag"
    with message_writer(ambiguous, "rosbag1") as add:
        for i, t in enumerate(data.stamps):
            for cam in ("/left", "/right"):
                add(f"{cam}/rgb/image_raw", rm.IMAGE, rm.image_fields(t, "c", data.rgb[i], "rgb8"), t)
                add(f"{cam}/depth/image_raw", rm.IMAGE, rm.depth_image_fields(t, "c", data.depth[i], "32FC1"), t)
    cases["ambiguous bag"] = (
        ambiguous, [str(ambiguous)], "choose one: --rgb-topic /left/rgb/image_raw  --rgb-topic /right/rgb/image_raw"
    )

    no_k = root / "no_camera_info.mcap"
    with message_writer(no_k, "mcap") as add:
        for i, t in enumerate(data.stamps):
            add("/rgb", rm.IMAGE, rm.image_fields(t, "c", data.rgb[i], "rgb8"), t)
            add("/depth", rm.IMAGE, rm.depth_image_fields(t, "c", data.depth[i], "16UC1"), t)
    cases["no intrinsics"] = (no_k, [str(no_k)], "pass --intrinsics fx,fy,cx,cy")

    odom_only = root / "odometry_only.mcap"
    with message_writer(odom_only, "mcap") as add:
        for t, T in zip(data.stamps, data.poses):
            add("/odom", rm.ODOMETRY, rm.odometry_fields(t, "odom", "base_link", T), t)
    cases["no images"] = (odom_only, [str(odom_only)], "no image topics")

    missing = root / "does_not_exist.bag"
    cases["missing path"] = (missing, [str(missing)], "no such file or folder")
    return cases


SUBPROCESS_CASES = [
    "truncated bag", "truncated mcap", "TUM line with 7 columns", "NaN in a trajectory file", "unsorted stamps",
    "depth of the wrong encoding", "missing topic", "empty folder", "ambiguous bag",
]
IN_PROCESS_CASES = ["truncated ros2 bag", "no intrinsics", "no images", "missing path"]
CASES = SUBPROCESS_CASES + IN_PROCESS_CASES


def _in_process(args: list[str]) -> tuple[int, str, str]:
    from loss_slam_cli.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(["info", *args])
            code = 0
        except SystemExit as exc:
            code = exc.code
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    cases = _build_cases(tmp_path_factory.mktemp("malformed"))
    assert set(cases) == set(CASES)
    procs = {
        name: subprocess.Popen(
            [sys.executable, "-m", "loss_slam_cli", "info", *cases[name][1]],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        for name in SUBPROCESS_CASES
    }
    out = {name: (cases[name], *_in_process(cases[name][1])) for name in IN_PROCESS_CASES}
    for name, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=120)
        out[name] = (cases[name], proc.returncode, stdout, stderr)
    return out


@pytest.mark.parametrize("case", CASES)
def test_one_line_error_naming_file_and_problem(results, case):
    (path, _, problem), returncode, stdout, stderr = results[case]
    assert returncode != 0
    assert "Traceback" not in stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert str(path) in lines[0]
    assert problem in lines[0]
    assert stdout == ""


def test_ambiguity_is_a_usage_error(results):
    assert results["ambiguous bag"][1] == 2
    assert results["missing topic"][1] == 2
    assert results["truncated bag"][1] == 1
