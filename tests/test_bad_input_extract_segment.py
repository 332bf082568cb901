"""Bad input corpus: `extract` (dataset, options, weights, the run folder) and `segment` (the feature store,
options, the closed-set external detections file)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
from bad_input_helpers import assert_clean_error, jsonl, planted_pickle, run_cli, sim_dataset, write

FAST = '[extract]\nencoder = "classic"\npreset = "fast"\nevery = 3\n[segment]\npreset = "fast"\n'


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return sim_dataset(tmp_path_factory.mktemp("bad_extract"))


@pytest.fixture(scope="module")
def fast(tmp_path_factory):
    return write(tmp_path_factory.mktemp("cfg") / "fast.toml", FAST)


@pytest.fixture(scope="module")
def features(data, fast, tmp_path_factory):
    """A run folder with a feature store of the dataset (classic encoder, fast preset)."""
    from loss_slam_cli import cli

    run = tmp_path_factory.mktemp("feat") / "run"
    try:
        cli.main(["--config", str(fast), "extract", str(data), "--out", str(run), "--no-progress"])
    except SystemExit as exc:
        assert not exc.code
    return run


def copy_run(features, tmp_path):
    return shutil.copytree(features, tmp_path / "run")


# ---- extract -----------------------------------------------------------------------------------------

EXTRACT_OPTIONS = [
    (["--device", "cuda"], "--device cuda"),
    (["--device", "tpu"], "--device tpu"),
    (["--encoder", "nope"], "nope"),
    (["--every", "-1"], "--every"),
    (["--preset", "turbo"], "turbo"),
    (["--batch-size", "0"], "--batch-size"),
    (["--dtype", "float8"], "float8"),
    (["--intrinsics", "1,2"], "--intrinsics"),
    (["--format", "avi"], "--format"),
]


@pytest.mark.parametrize("args, named", EXTRACT_OPTIONS, ids=[" ".join(a) for a, _ in EXTRACT_OPTIONS])
def test_extract_option(data, fast, tmp_path, capsys, args, named):
    assert_clean_error(run_cli(capsys, "--config", fast, "extract", data, "--out", tmp_path / "run", "--no-progress",
                               *args), named)
    assert not (tmp_path / "run" / "features" / "frame_000000.npz").exists()


def _weights_file(tmp_path, case):
    """(the weights file of `case`, what the error says)."""
    if case == "missing":
        return tmp_path / "none.pth", "no such weights file"
    if case == "folder":
        (tmp_path / "w.pth").mkdir()
        return tmp_path / "w.pth", "is a folder"
    if case == "text":
        return write(tmp_path / "w.pth", "just some text\n"), "text file"
    if case == "truncated":
        path = tmp_path / "cut.pth"
        torch.save({"pos_embed": torch.zeros(1, 5, 8)}, path)
        path.write_bytes(path.read_bytes()[:200])
        return path, "not a PyTorch weights file"
    if case == "planted pickle":
        return planted_pickle(tmp_path / "evil.pth", tmp_path / "PWNED"), "refused"
    path = tmp_path / "plain.pth"
    torch.save({"a": 1, "b": [1, 2]}, path)
    return path, "holds no tensors"


@pytest.mark.parametrize("case", ["missing", "folder", "text", "truncated", "planted pickle", "no tensors"])
def test_extract_weights_file(data, tmp_path, capsys, case):
    path, named = _weights_file(tmp_path, case)
    r = run_cli(capsys, "extract", data, "--encoder", "dino_vits8", "--weights", path, "--out", tmp_path / "run",
                "--no-progress")
    assert_clean_error(r, path.name, named)
    assert not (tmp_path / "PWNED").exists(), "the planted pickle ran"


def test_extract_weights_of_another_model(data, tmp_path, capsys):
    from extract_helpers import save_checkpoint, tiny_vit

    path = save_checkpoint(tiny_vit(), tmp_path / "tiny.pth")
    assert_clean_error(run_cli(capsys, "extract", data, "--encoder", "dino_vits8", "--weights", path,
                               "--out", tmp_path / "run", "--no-progress"), "tiny.pth", "does not fit")


def test_extract_out_is_a_file(data, fast, tmp_path, capsys):
    out = write(tmp_path / "afile", "x")
    assert_clean_error(run_cli(capsys, "--config", fast, "extract", data, "--out", out, "--no-progress"), "afile")


def test_extract_features_is_a_file(data, fast, tmp_path, capsys):
    write(tmp_path / "run" / "features", "x")
    assert_clean_error(run_cli(capsys, "--config", fast, "extract", data, "--out", tmp_path / "run", "--no-progress"),
                       "features")


def test_extract_dataset_missing(fast, tmp_path, capsys):
    assert_clean_error(run_cli(capsys, "--config", fast, "extract", tmp_path / "nowhere", "--out", tmp_path / "run"),
                       "nowhere")


MANIFESTS = {
    "a list": ("[]", "manifest.json"),
    "frames text": (None, "frames"),
    "negative frame": (None, "frames[1]"),
    "dataset text": (None, "dataset"),
    "encoder without name": (None, "encoder.name"),
    "stamps and frames differ": (None, "timestamps"),
    "not JSON": ("{ not json", "manifest.json"),
    "binary": (b"\xff\x00\xfe", "manifest.json"),
}


def _manifest(features, tmp_path, case):
    run = copy_run(features, tmp_path)
    path = run / "features" / "manifest.json"
    content, _ = MANIFESTS[case]
    if content is not None:
        write(path, content)
        return run
    m = json.loads(path.read_text())
    if case == "frames text":
        m["frames"] = "abc"
    elif case == "negative frame":
        m["frames"][1] = -2
    elif case == "dataset text":
        m["dataset"] = "somewhere"
    elif case == "encoder without name":
        m["encoder"] = {"weights_sha256": ""}
    elif case == "stamps and frames differ":
        m["timestamps"] = m["timestamps"][:-1]
    write(path, json.dumps(m))
    return run


@pytest.mark.parametrize("case", list(MANIFESTS))
def test_extract_into_a_run_with_a_broken_manifest(data, fast, features, tmp_path, capsys, case):
    run = _manifest(features, tmp_path, case)
    assert_clean_error(run_cli(capsys, "--config", fast, "extract", data, "--out", run, "--no-progress"),
                       "manifest.json", MANIFESTS[case][1])


@pytest.mark.parametrize("case", list(MANIFESTS))
def test_segment_a_run_with_a_broken_manifest(data, fast, features, tmp_path, capsys, case):
    run = _manifest(features, tmp_path, case)
    assert_clean_error(run_cli(capsys, "--config", fast, "segment", run, data, "--no-progress"),
                       "manifest.json", MANIFESTS[case][1])
    assert not (run / "detections.jsonl").exists()


def test_extract_second_writer_is_refused(data, fast, tmp_path, capsys):
    from loss_slam_cli.run_lock import RunLock

    with RunLock(tmp_path / "run", command="loss-slam extract other"):
        import subprocess
        import sys

        r = subprocess.run([sys.executable, "-m", "loss_slam_cli", "--config", str(fast), "extract", str(data),
                            "--out", str(tmp_path / "run"), "--no-progress"], capture_output=True, text=True)
    assert r.returncode != 0 and "loss-slam extract other" in r.stderr


# ---- segment -----------------------------------------------------------------------------------------


def test_segment_run_missing(tmp_path, capsys):
    assert_clean_error(run_cli(capsys, "segment", tmp_path / "nowhere", "--no-progress"), "nowhere")


def test_segment_run_without_features(tmp_path, capsys):
    (tmp_path / "run").mkdir()
    assert_clean_error(run_cli(capsys, "segment", tmp_path / "run", "--no-progress"), "run", "extract")


def test_segment_run_is_a_file(tmp_path, capsys):
    assert_clean_error(run_cli(capsys, "segment", write(tmp_path / "afile", "x"), "--no-progress"), "afile")


def test_segment_dataset_missing(features, tmp_path, capsys):
    run = copy_run(features, tmp_path)
    assert_clean_error(run_cli(capsys, "segment", run, tmp_path / "nowhere", "--no-progress"), "nowhere")


SEGMENT_OPTIONS = [
    (["--k-max", "0"], "--k-max"),
    (["--seed", "-1"], "--seed"),
    (["--saliency-threshold", "2"], "--saliency-threshold"),
    (["--threads", "-1"], "--threads"),  # 0: the preset's
    (["--grabcut-iterations", "-2"], "--grabcut-iterations"),  # -1: the preset's
    (["--elbow-pick", "middle"], "--elbow-pick"),
    (["--min-area", "-1"], "--min-area"),
    (["--niter", "0"], "--niter"),
    (["--preset", "turbo"], "turbo"),
]


@pytest.mark.parametrize("args, named", SEGMENT_OPTIONS, ids=[" ".join(a) for a, _ in SEGMENT_OPTIONS])
def test_segment_option(features, tmp_path, capsys, args, named):
    run = copy_run(features, tmp_path)
    assert_clean_error(run_cli(capsys, "segment", run, "--no-progress", *args), named)
    assert not (run / "detections.jsonl").exists()


def test_segment_corrupt_feature_file(data, fast, features, tmp_path, capsys):
    run = copy_run(features, tmp_path)
    write(run / "features" / "frame_000003.npz", b"PK\x03\x04 truncated")
    assert_clean_error(run_cli(capsys, "--config", fast, "segment", run, "--no-progress"), "frame_000003.npz")


def test_segment_features_of_another_descriptor_size(data, fast, features, tmp_path, capsys):
    from loss_slam_cli.feature_store import FeatureStore

    run = copy_run(features, tmp_path)
    store = FeatureStore(run)
    f = store.read(3)
    f.descriptors = np.concatenate([f.descriptors, f.descriptors[..., :5]], axis=-1)
    store.write(f)
    assert_clean_error(run_cli(capsys, "--config", fast, "segment", run, "--no-progress"), "frame 3", "descriptors")


def test_segment_run_with_another_dataset(data, fast, features, tmp_path, capsys):
    other = sim_dataset(tmp_path, seed=4, frames=15)
    run = copy_run(features, tmp_path)
    assert_clean_error(run_cli(capsys, "--config", fast, "segment", run, other, "--no-progress"), str(data.name),
                       "made from")


@pytest.mark.parametrize("case", ["folder", "binary"])
def test_segment_ground_truth_mask_list_broken(data, fast, features, tmp_path, capsys, case):
    copy = shutil.copytree(data, tmp_path / "data")
    masks = copy / "masks.txt"
    masks.unlink()
    masks.mkdir() if case == "folder" else masks.write_bytes(b"\x00\xff\xfe garbage")
    run = copy_run(features, tmp_path)
    assert_clean_error(run_cli(capsys, "--config", fast, "segment", run, copy, "--no-progress"), "masks.txt")
    assert not (run / "detections.jsonl").exists()


# ---- segment: the closed-set external detections file ------------------------------------------------

HEADER = {"schema": "loss-slam/external-detections", "version": 1, "num_classes": 3}
BOX = {"class_id": 1, "bbox": [10, 10, 40, 50]}

EXTERNAL = {
    "not JSON": (['{"frame_index": 0, "objects": []}', "not json"], "line 2"),
    "class_id missing": ([{"frame_index": 0, "objects": [{"bbox": [1, 1, 5, 5]}]}], "class_id"),
    "class_id negative": ([{"frame_index": 0, "objects": [{**BOX, "class_id": -1}]}], "class_id"),
    "class_id text": ([{"frame_index": 0, "objects": [{**BOX, "class_id": "cup"}]}], "class_id"),
    "class_id too big": ([HEADER, {"frame_index": 0, "objects": [{**BOX, "class_id": 3}]}], "num_classes"),
    "bbox 3 values": ([{"frame_index": 0, "objects": [{**BOX, "bbox": [1, 2, 3]}]}], "bbox"),
    "bbox inverted": ([{"frame_index": 0, "objects": [{**BOX, "bbox": [40, 10, 10, 50]}]}], "bbox"),
    "mask a number": ([{"frame_index": 0, "objects": [{"class_id": 0, "mask": 5}]}], "mask"),
    "RLE without counts": ([{"frame_index": 0, "objects": [{"class_id": 0, "mask": {"size": [120, 160]}}]}], "counts"),
    "RLE wrong sum": ([{"frame_index": 0, "objects": [{"class_id": 0, "mask": {"size": [120, 160], "counts": [5, 5]}}]}],
                      "RLE"),
    "no mask nor box": ([{"frame_index": 0, "objects": [{"class_id": 0}]}], "mask or a bbox"),
    "objects text": ([{"frame_index": 0, "objects": "none"}], "objects"),
    "frame_index negative": ([{"frame_index": -1, "objects": [BOX]}], "frame_index"),
    "frame_index past the end": ([{"frame_index": 99, "objects": [BOX]}], "frame_index 99"),
    "no frame_index nor timestamp": ([{"objects": [BOX]}], "frame_index or timestamp"),
    "timestamp matches no frame": ([{"timestamp": 5.0, "objects": [BOX]}], "matches no frame"),
    "two records for one frame": ([{"frame_index": 0, "objects": [BOX]}, {"frame_index": 0, "objects": [BOX]}],
                                  "second record"),
    "header schema": ([{**HEADER, "schema": "coco"}, {"frame_index": 0, "objects": [BOX]}], "schema"),
    "header version": ([{**HEADER, "version": 2}, {"frame_index": 0, "objects": [BOX]}], "version"),
    "num_classes text": ([{**HEADER, "num_classes": "three"}, {"frame_index": 0, "objects": [BOX]}], "num_classes"),
    "class_names not a list": ([{**HEADER, "class_names": "a,b,c"}, {"frame_index": 0, "objects": [BOX]}],
                               "class_names"),
    "mask PNG missing": ([{"frame_index": 0, "objects": [{"class_id": 0, "mask": "masks/none.png"}]}], "none.png"),
    "score text": ([{"frame_index": 0, "objects": [{**BOX, "score": "high"}]}], "score"),
}


@pytest.mark.parametrize("case", list(EXTERNAL))
def test_segment_closed_set_file(data, tmp_path, capsys, case):
    lines, named = EXTERNAL[case]
    path = jsonl(tmp_path / "ext.jsonl", *lines)
    run = tmp_path / "run"
    assert_clean_error(run_cli(capsys, "segment", run, data, "--detections", path, "--no-progress"), named)
    assert not (run / "detections_closed_set.jsonl").exists()


def test_segment_closed_set_file_missing(data, tmp_path, capsys):
    assert_clean_error(run_cli(capsys, "segment", tmp_path / "run", data, "--detections", tmp_path / "none.jsonl",
                               "--no-progress"), "none.jsonl")


def test_segment_closed_set_file_is_a_folder(data, tmp_path, capsys):
    (tmp_path / "ext.jsonl").mkdir()
    assert_clean_error(run_cli(capsys, "segment", tmp_path / "run", data, "--detections", tmp_path / "ext.jsonl",
                               "--no-progress"), "ext.jsonl")


def test_segment_second_writer_is_refused(data, fast, features, tmp_path, capsys):
    from loss_slam_cli.run_lock import RunLock

    run = copy_run(features, tmp_path)
    with RunLock(run, command="loss-slam segment other"):
        import subprocess
        import sys

        r = subprocess.run([sys.executable, "-m", "loss_slam_cli", "--config", str(fast), "segment", str(run),
                            "--no-progress"], capture_output=True, text=True)
    assert r.returncode != 0 and "loss-slam segment other" in r.stderr


def _dataset_copy(data, tmp_path, change):
    import cv2

    copy = shutil.copytree(data, tmp_path / "copy")
    for png in sorted((copy / "depth").glob("*.png")):
        change(png, cv2)
    return copy


def test_segment_all_zero_depth_is_said(data, fast, features, tmp_path, capsys):
    def zero(png, cv2):
        cv2.imwrite(str(png), np.zeros_like(cv2.imread(str(png), cv2.IMREAD_UNCHANGED)))

    copy = _dataset_copy(data, tmp_path, zero)
    r = run_cli(capsys, "--config", fast, "segment", copy_run(features, tmp_path), copy, "--no-progress")
    notes = [ln for ln in r.stderr.splitlines() if ln.startswith("loss-slam: note:")]
    assert any("depth" in ln for ln in notes), r.stderr


def test_segment_a_frame_of_another_size(data, fast, features, tmp_path, capsys):
    def grow_one(png, cv2):
        if png.name == sorted(p.name for p in png.parent.glob("*.png"))[3]:
            img = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
            cv2.imwrite(str(png), cv2.resize(img, (img.shape[1] * 2, img.shape[0] * 2), interpolation=cv2.INTER_NEAREST))
            rgb = png.parent.parent / "rgb" / png.name
            if rgb.exists():
                im = cv2.imread(str(rgb))
                cv2.imwrite(str(rgb), cv2.resize(im, (im.shape[1] * 2, im.shape[0] * 2)))

    copy = _dataset_copy(data, tmp_path, grow_one)
    assert_clean_error(run_cli(capsys, "--config", fast, "segment", copy_run(features, tmp_path), copy, "--no-progress"),
                       "frame 3", "320x240")
