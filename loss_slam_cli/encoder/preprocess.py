"""Image preparation for a ViT, as Amir et al.'s extractor (used by the LOSS-SLAM node) does it with torchvision:
Lanczos resize (smaller side to `load_size`, the other side truncated), scale to [0, 1], ImageNet mean/std."""

from __future__ import annotations

import numpy as np
from PIL import Image

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


def load_shape(image_shape: tuple[int, int], load_size: int) -> tuple[int, int]:
    """(H, W) after resizing the smaller side to `load_size`: torchvision's Resize(int) (longer side truncated)."""
    h, w = image_shape
    if h <= w:
        return load_size, int(load_size * w / h)
    return int(load_size * h / w), load_size


def resize_rgb(rgb: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """HxWx3 uint8 -> shape[0] x shape[1] x 3 uint8, Lanczos (PIL, as torchvision does for PIL images)."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an HxWx3 uint8 RGB image, got {rgb.dtype} {rgb.shape}")
    if rgb.shape[:2] == tuple(shape):
        return rgb
    return np.asarray(Image.fromarray(rgb).resize((shape[1], shape[0]), Image.LANCZOS))


def normalize(rgb: np.ndarray) -> np.ndarray:
    """HxWx3 uint8 -> 3xHxW float32, ImageNet-normalised."""
    x = rgb.astype(np.float32) / 255.0
    return np.ascontiguousarray(((x - IMAGENET_MEAN) / IMAGENET_STD).transpose(2, 0, 1))


def resize_nearest(grid: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of a 2-D array, the same pixels PIL's NEAREST resize picks (as torchvision's
    Resize(NEAREST) in the authors' code): source index = int(scale / 2 + i * scale), accumulated like PIL does."""
    return grid[_nearest_sources(grid.shape[0], shape[0])[:, None], _nearest_sources(grid.shape[1], shape[1])[None, :]]


def _nearest_sources(n_in: int, n_out: int) -> np.ndarray:
    out = np.empty(n_out, dtype=np.int64)
    scale = n_in / n_out
    position = scale * 0.5
    for i in range(n_out):  # a running sum, not i * scale: PIL's rounding at exact halves depends on it
        out[i] = int(position)
        position += scale
    return np.minimum(out, n_in - 1)
