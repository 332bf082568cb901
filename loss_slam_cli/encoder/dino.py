"""DINO ViT dense features: key-facet patch descriptors and CLS-attention saliency (the paper's object embedding).

Per image, as the LOSS-SLAM node does with Amir et al.'s extractor: resize (smaller side to `load_size`),
one pass at `stride` giving the `facet` of block `layer` with its heads concatenated (6 x 64 = 384-D for ViT-S);
a second, "low-res" pass (image at `saliency_scale` x the load size, `saliency_stride`) giving the CLS
attention of block `saliency_layer`, averaged over `saliency_heads`, min-max normalised, nearest-resized to
the descriptor grid. When both passes would see the same image at the same stride and layer, one pass does both.

Speed (it is ~10k tokens per image at the paper's settings): no block after the facet is run, not even the rest
of the facet's block; attention is fused (flash); bfloat16 autocast where the hardware has it (`dtype = auto`),
with the CLS attention itself in float32.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import torch

from loss_slam_cli.config import ExtractConfig
from loss_slam_cli.encoder.base import DenseFeatures
from loss_slam_cli.encoder.device import resolve_device
from loss_slam_cli.encoder.preprocess import load_shape, normalize, resize_nearest, resize_rgb
from loss_slam_cli.encoder.presets import dino_presets
from loss_slam_cli.encoder.registry import register_encoder
from loss_slam_cli.encoder.vit import FACETS, VisionTransformer
from loss_slam_cli.encoder.official import OFFICIAL_MODELS
from loss_slam_cli.encoder.weights import (
    Checkpoint,
    arch_from_state_dict,
    load_into,
    read_checkpoint,
    resolve_official,
    vit_for_loading,
)
from loss_slam_cli.errors import InputError, UsageError

DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}


@dataclass(frozen=True)
class DenseSettings:
    """Resolved extraction settings (no preset placeholders left)."""

    load_size: int
    stride: int
    layer: int
    facet: str
    saliency_heads: tuple[int, ...]
    saliency_layer: int
    saliency_scale: float
    saliency_stride: int
    dtype: str
    device: str

    @classmethod
    def from_config(cls, cfg: ExtractConfig, model: VisionTransformer) -> "DenseSettings":
        if cfg.facet not in FACETS:
            raise UsageError(f"unknown facet '{cfg.facet}' (known: {', '.join(FACETS)})")
        for name, value in (("load_size", cfg.load_size), ("stride", cfg.stride), ("saliency_stride", cfg.saliency_stride)):
            if value <= 0:
                raise UsageError(f"{name} must be a positive number of pixels, got {value}")
        for name, value in (("stride", cfg.stride), ("saliency_stride", cfg.saliency_stride)):
            if value > model.patch_size:
                raise UsageError(f"{name} {value} is larger than the patch size {model.patch_size}")
        if not 0 < cfg.saliency_scale <= 4:
            raise UsageError(f"saliency_scale must be in (0, 4], got {cfg.saliency_scale}")
        if not cfg.saliency_heads:
            raise UsageError("saliency_heads is empty")
        bad = [h for h in cfg.saliency_heads if not 0 <= h < model.num_heads]
        if bad:
            raise UsageError(f"saliency heads {bad} do not exist: the model has {model.num_heads} heads")
        try:
            layer, saliency_layer = model.layer_index(cfg.layer), model.layer_index(cfg.saliency_layer)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        device = resolve_device(cfg.device)
        return cls(
            load_size=cfg.load_size,
            stride=cfg.stride,
            layer=layer,
            facet=cfg.facet,
            saliency_heads=tuple(int(h) for h in cfg.saliency_heads),
            saliency_layer=saliency_layer,
            saliency_scale=float(cfg.saliency_scale),
            saliency_stride=cfg.saliency_stride,
            dtype=resolve_dtype(cfg.dtype, device),
            device=device,
        )

    @property
    def single_pass(self) -> bool:
        return self.saliency_scale == 1.0 and self.saliency_stride == self.stride and self.saliency_layer == self.layer


def native_bfloat16(device: str) -> bool:
    """Whether bfloat16 matmuls run natively (AMX / AVX512-BF16 CPUs, Ampere+ GPUs) rather than emulated."""
    if device.startswith("cuda"):
        return torch.cuda.is_bf16_supported()
    return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())


def resolve_dtype(dtype: str, device: str) -> str:
    if dtype == "auto":
        return "bfloat16" if native_bfloat16(device) else "float32"
    if dtype not in DTYPES:
        raise UsageError(f"unknown dtype '{dtype}' (auto | float32 | bfloat16)")
    return dtype


class ViTDenseEncoder:
    """The `Encoder` protocol (encoder/base.py) over a `VisionTransformer`."""

    def __init__(self, name: str, model: VisionTransformer, settings: DenseSettings, checkpoint: Checkpoint | None):
        self.name = name
        self.settings = settings
        self.checkpoint = checkpoint
        self.model = model.eval().to(settings.device)
        for p in self.model.parameters():
            p.requires_grad_(False)
        if settings.dtype == "bfloat16":
            # What autocast would do to these weights on every call (frozen weights are not in its cast cache);
            # LayerNorms, position embedding and CLS token stay float32, as under autocast.
            for module in self.model.modules():
                if isinstance(module, (torch.nn.Linear, torch.nn.Conv2d)):
                    module.to(torch.bfloat16)

    @property
    def weights_origin(self) -> dict[str, str]:
        """Where the weights were read from: recorded, but not part of what determines the output."""
        if self.checkpoint is None:
            return {"path": "", "source": "random"}
        return {"path": str(self.checkpoint.path.resolve()), "source": self.checkpoint.source}

    def describe(self) -> dict[str, Any]:
        s = self.settings
        return {
            "name": self.name,
            "arch": self.model.arch.to_dict(),
            "weights_sha256": self.checkpoint.sha256 if self.checkpoint else "",
            "load_size": s.load_size,
            "stride": s.stride,
            "layer": s.layer,
            "facet": s.facet,
            "descriptor_dim": self.model.embed_dim,
            "normalization": "imagenet",
            "saliency": {
                "heads": list(s.saliency_heads),
                "layer": s.saliency_layer,
                "scale": s.saliency_scale,
                "stride": s.saliency_stride,
                "reduction": "mean, min-max per image, nearest to the descriptor grid",
            },
            "dtype": s.dtype,
        }

    def features(self, rgb: np.ndarray) -> DenseFeatures:
        return self.features_batch([rgb])[0]

    def features_batch(self, images: Sequence[np.ndarray]) -> list[DenseFeatures]:
        """Several images at once; images of different sizes are run in separate same-size groups."""
        out: list[DenseFeatures | None] = [None] * len(images)
        groups: dict[tuple[int, ...], list[int]] = {}
        for i, rgb in enumerate(images):
            groups.setdefault(tuple(rgb.shape), []).append(i)
        for members in groups.values():
            for i, f in zip(members, self._same_size([images[i] for i in members])):
                out[i] = f
        return out  # type: ignore[return-value]

    def _same_size(self, images: list[np.ndarray]) -> list[DenseFeatures]:
        s = self.settings
        shape = load_shape(images[0].shape[:2], s.load_size)
        if min(shape) < self.model.patch_size:
            raise UsageError(f"load size {s.load_size} gives a {shape[0]}x{shape[1]} image, smaller than one patch")
        descriptors, attention, grid = self._pass(images, shape, s.stride, s.layer, s.facet, s.single_pass)
        if attention is None:
            low = (int(shape[0] * s.saliency_scale), int(shape[1] * s.saliency_scale))
            if min(low) < self.model.patch_size:
                raise UsageError(f"the saliency image ({low[0]}x{low[1]}) is smaller than one patch")
            _, attention, saliency_grid = self._pass(images, low, s.saliency_stride, s.saliency_layer, None, True)
        else:
            saliency_grid = grid
        saliency = _saliency(attention, s.saliency_heads, saliency_grid)
        return [
            DenseFeatures(
                descriptors=descriptors[b],
                saliency=resize_nearest(saliency[b], grid),
                load_shape=shape,
                patch_size=self.model.patch_size,
                stride=s.stride,
            )
            for b in range(len(images))
        ]

    def _pass(
        self, images: list[np.ndarray], shape: tuple[int, int], stride: int, layer: int, facet: str | None, attention: bool
    ) -> tuple[np.ndarray | None, np.ndarray | None, tuple[int, int]]:
        batch = np.stack([normalize(resize_rgb(rgb, shape)) for rgb in images])
        device = self.settings.device
        self.model.set_stride(stride)
        with torch.inference_mode(), torch.autocast(
            device.split(":")[0], dtype=torch.bfloat16, enabled=self.settings.dtype == "bfloat16"
        ):
            result = self.model.facets(torch.from_numpy(batch).to(device), layer, facet, attention)
        gh, gw = result.grid
        descriptors = None
        if result.facet is not None:
            f = result.facet[:, :, 1:]  # drop the CLS token: (B, heads, gh*gw, head_dim)
            descriptors = f.permute(0, 2, 1, 3).reshape(len(images), gh, gw, -1).float().cpu().numpy()
        cls_attention = None if result.cls_attention is None else result.cls_attention.float().cpu().numpy()
        return descriptors, cls_attention, (gh, gw)


def _saliency(cls_attention: np.ndarray, heads: Sequence[int], grid: tuple[int, int]) -> np.ndarray:
    """(B, heads, gh*gw) CLS attention -> (B, gh, gw) in [0, 1]: chosen heads averaged, min-max per image."""
    mean = cls_attention[:, list(heads)].mean(axis=1)
    lo, hi = mean.min(axis=1, keepdims=True), mean.max(axis=1, keepdims=True)
    span = np.where(hi > lo, hi - lo, 1.0)
    return ((mean - lo) / span).reshape(-1, *grid).astype(np.float32)


def _official_factory(name: str):
    def build(cfg: ExtractConfig) -> ViTDenseEncoder:
        checkpoint = resolve_official(name, cfg.weights or None, cfg.download)
        model = vit_for_loading(OFFICIAL_MODELS[name].arch)
        load_into(model, checkpoint, name)
        return ViTDenseEncoder(name, model, DenseSettings.from_config(cfg, model), checkpoint)

    return build


def _custom_checkpoint(cfg: ExtractConfig) -> Checkpoint:
    if not cfg.weights:
        raise UsageError("--encoder vit needs --weights FILE (a ViT in the official DINO key layout)")
    return read_checkpoint(cfg.weights)


def _custom_arch(checkpoint: Checkpoint):
    if checkpoint.arch is not None:
        return checkpoint.arch
    try:
        return arch_from_state_dict(checkpoint.state_dict)
    except ValueError as exc:
        raise InputError(checkpoint.path, f"not a ViT in the DINO key layout ({exc})") from None


def _build_custom(cfg: ExtractConfig) -> ViTDenseEncoder:
    checkpoint = _custom_checkpoint(cfg)
    model = vit_for_loading(_custom_arch(checkpoint))
    load_into(model, checkpoint, "the ViT its shapes describe")
    return ViTDenseEncoder("vit", model, DenseSettings.from_config(cfg, model), checkpoint)


def _custom_presets(cfg: ExtractConfig) -> dict[str, dict[str, Any]]:
    arch = _custom_arch(_custom_checkpoint(cfg))
    return dino_presets(arch.patch_size, saliency_heads=list(range(arch.num_heads)))


for _name, _official in OFFICIAL_MODELS.items():
    register_encoder(
        _name,
        _official_factory(_name),
        presets=dino_presets(_official.arch.patch_size),
        summary=f"official DINO weights ({_official.file_name})",
    )
register_encoder(
    "vit",
    _build_custom,
    presets=_custom_presets,
    summary="any ViT checkpoint in the DINO key layout (--weights); shapes read from the file",
)
