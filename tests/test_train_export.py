"""A model made by train-encoder: its files, its manifest, `extract --weights` taking it unchanged,
the `tiny_dino` encoder, and the command line."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from extract_helpers import write_tum_folder
from loss_slam_cli.cli import app
from loss_slam_cli.config import ExtractConfig, TrainConfig
from loss_slam_cli.datasets import open_sequence
from loss_slam_cli.encoder.dino import DenseSettings, ViTDenseEncoder
from loss_slam_cli.encoder.registry import build_encoder, resolve_config
from loss_slam_cli.feature_store import FeatureStore
from loss_slam_cli.encoder.train.export import read_manifest
from loss_slam_cli.encoder.train.run import train_and_save
from loss_slam_cli.pipeline.training_images import TrainingImages, collect
from loss_slam_cli.encoder.vit import VisionTransformer
from loss_slam_cli.errors import InputError

# 64-D heads, so that `--encoder vit` reads the head count from the shapes as for official models
CFG = TrainConfig(embed_dim=64, depth=2, num_heads=1, patch_size=8, out_dim=32, head_hidden_dim=32,
                  head_bottleneck_dim=8, global_size=32, local_size=16, n_local=2, batch_size=4, steps=2,
                  warmup_steps=1, checkpoint_every=1, image_side=48)



def _images(cfg: TrainConfig, data) -> TrainingImages:
    return collect([str(data)], cfg.image_side, cfg.max_frames_per_source)

@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("train")
    data = write_tum_folder(root / "tum", 4, height=48, width=64)
    manifest = train_and_save(CFG, _images(CFG, data), root / "model.pth", progress=False)
    return root, data, manifest


def test_saves_an_official_layout_state_dict_and_a_manifest(trained):
    root, data, manifest = trained
    state = torch.load(root / "model.pth", map_location="cpu", weights_only=True)
    assert isinstance(state, dict) and all(isinstance(v, torch.Tensor) for v in state.values())
    assert set(state) == set(VisionTransformer(32, 8, 64, 2, 1).state_dict())
    m = read_manifest(root / "model.pth")
    assert m == manifest
    assert m["arch"] == {"patch_size": 8, "embed_dim": 64, "depth": 2, "num_heads": 1, "mlp_ratio": 4.0,
                         "img_size": 32, "qkv_bias": True}
    t = m["training"]
    assert t["seed"] == 0 and t["steps"] == 2 and t["images"] == 4
    assert t["data"] == [{"source": str(data), "images": 4}]
    assert np.isfinite(t["final"]["loss"]) and t["final"]["ln_k"] == pytest.approx(np.log(32))
    assert len(m["curve"]) == 2
    assert (root / "model.pth.ckpt").is_file()


def _in_memory_features(state, cfg: ExtractConfig, images):
    model = VisionTransformer(32, 8, 64, 2, 1)
    model.load_state_dict(state)
    enc = ViTDenseEncoder("vit", model, DenseSettings.from_config(resolve_config(cfg), model), None)
    return [enc.features(im) for im in images]


@pytest.mark.parametrize("encoder", ["vit", "tiny_dino"])
def test_extract_weights_takes_the_saved_model_and_gives_the_same_features(trained, encoder):
    root, data, _ = trained
    run = root / f"run_{encoder}"
    res = CliRunner().invoke(app, ["extract", str(data), "--out", str(run), "--encoder", encoder, "--weights",
                                   str(root / "model.pth"), "--preset", "fast", "--dtype", "float32",
                                   "--every", "1", "--no-progress"])
    assert res.exit_code == 0, res.output
    store = FeatureStore(run)
    assert store.read_manifest()["encoder"]["arch"]["embed_dim"] == 64
    state = torch.load(root / "model.pth", map_location="cpu", weights_only=True)
    cfg = ExtractConfig(encoder="vit", weights=str(root / "model.pth"), preset="fast", dtype="float32")
    if encoder == "tiny_dino":  # its presets average all of the model's heads: the same here (1 head)
        cfg = dataclasses.replace(cfg, encoder="tiny_dino")
    seq = open_sequence(data)
    expected = _in_memory_features(state, cfg, [seq[i].rgb for i in range(len(seq))])
    for i, f in enumerate(expected):
        stored = store.read(i)
        assert np.array_equal(stored.descriptors, f.descriptors.astype(np.float16))
        assert np.array_equal(stored.saliency, f.saliency)


def test_a_training_run_can_go_on_for_more_steps(trained, tmp_path):
    root, data, _ = trained
    out = tmp_path / "more.pth"
    (tmp_path / "more.pth.ckpt").write_bytes((root / "model.pth.ckpt").read_bytes())
    m = train_and_save(dataclasses.replace(CFG, steps=3), _images(dataclasses.replace(CFG, steps=3), data), out, progress=False)
    assert m["training"]["steps"] == 3 and m["training"]["resumed_from_step"] == 2


def test_tiny_dino_without_a_model_is_a_clear_error(monkeypatch, tmp_path):
    import loss_slam_cli.models as models

    monkeypatch.setattr(models, "shipped_weights", lambda name: tmp_path / f"{name}.pth")
    from loss_slam_cli.encoder.weights import MissingWeightsError

    with pytest.raises(MissingWeightsError, match="tiny_dino.pth"):
        build_encoder(ExtractConfig(encoder="tiny_dino"))


def test_cli_trains_and_reports(tmp_path):
    data = write_tum_folder(tmp_path / "tum", 3, height=48, width=64)
    cfg = tmp_path / "train.toml"
    fields = {k: v for k, v in dataclasses.asdict(CFG).items() if k not in ("steps",)}
    cfg.write_text("[train]\n" + "\n".join(f"{k} = {json.dumps(v)}" for k, v in fields.items()) + "\n")
    res = CliRunner().invoke(app, ["--config", str(cfg), "train-encoder", str(data), "--out",
                                   str(tmp_path / "m.pth"), "--steps", "1", "--seed", "4"])
    assert res.exit_code == 0, res.output
    m = read_manifest(tmp_path / "m.pth")
    assert m["training"]["seed"] == 4 and m["training"]["steps"] == 1
    assert "teacher entropy" in res.output


def test_cli_errors_are_one_line(tmp_path):
    from loss_slam_cli.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["train-encoder", str(tmp_path / "nothing"), "--out", str(tmp_path / "m.pth")])
    assert exc.value.code != 0
    with pytest.raises(SystemExit) as exc:
        main(["train-encoder", "sim:5", "--out", str(tmp_path / "m.pth")])
    assert exc.value.code == 2
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"not a model")
    with pytest.raises(SystemExit) as exc:
        main(["train-encoder", "skimage", "--init", str(bad), "--out", str(tmp_path / "m.pth")])
    assert exc.value.code == 1
    with pytest.raises(InputError):
        read_manifest(bad)


def test_init_starts_from_given_weights_and_takes_their_architecture(trained, tmp_path):
    root, data, _ = trained
    torch.manual_seed(5)
    official_like = VisionTransformer(img_size=48, patch_size=8, embed_dim=64, depth=1, num_heads=1)  # 6x6 grid
    init = tmp_path / "init.pth"
    torch.save(official_like.state_dict(), init)
    cfg = dataclasses.replace(CFG, steps=1, depth=5, embed_dim=128)  # overridden by the file's shapes
    m = train_and_save(cfg, _images(cfg, data), tmp_path / "adapted.pth", init=init, progress=False)
    assert m["arch"]["depth"] == 1 and m["arch"]["embed_dim"] == 64 and m["arch"]["img_size"] == 48
    assert m["training"]["init"]["sha256"]
    adapted = torch.load(tmp_path / "adapted.pth", weights_only=True)
    # one small step away from the init, not a fresh random model
    delta = (adapted["blocks.0.attn.qkv.weight"] - official_like.state_dict()["blocks.0.attn.qkv.weight"]).abs().max()
    assert 0 < float(delta) < 0.05
