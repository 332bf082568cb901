"""The official DINO releases (architecture, file name, URL) and where torch's hub cache keeps them.

Without importing torch: choosing the encoder (`auto`: the paper's where its weights are cached, else the
offline one) must not cost a torch import (~4 s of CPU on a 2-core machine) when the offline encoder runs.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

from loss_slam_cli.encoder.vit_arch import ViTArch

DINO_URL_ROOT = "https://dl.fbaipublicfiles.com/dino/"


@dataclass(frozen=True)
class OfficialModel:
    """An official DINO release: its architecture and where its backbone weights are published."""

    arch: ViTArch
    file_name: str

    @property
    def url(self) -> str:
        return f"{DINO_URL_ROOT}{self.file_name.removesuffix('.pth')}/{self.file_name}"


OFFICIAL_MODELS: dict[str, OfficialModel] = {
    "dino_vits8": OfficialModel(ViTArch(patch_size=8, embed_dim=384, num_heads=6), "dino_deitsmall8_pretrain.pth"),
    "dino_vits16": OfficialModel(ViTArch(patch_size=16, embed_dim=384, num_heads=6), "dino_deitsmall16_pretrain.pth"),
    "dino_vitb8": OfficialModel(ViTArch(patch_size=8, embed_dim=768, num_heads=12), "dino_vitbase8_pretrain.pth"),
    "dino_vitb16": OfficialModel(ViTArch(patch_size=16, embed_dim=768, num_heads=12), "dino_vitbase16_pretrain.pth"),
}


def hub_checkpoint_dir() -> Path:
    """`$TORCH_HOME/hub/checkpoints` (torch's default: ~/.cache/torch/hub/checkpoints), as torch.hub.get_dir()
    says; worked out by its rules where torch is not imported yet (it then has no torch.hub.set_dir either)."""
    torch = sys.modules.get("torch")
    if torch is not None and hasattr(torch, "hub"):
        return Path(torch.hub.get_dir()) / "checkpoints"
    cache = os.getenv("XDG_CACHE_HOME", "~/.cache")
    return Path(os.path.expanduser(os.getenv("TORCH_HOME", os.path.join(cache, "torch")))) / "hub" / "checkpoints"


def cached_official(name: str) -> Path | None:
    """The official weights of `name` in the torch hub cache, if they are there."""
    cached = hub_checkpoint_dir() / OFFICIAL_MODELS[name].file_name
    return cached if cached.is_file() else None
