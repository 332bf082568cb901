"""`tiny_dino`: the small ViT trained here with `loss-slam train-encoder` and shipped in the package, so that
extraction works offline with no official weights (docs/encoders.md has its training command and numbers).

`--weights FILE` swaps in another model trained the same way (e.g. your own `train-encoder` output).
"""

from __future__ import annotations

from typing import Any

from loss_slam_cli.config import ExtractConfig
from loss_slam_cli.encoder.dino import DenseSettings, ViTDenseEncoder
from loss_slam_cli.encoder.registry import register_encoder
from loss_slam_cli.encoder.vit import ViTArch, VisionTransformer
from loss_slam_cli.encoder.weights import Checkpoint, MissingWeightsError, load_into, read_checkpoint
from loss_slam_cli.errors import InputError

TINY_DINO = "tiny_dino"

# chosen by bench/encoder.py (bench/results/encoder.json); saliency_heads None = all of the model's heads
TINY_DINO_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"load_size": 350, "stride": 4, "saliency_heads": None, "saliency_scale": 0.5, "saliency_stride": 8},
    "fast": {"load_size": 240, "stride": 8, "saliency_heads": None, "saliency_scale": 1.0, "saliency_stride": 8},
}


def tiny_dino_checkpoint(cfg: ExtractConfig) -> tuple[Checkpoint, ViTArch]:
    from loss_slam_cli.encoder.train.export import read_manifest
    from loss_slam_cli.models import shipped_weights

    if cfg.weights:
        ckpt = read_checkpoint(cfg.weights, "file")
    else:
        path = shipped_weights(TINY_DINO)
        if not path.is_file():
            raise MissingWeightsError(f"the package has no {path.name} (train one: loss-slam train-encoder, "
                                      "see docs/encoders.md), or pass --weights FILE")
        ckpt = read_checkpoint(path, "package")
    if ckpt.arch is not None:
        return ckpt, ckpt.arch
    try:
        arch = read_manifest(ckpt.path)["arch"]
        return ckpt, ViTArch.from_dict(arch)
    except (InputError, KeyError, TypeError, ValueError):
        from loss_slam_cli.encoder.weights import arch_from_state_dict

        try:
            return ckpt, arch_from_state_dict(ckpt.state_dict)
        except ValueError as exc:
            raise InputError(ckpt.path, f"not a ViT in the DINO key layout ({exc})") from None


def build_tiny_dino(cfg: ExtractConfig) -> ViTDenseEncoder:
    ckpt, arch = tiny_dino_checkpoint(cfg)
    model = VisionTransformer.from_arch(arch)
    load_into(model, ckpt, TINY_DINO)
    return ViTDenseEncoder(TINY_DINO, model, DenseSettings.from_config(cfg, model), ckpt)


def tiny_dino_presets(cfg: ExtractConfig) -> dict[str, dict[str, Any]]:
    """TINY_DINO_PRESETS with the saliency heads of the model at hand (a --weights model may have others)."""
    _, arch = tiny_dino_checkpoint(cfg)
    out = {}
    for name, preset in TINY_DINO_PRESETS.items():
        heads = preset["saliency_heads"]
        heads = list(range(arch.num_heads)) if heads is None else [h for h in heads if h < arch.num_heads]
        out[name] = {**preset, "saliency_heads": heads or list(range(arch.num_heads))}
    return out


register_encoder(TINY_DINO, build_tiny_dino, presets=tiny_dino_presets,
                 summary="small DINO ViT trained with train-encoder, shipped in the package (offline)")
