"""Bad input corpus: `train-encoder` (data, output, --init weights, resume checkpoints, options)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from bad_input_helpers import assert_clean_error, planted_pickle, run_cli, write

TINY = ["--steps", "2", "--batch-size", "2", "--embed-dim", "16", "--depth", "1", "--heads", "2", "--patch", "8",
        "--global-size", "16", "--local-size", "8", "--local-crops", "1", "--out-dim", "16", "--quiet"]


@pytest.fixture
def images(tmp_path):
    folder = tmp_path / "images"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(3):
        cv2.imwrite(str(folder / f"{i}.png"), rng.integers(0, 255, (40, 48, 3), dtype=np.uint8))
    return folder


def train(capsys, images, tmp_path, *args):
    return run_cli(capsys, "train-encoder", images, "--out", tmp_path / "out" / "vit.pth", *TINY, *args)


def test_the_tiny_recipe_trains(capsys, images, tmp_path):
    """The corpus' baseline: with nothing wrong the same command succeeds (so each case fails for its reason)."""
    r = train(capsys, images, tmp_path)
    assert r.code == 0, r.stderr
    assert (tmp_path / "out" / "vit.pth").is_file() and (tmp_path / "out" / "vit.pth.ckpt").is_file()


OPTIONS = [
    (["--seed", "-1"], "--seed"),
    (["--steps", "0"], "--steps"),
    (["--batch-size", "1"], "batch"),
    (["--threads", "-1"], "--threads"),
    (["--heads", "0"], "--heads"),
    (["--patch", "0"], "--patch"),
    (["--heads", "3"], "num_heads"),
    (["--lr", "0"], "--lr"),
    (["--local-crops", "-1"], "--local-crops"),
    (["--teacher-temp", "0"], "--teacher-temp"),
]


@pytest.mark.parametrize("args, named", OPTIONS, ids=[" ".join(a) for a, _ in OPTIONS])
def test_train_option(capsys, images, tmp_path, args, named):
    assert_clean_error(train(capsys, images, tmp_path, *args), named)
    assert not (tmp_path / "out" / "vit.pth").exists()


def test_data_missing(capsys, tmp_path):
    assert_clean_error(run_cli(capsys, "train-encoder", tmp_path / "nowhere", "--out", tmp_path / "v.pth", *TINY),
                       "nowhere")


def test_data_folder_without_images(capsys, tmp_path):
    (tmp_path / "empty").mkdir()
    assert_clean_error(run_cli(capsys, "train-encoder", tmp_path / "empty", "--out", tmp_path / "v.pth", *TINY), "empty")


def test_out_is_a_folder(capsys, images, tmp_path):
    (tmp_path / "v.pth").mkdir()
    assert_clean_error(run_cli(capsys, "train-encoder", images, "--out", tmp_path / "v.pth", *TINY), "v.pth")


def test_out_inside_a_file(capsys, images, tmp_path):
    write(tmp_path / "afile", "x")
    assert_clean_error(run_cli(capsys, "train-encoder", images, "--out", tmp_path / "afile" / "v.pth", *TINY), "afile")


def _init_file(tmp_path, case):
    if case == "missing":
        return tmp_path / "none.pth", "no such weights file"
    if case == "folder":
        (tmp_path / "w.pth").mkdir()
        return tmp_path / "w.pth", "is a folder"
    if case == "text":
        return write(tmp_path / "w.pth", "these are not weights\n"), "text file"
    if case == "planted pickle":
        return planted_pickle(tmp_path / "evil.pth", tmp_path / "PWNED"), "refused"
    if case == "not a ViT":
        path = tmp_path / "other.pth"
        torch.save({"conv.weight": torch.zeros(4, 3, 3, 3), "fc.bias": torch.zeros(4)}, path)
        return path, "not the weights of a ViT"
    path = tmp_path / "cut.pth"
    torch.save({"pos_embed": torch.zeros(1, 5, 8)}, path)
    path.write_bytes(path.read_bytes()[:150])
    return path, "not a PyTorch weights file"


@pytest.mark.parametrize("case", ["missing", "folder", "text", "planted pickle", "not a ViT", "truncated"])
def test_init_weights(capsys, images, tmp_path, case):
    path, named = _init_file(tmp_path, case)
    assert_clean_error(train(capsys, images, tmp_path, "--init", path), path.name, named)
    assert not (tmp_path / "PWNED").exists(), "the planted pickle ran"


def _checkpoint(tmp_path, case, images, capsys):
    ckpt = tmp_path / "resume.ckpt"
    if case == "planted pickle":
        return planted_pickle(ckpt, tmp_path / "PWNED", wrap="student"), "refused"
    if case == "text":
        return write(ckpt, "step = 40\n"), "text file"
    if case == "folder":
        ckpt.mkdir()
        return ckpt, "is a folder"
    if case == "a weights file":
        torch.save({"pos_embed": torch.zeros(1, 5, 16)}, ckpt)
        return ckpt, "not a train-encoder checkpoint"
    if case == "entries missing":
        torch.save({"format": "loss-slam/dino-train-checkpoint", "version": 1, "config": {}, "step": 3}, ckpt)
        return ckpt, "data_fingerprint"
    # a real checkpoint whose tensors were damaged: the right keys, the wrong shapes
    assert train(capsys, images, tmp_path / "first").code == 0
    state = torch.load(tmp_path / "first" / "out" / "vit.pth.ckpt", weights_only=True)
    state["student"] = {k: torch.zeros(1) for k in state["student"]}
    torch.save(state, ckpt)
    return ckpt, "damaged train-encoder checkpoint"


@pytest.mark.parametrize("case", ["planted pickle", "text", "folder", "a weights file", "entries missing", "damaged"])
def test_resume_checkpoint(capsys, images, tmp_path, case):
    ckpt, named = _checkpoint(tmp_path, case, images, capsys)
    assert_clean_error(train(capsys, images, tmp_path, "--checkpoint", ckpt), ckpt.name, named)
    assert not (tmp_path / "PWNED").exists(), "the planted pickle ran"
    assert not (tmp_path / "out" / "vit.pth").exists()


def test_the_automatic_checkpoint_is_loaded_safely(capsys, images, tmp_path):
    """OUT.ckpt is resumed without being asked for: a planted one must be refused all the same."""
    (tmp_path / "out").mkdir()
    planted_pickle(tmp_path / "out" / "vit.pth.ckpt", tmp_path / "PWNED", wrap="student")
    assert_clean_error(train(capsys, images, tmp_path), "vit.pth.ckpt", "refused")
    assert not (tmp_path / "PWNED").exists()
