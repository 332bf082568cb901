"""Presets: named sets of the extraction parameters a user rarely wants to set one by one.

Each encoder brings its own presets (`register_encoder(..., presets=...)`). A preset fills only the
`ExtractConfig` fields left unset (0 / empty), so `--preset fast --load-size 300` is the fast preset with
a 300-pixel load size: every parameter stays settable alone.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from loss_slam_cli.config import ExtractConfig
from loss_slam_cli.errors import UsageError

# The fields a preset may fill, with the value that means "unset: take the preset's".
PRESET_FIELDS: dict[str, Any] = {
    "load_size": 0,
    "stride": 0,
    "saliency_heads": [],
    "saliency_scale": 0.0,
    "saliency_stride": 0,
}

Presets = Mapping[str, Mapping[str, Any]]

DINO_SALIENCY_HEADS = [0, 2, 4, 5]  # chosen by Amir et al. for ViT-S/8; the LOSS-SLAM node uses them too


def dino_presets(patch_size: int, saliency_heads: list[int] | None = None) -> dict[str, dict[str, Any]]:
    """`paper`: the paper's (ViT-S/8: load size 350, stride 4, saliency from a stride-8 pass at half size).
    `fast`: one stride-8 pass at a smaller size that gives descriptors and saliency at once (CPU robots)."""
    heads = list(DINO_SALIENCY_HEADS if saliency_heads is None else saliency_heads)
    return {
        "paper": {
            "load_size": 350,
            "stride": max(1, patch_size // 2),
            "saliency_heads": heads,
            "saliency_scale": 0.5,
            "saliency_stride": patch_size,
        },
        "fast": {
            "load_size": 224,
            "stride": patch_size,
            "saliency_heads": heads,
            "saliency_scale": 1.0,
            "saliency_stride": patch_size,
        },
    }


def apply_preset(cfg: ExtractConfig, presets: Presets) -> ExtractConfig:
    """`cfg` with its unset preset fields filled from `presets[cfg.preset]`."""
    if cfg.preset not in presets:
        raise UsageError(f"unknown preset '{cfg.preset}' for encoder {cfg.encoder} (known: {', '.join(presets)})")
    chosen = presets[cfg.preset]
    unknown = set(chosen) - set(PRESET_FIELDS)
    if unknown:
        raise ValueError(f"preset '{cfg.preset}' sets fields no preset may set: {sorted(unknown)}")
    updates = {
        name: chosen[name]
        for name, unset in PRESET_FIELDS.items()
        if getattr(cfg, name) == unset and name in chosen
    }
    return dataclasses.replace(cfg, **updates)
