"""Bad input corpus: `slam` (its detections file, options, outputs) and `experiment noise-sweep`."""

from __future__ import annotations

import json

import pytest
from bad_input_helpers import PIPELINE, assert_clean_error, jsonl, run_cli, sim_dataset, write


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return sim_dataset(tmp_path_factory.mktemp("bad_slam"))


def records(data):
    lines = (data / "detections_oracle.jsonl").read_text().splitlines()
    return json.loads(lines[0]), [json.loads(ln) for ln in lines[1:]]


def first_object(frames):
    return next(f["objects"][0] for f in frames if f["objects"])


def _header(h, f, **kw):
    h.update(kw)
    return h, f


def _set_object(key, value):
    def change(h, f):
        first_object(f)[key] = value
        return h, f
    return change


def _set_frame(key, value, index=1):
    def change(h, f):
        f[index][key] = value
        return h, f
    return change


def _swap_frames(h, f):
    f[2], f[3] = f[3], f[2]
    return h, f


def _same_stamp(h, f):
    f[3]["timestamp"] = f[2]["timestamp"]
    return h, f


def _short_latent(h, f):
    o = first_object(f)
    o["latent"] = o["latent"][:-1]
    return h, f


def _drop_key(key):
    def change(h, f):
        del first_object(f)[key]
        return h, f
    return change


# case -> (change of (header, frames), what the error names)
DETECTIONS = {
    "schema wrong": (lambda h, f: _header(h, f, schema="other/thing"), "line 1"),
    "version 2": (lambda h, f: _header(h, f, version=2), "version 2"),
    "latent_dim abc": (lambda h, f: _header(h, f, latent_dim="abc"), "latent_dim"),
    "latent_dim 0": (lambda h, f: _header(h, f, latent_dim=0), "latent_dim"),
    "latent_dim other": (lambda h, f: _header(h, f, latent_dim=h["latent_dim"] + 1), "header says"),
    "objects abc": (_set_frame("objects", "abc"), "objects"),
    "frame_index -1": (_set_frame("frame_index", -1), "frame_index"),
    "frame_index float": (_set_frame("frame_index", 1.5), "frame_index"),
    "timestamp text": (_set_frame("timestamp", "noon"), "timestamp"),
    "image_size 3 values": (_set_frame("image_size", [160, 120, 3]), "image_size"),
    "bearing 2 elements": (_set_object("bearing", [0.0, 1.0]), "bearing"),
    "point 4 elements": (_set_object("point", [0.0, 1.0, 2.0, 3.0]), "point"),
    "bbox 3 values": (_set_object("bbox", [1, 2, 3]), "bbox"),
    "area negative": (_set_object("area", -5), "area"),
    "range negative": (_set_object("range", -1.0), "range"),
    "range text": (_set_object("range", "far"), "range"),
    "latent text": (_set_object("latent", "abc"), "latent"),
    "latent short": (_short_latent, "latent of length"),
    "latent NaN": (_set_object("latent", None), "latent"),
    "unknown object key": (_set_object("colour", "red"), "colour"),
    "missing bearing": (_drop_key("bearing"), "bearing"),
    "frames out of order": (_swap_frames, "increasing time order"),
    "repeated stamp": (_same_stamp, "increasing time order"),
}


def _write_detections(path, header, frames, nan_latent=False):
    lines = [json.dumps(header)] + [json.dumps(f) for f in frames]
    if nan_latent:  # json.dumps writes NaN as the token NaN, which Python's reader accepts
        lines = [lines[0]] + [ln.replace('"latent": null', '"latent": [' + ", ".join(["NaN"] * header["latent_dim"]) + "]")
                              for ln in lines[1:]]
    return jsonl(path, *lines)


@pytest.mark.parametrize("case", list(DETECTIONS))
def test_slam_broken_detections(data, tmp_path, capsys, case):
    change, named = DETECTIONS[case]
    header, frames = change(*records(data))
    path = _write_detections(tmp_path / "bad.jsonl", header, frames, nan_latent=case == "latent NaN")
    line = assert_clean_error(run_cli(capsys, "slam", data, "--detections", path, "--run", tmp_path / "run",
                                      "--no-progress"), "bad.jsonl", named)
    assert case != "latent NaN" or "finite" in line
    assert not (tmp_path / "run" / "trajectory.tum").exists()


@pytest.mark.parametrize("content, named", [
    ("", "empty"),
    ("not json\n", "line 1"),
    (b"\x00\xff\x01", "not a text file"),
    ('{"schema": "loss-slam/detections", "version": 1, "latent_dim": 4}\n{"frame_index": 0,', "line 2"),
    ("[]\n", "line 1"),
])
def test_slam_detections_not_a_detections_file(data, tmp_path, capsys, content, named):
    path = write(tmp_path / "bad.jsonl", content)
    assert_clean_error(run_cli(capsys, "slam", data, "--detections", path, "--run", tmp_path / "run", "--no-progress"),
                       "bad.jsonl", named)


def test_slam_detections_is_a_folder(data, tmp_path, capsys):
    (tmp_path / "d.jsonl").mkdir()
    assert_clean_error(run_cli(capsys, "slam", data, "--detections", tmp_path / "d.jsonl", "--run", tmp_path / "run"),
                       "d.jsonl")


def test_slam_detections_missing(data, tmp_path, capsys):
    assert_clean_error(run_cli(capsys, "slam", data, "--detections", tmp_path / "none.jsonl", "--run", tmp_path / "run"),
                       "none.jsonl")


SLAM_OPTIONS = [
    (["--backend", "xyz"], "--backend"),
    (["--alpha", "2"], "--alpha"),
    (["--beta", "1.5"], "beta"),
    (["--beta", "0"], "beta"),
    (["--seed", "-1"], "--seed"),
    (["--search-radius", "0"], "--search-radius"),
    (["--pixel-sigma", "-1"], "--pixel-sigma"),
    (["--range-sigma", "0"], "--range-sigma"),
    (["--focal-length", "-1"], "--focal-length"),
    (["--odometry", "noisy-gt:x"], "noisy-gt"),
    (["--odometry", "noisy-gt:-2"], "noisy-gt"),
    (["--intrinsics", "1,2,3"], "--intrinsics"),
    (["--sync-tolerance", "-1"], "--sync-tolerance"),
]


@pytest.mark.parametrize("args, named", SLAM_OPTIONS, ids=[" ".join(a) for a, _ in SLAM_OPTIONS])
def test_slam_option(data, tmp_path, capsys, args, named):
    assert_clean_error(run_cli(capsys, "slam", data, "--detections", "oracle", "--run", tmp_path / "run",
                               "--no-progress", *args), named)


@pytest.mark.parametrize("make, named", [
    (lambda p: p / "none.tum", "none.tum"),
    (lambda p: (p / "odo.tum").mkdir() or p / "odo.tum", "odo.tum"),
    (lambda p: write(p / "odo.tum", "1 2 3\n"), "odo.tum"),
    (lambda p: write(p / "odo.tum", "1700000000.0 0 0 0 0 0 0 1\n1699999999.0 0 0 0 0 0 0 1\n"), "odo.tum"),
])
def test_slam_odometry_file(data, tmp_path, capsys, make, named):
    assert_clean_error(run_cli(capsys, "slam", data, "--detections", "oracle", "--odometry", make(tmp_path),
                               "--run", tmp_path / "run", "--no-progress"), named)


def test_slam_run_is_a_file(data, tmp_path, capsys):
    run = write(tmp_path / "afile", "x")
    assert_clean_error(run_cli(capsys, "slam", data, "--detections", "oracle", "--run", run, "--no-progress"), "afile")


def test_slam_run_inside_a_file(data, tmp_path, capsys):
    write(tmp_path / "afile", "x")
    assert_clean_error(run_cli(capsys, "slam", data, "--detections", "oracle", "--run", tmp_path / "afile" / "run",
                               "--no-progress"), "afile")


def test_slam_dataset_missing(tmp_path, capsys):
    assert_clean_error(run_cli(capsys, "slam", tmp_path / "nowhere", "--detections", "oracle", "--run", tmp_path / "r"),
                       "nowhere")


def test_slam_oracle_without_oracle_file(data, tmp_path, capsys):
    import shutil

    copy = shutil.copytree(data, tmp_path / "copy", ignore=shutil.ignore_patterns("detections_oracle.jsonl"))
    assert_clean_error(run_cli(capsys, "slam", copy, "--detections", "oracle", "--run", tmp_path / "r"),
                       "detections_oracle.jsonl")


# ---- what needs the pipeline (issue 10) --------------------------------------------------------------


def test_slam_too_few_keyframes_leaves_a_consistent_run(data, tmp_path, capsys):
    header, frames = records(data)
    run = tmp_path / "run"
    assert run_cli(capsys, "slam", data, "--detections", "oracle", "--run", run, "--no-progress").code == 0
    before = (run / "report.json").read_text()
    path = _write_detections(tmp_path / "two.jsonl", header, frames[:2])
    assert_clean_error(run_cli(capsys, "slam", data, "--detections", path, "--run", run, "--no-progress",
                               "--odometry", "noisy-gt:1"), "keyframes")
    # all outputs of the failed run or none: the old report must not stand beside new trajectories
    report = json.loads((run / "report.json").read_text())
    assert (run / "report.json").read_text() == before and report.get("complete") is True


def test_slam_report_says_complete(data, tmp_path, capsys):
    run = tmp_path / "run"
    assert run_cli(capsys, "slam", data, "--detections", "oracle", "--run", run, "--no-progress").code == 0
    report = json.loads((run / "report.json").read_text())
    assert report["complete"] is True and report["units"]
    assert json.loads((run / "landmarks.json").read_text())["units"]["position"] == "m"


def test_slam_principal_point_outside_the_image(data, tmp_path, capsys):
    fast = write(tmp_path / "fast.toml", '[extract]\nencoder = "classic"\npreset = "fast"\nevery = 4\n[segment]\npreset = "fast"\n')
    assert_clean_error(run_cli(capsys, "--config", fast, "slam", data, "--intrinsics", "262.5,262.5,900,700",
                               "--run", tmp_path / "run", "--no-progress"), "principal point")


def test_slam_second_writer_is_refused(data, tmp_path, capsys):
    from loss_slam_cli.run_lock import RunLock

    run = tmp_path / "run"
    with RunLock(run, command="loss-slam slam elsewhere"):
        import subprocess
        import sys

        r = subprocess.run([sys.executable, "-m", "loss_slam_cli", "slam", str(data), "--detections", "oracle",
                            "--run", str(run), "--no-progress"], capture_output=True, text=True)
    assert r.returncode != 0 and "in use by another loss-slam run" in r.stderr and "loss-slam slam elsewhere" in r.stderr


# ---- experiment --------------------------------------------------------------------------------------


EXPERIMENT = [
    (["--multipliers", "a,b"], "--multipliers"),
    (["--multipliers", "-1"], "--multipliers"),
    (["--seeds", "0"], "--seeds"),
    (["--variants", "nope"], "nope"),
    (["--geometric-backend", "xyz"], "xyz"),
    (["--detections", "none.jsonl"], "none.jsonl"),
]


@pytest.mark.parametrize("args, named", EXPERIMENT, ids=[" ".join(a) for a, _ in EXPERIMENT])
def test_experiment_option(data, tmp_path, capsys, args, named):
    args = [str(tmp_path / a) if a.endswith(".jsonl") else a for a in args]
    if "--detections" not in args:  # the front end is not what is tested (and takes minutes)
        args = [*args, "--detections", "oracle"]
    assert_clean_error(run_cli(capsys, "experiment", "noise-sweep", data, "--out", tmp_path / "out", "--no-progress",
                               *args), named)


def test_experiment_dataset_missing(tmp_path, capsys):
    assert_clean_error(run_cli(capsys, "experiment", "noise-sweep", tmp_path / "nowhere", "--out", tmp_path / "o"),
                       "nowhere")


def test_experiment_without_ground_truth(data, tmp_path, capsys):
    import shutil

    copy = shutil.copytree(data, tmp_path / "copy", ignore=shutil.ignore_patterns("groundtruth.txt"))
    assert_clean_error(run_cli(capsys, "experiment", "noise-sweep", copy, "--out", tmp_path / "o", "--no-progress"),
                       "ground truth")


def test_experiment_out_is_a_file(data, tmp_path, capsys):
    out = write(tmp_path / "afile", "x")
    assert_clean_error(run_cli(capsys, "experiment", "noise-sweep", data, "--out", out, "--no-progress",
                               "--multipliers", "1", "--seeds", "1"), "afile")
