"""Shared pieces of the extract / ViT tests: small checkpoints in the official DINO key layout, frames, TUM folders."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from loss_slam_cli.encoder.vit import VisionTransformer, vit_small
from loss_slam_cli.frame import Frame

TINY = dict(img_size=32, patch_size=8, embed_dim=32, depth=3, num_heads=4)  # 4 heads of 8


def tiny_vit(seed: int = 0) -> VisionTransformer:
    torch.manual_seed(seed)
    model = VisionTransformer(**TINY).eval()
    # Larger-than-init weights so that attention is far from uniform and bugs cannot hide in near-zero values.
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.endswith("weight") and p.ndim == 2:
                p.mul_(10.0)
            if name in ("pos_embed", "cls_token"):
                p.mul_(20.0)
    return model


def save_checkpoint(model: VisionTransformer, path: Path, arch: bool = False) -> Path:
    """A bare state dict, as the official *_pretrain.pth files (plus an `arch` entry when asked)."""
    state = model.state_dict()
    torch.save({"arch": model.arch.to_dict(), "state_dict": state} if arch else state, path)
    return path


def vits8_checkpoint(path: Path) -> Path:
    """ViT-S/8 shapes in the official layout, random values (built without the slow truncated-normal init)."""
    with torch.device("meta"):
        shapes = {k: v.shape for k, v in vit_small(8).state_dict().items()}
    gen = torch.Generator().manual_seed(1)
    torch.save({k: torch.randn(shape, generator=gen) * 0.02 for k, shape in shapes.items()}, path)
    return path


@pytest.fixture(scope="session")
def vits8_file(tmp_path_factory) -> Path:
    """One ViT-S/8-shaped checkpoint for the whole session (import this fixture into a test module)."""
    return vits8_checkpoint(tmp_path_factory.mktemp("vits8") / "vits8.pth")


def image(seed: int, height: int = 48, width: int = 64) -> np.ndarray:
    """A smooth random colour image (blobs, not noise: Lanczos resizing keeps it meaningful)."""
    rng = np.random.default_rng(seed)
    small = rng.random((max(2, height // 8), max(2, width // 8), 3)).astype(np.float32)
    big = cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
    return np.clip(big * 255, 0, 255).astype(np.uint8)


class MemorySource:
    """The few members of a datasets.Sequence that extraction reads, over generated frames."""

    format = "memory"

    def __init__(self, n: int, rate_hz: float = 30.0, height: int = 48, width: int = 64, path: Path = Path("mem")):
        self.path = Path(path)
        self.n, self.height, self.width = n, height, width
        self.timestamps = 1000.0 + np.arange(n) / rate_hz

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> Frame:
        depth = np.full((self.height, self.width), 2.0, np.float32)
        return Frame(float(self.timestamps[i]), image(i, self.height, self.width), depth, np.eye(3))


def write_tum_folder(folder: Path, n: int, height: int = 48, width: int = 64, rate_hz: float = 30.0) -> Path:
    """A TUM RGB-D folder (rgb.txt, depth.txt, calibration.txt, PNGs) that `open_sequence` reads."""
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    rgb_lines, depth_lines = ["# color images", "# timestamp filename"], ["# depth maps", "# timestamp filename"]
    for i in range(n):
        t = f"{1000.0 + i / rate_hz:.6f}"
        cv2.imwrite(str(folder / "rgb" / f"{t}.png"), cv2.cvtColor(image(i, height, width), cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(folder / "depth" / f"{t}.png"), np.full((height, width), 10000, np.uint16))
        rgb_lines.append(f"{t} rgb/{t}.png")
        depth_lines.append(f"{t} depth/{t}.png")
    (folder / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (folder / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    (folder / "calibration.txt").write_text(f"{width:.1f} {width:.1f} {width / 2 - 0.5} {height / 2 - 0.5}\n")
    return folder


def store_bytes(run_dir: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((run_dir / "features").iterdir())}
