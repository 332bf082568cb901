"""Encoders by name: `register_encoder(name, factory, presets)` and `build_encoder(cfg)`.

A factory takes the `ExtractConfig` with its preset applied and returns an `Encoder` (encoder/base.py).
Modules in `ENCODER_MODULES` register their encoders when imported; they are imported on the first lookup,
so importing this module stays cheap.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Callable, Mapping

from loss_slam_cli.config import ExtractConfig
from loss_slam_cli.encoder.base import Encoder
from loss_slam_cli.encoder.presets import Presets, apply_preset
from loss_slam_cli.errors import UsageError

DEFAULT_ENCODER = "dino_vits8"

# Modules whose import registers encoders. Add yours here.
ENCODER_MODULES = ["loss_slam_cli.encoder.dino", "loss_slam_cli.encoder.classic", "loss_slam_cli.encoder.shipped"]

EncoderFactory = Callable[[ExtractConfig], Encoder]
PresetSource = Presets | Callable[[ExtractConfig], Presets]  # a callable may look at the config (e.g. the weights)


@dataclass(frozen=True)
class EncoderSpec:
    name: str
    factory: EncoderFactory
    presets: PresetSource = field(default_factory=dict)
    summary: str = ""

    def presets_for(self, cfg: ExtractConfig) -> Presets:
        return self.presets(cfg) if callable(self.presets) else self.presets


_ENCODERS: dict[str, EncoderSpec] = {}
_loaded = False


def register_encoder(name: str, factory: EncoderFactory, presets: PresetSource | None = None, summary: str = "") -> None:
    """Make `--encoder NAME` build `factory(cfg)`; `presets` maps preset name -> fields (encoder/presets.py)."""
    _ENCODERS[name] = EncoderSpec(name, factory, presets or {"paper": {}, "fast": {}}, summary)


def _load_modules() -> None:
    global _loaded
    if not _loaded:
        _loaded = True
        for module in ENCODER_MODULES:
            importlib.import_module(module)


def encoder_names() -> list[str]:
    _load_modules()
    return sorted(_ENCODERS)


def encoder_spec(name: str) -> EncoderSpec:
    _load_modules()
    try:
        return _ENCODERS[name]
    except KeyError:
        raise UsageError(f"unknown encoder '{name}' (known: {', '.join(sorted(_ENCODERS))})") from None


def resolve_config(cfg: ExtractConfig) -> ExtractConfig:
    """The config with the encoder's preset filled in: what the encoder and the manifest see."""
    spec = encoder_spec(cfg.encoder)
    return apply_preset(cfg, spec.presets_for(cfg))


def build_encoder(cfg: ExtractConfig) -> Encoder:
    return encoder_spec(cfg.encoder).factory(resolve_config(cfg))


def encoder_presets(name: str, cfg: ExtractConfig | None = None) -> Mapping[str, Mapping]:
    return encoder_spec(name).presets_for(cfg or ExtractConfig(encoder=name))
