"""Bad input corpus: `sim` options and outputs, `info` on broken datasets, `eval` on broken trajectories."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from bad_input_helpers import assert_clean_error, run_cli, sim_dataset, write


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return sim_dataset(tmp_path_factory.mktemp("bad_sim_info_eval"))


SIM_OPTIONS = [
    (["--seed", "-1"], "--seed"),
    (["--frames", "0"], "--frames"),
    (["--frames", "1"], "frames"),
    (["--loops", "0"], "--loops"),
    (["--width", "4"], "--width"),
    (["--height", "0"], "--height"),
    (["--objects", "-1"], "--objects"),
    (["--objects", "70"], "objects"),
    (["--format", "avi"], "--format"),
    (["--odom-noise", "-1"], "--odom-noise"),
    (["--image-noise", "-2"], "--image-noise"),
    (["--max-range", "0"], "--max-range"),
    (["--camera-height", "0"], "--camera-height"),
]


@pytest.mark.parametrize("args, named", SIM_OPTIONS, ids=[" ".join(a) for a, _ in SIM_OPTIONS])
def test_sim_option(tmp_path, capsys, args, named):
    assert_clean_error(run_cli(capsys, "sim", tmp_path / "w", "--frames", "4", "--width", "32", "--height", "24", *args), named)
    assert not (tmp_path / "w" / "objects.json").exists()


def test_sim_out_is_a_file(tmp_path, capsys):
    out = write(tmp_path / "afile", "x")
    assert_clean_error(run_cli(capsys, "sim", out, "--frames", "4", "--width", "32", "--height", "24"), "afile")


def test_sim_out_inside_a_file(tmp_path, capsys):
    write(tmp_path / "afile", "x")
    assert_clean_error(run_cli(capsys, "sim", tmp_path / "afile" / "w", "--frames", "4", "--width", "32", "--height", "24"),
                       "afile")


def test_sim_out_not_empty(tmp_path, capsys):
    write(tmp_path / "w" / "keep.txt", "x")
    assert_clean_error(run_cli(capsys, "sim", tmp_path / "w", "--frames", "4", "--width", "32", "--height", "24"), "w")


# ---- info --------------------------------------------------------------------------------------------


def _copy(data, tmp_path):
    return shutil.copytree(data, tmp_path / "copy")


def _break_rgb_list(d):
    write(d / "rgb.txt", "# rgb\n1700000000.0\n")
    return d / "rgb.txt"


def _rgb_list_not_numbers(d):
    write(d / "rgb.txt", "# rgb\nabc rgb/x.png\n")
    return d / "rgb.txt"


def _calibration_3_numbers(d):
    write(d / "calibration.txt", "262.5 262.5 159.5\n")
    return d / "calibration.txt"


def _calibration_text(d):
    write(d / "calibration.txt", "fx fy cx cy\n")
    return d / "calibration.txt"


def _calibration_negative_focal(d):
    write(d / "calibration.txt", "-262.5 262.5 159.5 119.5\n")
    return d / "calibration.txt"


def _groundtruth_7_columns(d):
    lines = (d / "groundtruth.txt").read_text().splitlines()
    lines[2] = " ".join(lines[2].split()[:7])
    write(d / "groundtruth.txt", "\n".join(lines) + "\n")
    return d / "groundtruth.txt"


def _groundtruth_nan(d):
    lines = (d / "groundtruth.txt").read_text().splitlines()
    parts = lines[2].split()
    parts[1] = "nan"
    lines[2] = " ".join(parts)
    write(d / "groundtruth.txt", "\n".join(lines) + "\n")
    return d / "groundtruth.txt"


def _odometry_binary(d):
    write(d / "odometry.txt", b"\x00\xff\xfe garbage")
    return d / "odometry.txt"


def _depth_list_missing(d):
    (d / "depth.txt").unlink()
    return d


def _folder_in_place_of(name):
    def make(d):
        (d / name).unlink(missing_ok=True)
        (d / name).mkdir()
        return d / name
    make.__name__ = f"_{name.replace('.', '_')}_is_a_folder"
    return make


def _groundtruth_is_a_broken_link(d):
    (d / "groundtruth.txt").unlink()
    (d / "groundtruth.txt").symlink_to(d / "elsewhere.txt")
    return d / "groundtruth.txt"


BROKEN_TUM = {f.__name__.strip("_"): f for f in (
    _break_rgb_list, _rgb_list_not_numbers, _calibration_3_numbers, _calibration_text, _calibration_negative_focal,
    _groundtruth_7_columns, _groundtruth_nan, _odometry_binary, _depth_list_missing, _groundtruth_is_a_broken_link,
    *(_folder_in_place_of(name) for name in ("groundtruth.txt", "odometry.txt", "calibration.txt", "depth.txt",
                                             "rgb.txt")))}


@pytest.mark.parametrize("case", BROKEN_TUM)
def test_info_on_a_broken_tum_folder(data, tmp_path, capsys, case):
    named = BROKEN_TUM[case](_copy(data, tmp_path))
    assert_clean_error(run_cli(capsys, "info", tmp_path / "copy"), named.name)


@pytest.mark.parametrize("make, named", [
    (lambda p: p / "missing", "missing"),
    (lambda p: (p / "empty").mkdir() or p / "empty", "empty"),
    (lambda p: write(p / "notes.txt", "hello"), "notes.txt"),
    (lambda p: write(p / "fake.bag", b"not a bag at all"), "fake.bag"),
    (lambda p: write(p / "fake.mcap", b"\x89MCAP0\r\n garbage"), "fake.mcap"),
])
def test_info_on_something_that_is_no_dataset(tmp_path, capsys, make, named):
    assert_clean_error(run_cli(capsys, "info", make(tmp_path)), named)


@pytest.mark.parametrize("args, named", [
    (["--format", "avi"], "--format"),
    (["--intrinsics", "500,500,320"], "--intrinsics"),
    (["--intrinsics", "a,b,c,d"], "--intrinsics"),
    (["--intrinsics", "-500,500,80,60"], "--intrinsics"),
    (["--intrinsics", "nan,500,80,60"], "--intrinsics"),
    (["--sync-tolerance", "0"], "--sync-tolerance"),
    (["--format", "rosbag1"], "cannot open the bag"),
])
def test_info_dataset_options(data, capsys, args, named):
    assert_clean_error(run_cli(capsys, "info", data, *args), named)


# ---- eval --------------------------------------------------------------------------------------------


def _tum(path, n=20, unsorted=False, nan=False, cols=8):
    t = 1700000000.0 + 0.2 * np.arange(n)
    if unsorted:
        t[[3, 4]] = t[[4, 3]]
    rows = [f"{ti:.6f} {0.1 * i:.6f} 0 0 0 0 0 1" for i, ti in enumerate(t)]
    if nan:
        rows[5] = rows[5].replace(" 0 0 0 0 1", " nan 0 0 0 1")
    if cols != 8:
        rows[6] = " ".join(rows[6].split()[:cols])
    return write(path, "\n".join(rows) + "\n")


EVAL_FILES = {
    "missing": lambda p: p / "none.tum",
    "folder": lambda p: (p / "d.tum").mkdir() or p / "d.tum",
    "binary": lambda p: write(p / "b.tum", b"\x00\x01\x02\xff"),
    "empty": lambda p: write(p / "e.tum", ""),
    "7 columns": lambda p: _tum(p / "c.tum", cols=7),
    "NaN": lambda p: _tum(p / "n.tum", nan=True),
    "unsorted": lambda p: _tum(p / "u.tum", unsorted=True),
    "text": lambda p: write(p / "t.tum", "time x y z\nnot numbers here at all\n"),
    "comma separated": lambda p: write(p / "k.tum", "1.0,0,0,0,0,0,0,1\n2.0,0,0,0,0,0,0,1\n"),
}


@pytest.mark.parametrize("case", list(EVAL_FILES))
def test_eval_broken_estimate(tmp_path, capsys, case):
    est = EVAL_FILES[case](tmp_path)
    gt = _tum(tmp_path / "gt.tum")
    assert_clean_error(run_cli(capsys, "eval", est, gt), est.name)


@pytest.mark.parametrize("case", ["missing", "folder", "NaN", "unsorted", "7 columns"])
def test_eval_broken_reference(tmp_path, capsys, case):
    gt = EVAL_FILES[case](tmp_path)
    est = _tum(tmp_path / "est.tum")
    assert_clean_error(run_cli(capsys, "eval", est, gt), gt.name)


@pytest.mark.parametrize("args, named", [
    (["--delta", "0", "--rpe"], "--delta"),
    (["--delta-unit", "q", "--rpe"], "delta unit 'q'"),
    (["--pose-relation", "xyz"], "xyz"),
    (["--t-max-diff", "-1"], "--t-max-diff"),
    (["--t-offset", "100"], "t_offset 100"),
])
def test_eval_options(tmp_path, capsys, args, named):
    est, gt = _tum(tmp_path / "est.tum"), _tum(tmp_path / "gt.tum")
    assert_clean_error(run_cli(capsys, "eval", est, gt, *args), named)


def test_eval_json_is_a_folder(tmp_path, capsys):
    est, gt = _tum(tmp_path / "est.tum"), _tum(tmp_path / "gt.tum")
    (tmp_path / "out.json").mkdir()
    assert_clean_error(run_cli(capsys, "eval", est, gt, "--json", tmp_path / "out.json"), "out.json")


def test_eval_json_inside_a_file(tmp_path, capsys):
    est, gt = _tum(tmp_path / "est.tum"), _tum(tmp_path / "gt.tum")
    write(tmp_path / "afile", "x")
    assert_clean_error(run_cli(capsys, "eval", est, gt, "--json", tmp_path / "afile" / "out.json"), "afile")


def test_eval_plot_inside_a_file(tmp_path, capsys):
    est, gt = _tum(tmp_path / "est.tum"), _tum(tmp_path / "gt.tum")
    write(tmp_path / "afile", "x")
    assert_clean_error(run_cli(capsys, "eval", est, gt, "--plot", tmp_path / "afile" / "p.png"), "afile")


def test_eval_needs_two_files(tmp_path, capsys):
    assert_clean_error(run_cli(capsys, "eval", _tum(tmp_path / "est.tum")), "ground truth")
