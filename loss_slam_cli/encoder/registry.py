"""Encoders by name: `register_encoder(name, factory, presets)` and `build_encoder(cfg)`.

A factory takes the `ExtractConfig` with its preset applied and returns an `Encoder` (encoder/base.py).
Modules in `ENCODER_MODULES` register their encoders when imported. A lookup imports only the module that
registers the name looked up (the `classic` encoder never imports torch); `encoder_names()` imports them all.
"""

from __future__ import annotations

import dataclasses
import importlib
import logging
from dataclasses import dataclass, field
from typing import Callable, Mapping

from loss_slam_cli.config import ExtractConfig
from loss_slam_cli.encoder.base import Encoder
from loss_slam_cli.encoder.official import OFFICIAL_MODELS
from loss_slam_cli.encoder.presets import Presets, apply_preset
from loss_slam_cli.errors import UsageError

DEFAULT_ENCODER = "dino_vits8"  # the paper's
AUTO_ENCODER = "auto"  # the config default: the paper's encoder where its weights are at hand, else OFFLINE_ENCODER
# The offline default, chosen by measurement (bench/encoder.py, docs/encoders.md).
OFFLINE_ENCODER = "classic"

_log = logging.getLogger(__name__)

# Modules whose import registers encoders, and the names each registers. Add yours here.
ENCODER_MODULES: dict[str, tuple[str, ...]] = {
    "loss_slam_cli.encoder.dino": (*OFFICIAL_MODELS, "vit"),
    "loss_slam_cli.encoder.classic": ("classic",),
    "loss_slam_cli.encoder.shipped": ("tiny_dino",),
}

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


def _load_module_of(name: str) -> None:
    for module, names in ENCODER_MODULES.items():
        if name in names:
            importlib.import_module(module)


def encoder_names() -> list[str]:
    _load_modules()
    return sorted(_ENCODERS)


def encoder_spec(name: str) -> EncoderSpec:
    if name not in _ENCODERS:
        _load_module_of(name)
    if name not in _ENCODERS:
        _load_modules()
    try:
        return _ENCODERS[name]
    except KeyError:
        raise UsageError(f"unknown encoder '{name}' (known: {', '.join(sorted(_ENCODERS))})") from None


def choose_encoder(cfg: ExtractConfig) -> tuple[str, str | None]:
    """The encoder `cfg.encoder` stands for, and a notice when `auto` could not be the paper's."""
    if cfg.encoder != AUTO_ENCODER:
        return cfg.encoder, None
    from loss_slam_cli.encoder.official import cached_official

    if cfg.weights or cfg.download or cached_official(DEFAULT_ENCODER) is not None:
        return DEFAULT_ENCODER, None
    official = OFFICIAL_MODELS[DEFAULT_ENCODER]
    return OFFLINE_ENCODER, (
        f"no {DEFAULT_ENCODER} weights ({official.file_name}) found, using the offline encoder '{OFFLINE_ENCODER}'; "
        f"pass --download or --weights FILE for the paper's encoder"
    )


def resolve_config(cfg: ExtractConfig) -> ExtractConfig:
    """The config with `auto` resolved and the encoder's preset filled in: what the encoder and the manifest see."""
    cfg = dataclasses.replace(cfg, encoder=choose_encoder(cfg)[0])
    spec = encoder_spec(cfg.encoder)
    return apply_preset(cfg, spec.presets_for(cfg))


def build_encoder(cfg: ExtractConfig) -> Encoder:
    from loss_slam_cli.encoder.device import resolve_device

    resolve_device(cfg.device)  # before any weights are read: a missing GPU is the first thing said
    notice = choose_encoder(cfg)[1]
    if notice:
        _log.warning(notice)
    resolved = resolve_config(cfg)
    return encoder_spec(resolved.encoder).factory(resolved)


def encoder_presets(name: str, cfg: ExtractConfig | None = None) -> Mapping[str, Mapping]:
    return encoder_spec(name).presets_for(cfg or ExtractConfig(encoder=name))
