"""Weight resolution and checking: explicit file, hub cache, download (file:// URL), DINO checkpoint layouts."""

from __future__ import annotations

import argparse
import shutil

import pytest
import torch

from extract_helpers import save_checkpoint, tiny_vit, vits8_file  # noqa: F401 (a fixture)
from loss_slam_cli.config import ExtractConfig
from loss_slam_cli.encoder import official, weights
from loss_slam_cli.encoder.registry import build_encoder
from loss_slam_cli.encoder.weights import MissingWeightsError, read_checkpoint, resolve_official
from loss_slam_cli.errors import InputError


@pytest.fixture
def torch_home(tmp_path, monkeypatch):
    home = tmp_path / "torch_home"
    monkeypatch.setenv("TORCH_HOME", str(home))
    return home


def test_official_urls():
    assert weights.OFFICIAL_MODELS["dino_vits8"].url == (
        "https://dl.fbaipublicfiles.com/dino/dino_deitsmall8_pretrain/dino_deitsmall8_pretrain.pth"
    )
    assert weights.OFFICIAL_MODELS["dino_vitb16"].url.endswith("dino_vitbase16_pretrain/dino_vitbase16_pretrain.pth")


def test_vits8_checkpoint_loads_into_dino_vits8(vits8_file):
    path = vits8_file
    encoder = build_encoder(ExtractConfig(weights=str(path), dtype="float32"))
    expected = torch.load(path, weights_only=True)
    got = encoder.model.state_dict()
    assert all(torch.equal(got[k], v) for k, v in expected.items())
    d = encoder.describe()
    assert d["name"] == "dino_vits8" and d["weights_sha256"] == weights.sha256_file(path)
    assert (d["load_size"], d["stride"], d["layer"], d["facet"]) == (350, 4, 11, "key")
    assert d["saliency"]["heads"] == [0, 2, 4, 5] and d["saliency"]["scale"] == 0.5 and d["saliency"]["stride"] == 8


def test_full_dino_checkpoint_prefers_the_teacher_backbone(tmp_path):
    teacher, student = tiny_vit(0).state_dict(), tiny_vit(1).state_dict()
    full = {
        "student": {f"module.backbone.{k}": v for k, v in student.items()} | {"module.head.last_layer.weight": torch.ones(3)},
        "teacher": {f"backbone.{k}": v for k, v in teacher.items()} | {"head.mlp.0.weight": torch.ones(3)},
        "epoch": 100,
        "args": argparse.Namespace(arch="vit_small", patch_size=8),
    }
    path = tmp_path / "full.pth"
    torch.save(full, path)
    state = read_checkpoint(path).state_dict
    assert set(state) == set(teacher) and all(torch.equal(state[k], teacher[k]) for k in teacher)
    torch.save({"student": full["student"]}, path)
    state = read_checkpoint(path).state_dict
    assert all(torch.equal(state[k], student[k]) for k in student)


def test_wrong_files_are_one_line_errors_naming_what_is_off(tmp_path, vits8_file):
    state = torch.load(vits8_file, weights_only=True)
    del state["blocks.3.mlp.fc2.bias"]
    state["norm.weight"] = torch.ones(10)
    path = tmp_path / "broken.pth"
    torch.save(state, path)
    with pytest.raises(InputError) as err:
        build_encoder(ExtractConfig(weights=str(path)))
    message = str(err.value)
    assert "\n" not in message and str(path) in message
    assert "missing blocks.3.mlp.fc2.bias" in message and "norm.weight is (10,), expected (384,)" in message

    tiny = save_checkpoint(tiny_vit(), tmp_path / "tiny.pth")
    with pytest.raises(InputError, match=r"does not fit dino_vits8 \(it holds a 32-D, 3-block ViT"):
        build_encoder(ExtractConfig(weights=str(tiny)))

    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a checkpoint at all")
    with pytest.raises(InputError, match="not a PyTorch weights file"):
        build_encoder(ExtractConfig(weights=str(junk)))
    with pytest.raises(InputError, match="no such weights file"):
        build_encoder(ExtractConfig(weights=str(tmp_path / "absent.pth")))


def test_hub_cache_is_used_when_no_file_is_given(torch_home, vits8_file):
    cache = torch_home / "hub" / "checkpoints"
    cache.mkdir(parents=True)
    shutil.copyfile(vits8_file, cache / "dino_deitsmall8_pretrain.pth")
    checkpoint = resolve_official("dino_vits8", None, download=False)
    assert checkpoint.source == "hub-cache" and checkpoint.path == cache / "dino_deitsmall8_pretrain.pth"


def test_no_weights_is_an_error_saying_how_to_get_them(torch_home):
    with pytest.raises(MissingWeightsError) as err:
        build_encoder(ExtractConfig(encoder="dino_vits8"))
    message = str(err.value)
    assert "--weights" in message and "dino_deitsmall8_pretrain.pth" in message and "--download" in message
    assert str(torch_home) in message


def test_auto_is_the_paper_encoder_when_its_weights_are_cached(torch_home, vits8_file):
    from loss_slam_cli.encoder.registry import OFFLINE_ENCODER, choose_encoder

    assert choose_encoder(ExtractConfig())[0] == OFFLINE_ENCODER
    cached = torch_home / "hub" / "checkpoints" / "dino_deitsmall8_pretrain.pth"
    cached.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(vits8_file, cached)
    assert choose_encoder(ExtractConfig()) == ("dino_vits8", None)
    assert choose_encoder(ExtractConfig(encoder="classic")) == ("classic", None)


def test_download_fetches_the_official_file_name_into_the_hub_cache(tmp_path, torch_home, monkeypatch, vits8_file):
    """The real torch.hub downloader, pointed at a file:// copy of the release layout (never the network)."""
    release = tmp_path / "release"
    (release / "dino_deitsmall8_pretrain").mkdir(parents=True)
    source = release / "dino_deitsmall8_pretrain" / "dino_deitsmall8_pretrain.pth"
    shutil.copyfile(vits8_file, source)
    monkeypatch.setattr(official, "DINO_URL_ROOT", release.as_uri() + "/")
    encoder = build_encoder(ExtractConfig(download=True))
    cached = torch_home / "hub" / "checkpoints" / "dino_deitsmall8_pretrain.pth"
    assert cached.read_bytes() == source.read_bytes()
    assert encoder.checkpoint.source == "download"
    assert encoder.describe()["weights_sha256"] == weights.sha256_file(source)
    assert resolve_official("dino_vits8", None, download=False).source == "hub-cache"  # the next run needs no network


def test_failed_download_is_a_missing_weights_error(torch_home):
    def offline(url, **kwargs):
        raise OSError("network is unreachable")

    with pytest.raises(MissingWeightsError, match="could not download https://dl.fbaipublicfiles.com/dino/"):
        resolve_official("dino_vits8", None, download=True, downloader=offline)


def test_custom_vit_reads_its_shapes_from_the_file(tmp_path):
    model = tiny_vit()
    with_arch = save_checkpoint(model, tmp_path / "tiny_arch.pth", arch=True)
    encoder = build_encoder(ExtractConfig(encoder="vit", weights=str(with_arch)))
    assert encoder.model.arch == model.arch and encoder.model.num_heads == 4
    assert encoder.describe()["saliency"]["heads"] == [0, 1, 2, 3]  # a generic ViT averages all its heads
    bare = save_checkpoint(model, tmp_path / "tiny_bare.pth")
    inferred = build_encoder(ExtractConfig(encoder="vit", weights=str(bare))).model.arch
    assert (inferred.embed_dim, inferred.depth, inferred.patch_size, inferred.num_heads) == (32, 3, 8, 1)


def test_position_embedding_of_another_training_size_is_accepted(tmp_path):
    model = tiny_vit()
    bigger = model.state_dict()
    bigger["pos_embed"] = torch.randn(1, 1 + 36, 32)  # trained at 48 px
    path = tmp_path / "p48.pth"
    torch.save({"arch": model.arch.to_dict(), "state_dict": bigger}, path)
    encoder = build_encoder(ExtractConfig(encoder="vit", weights=str(path)))
    assert torch.equal(encoder.model.pos_embed, bigger["pos_embed"])
