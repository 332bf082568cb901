"""Photographs as room textures: scikit-image's bundled sample images (no download).

`brick`, `grass` and `gravel` ship inside the scikit-image wheel (skimage/data/*.png, 512 x 512 grey
photographs of real surfaces); they are read straight from the package folder, so nothing is fetched.
A photo texture is one of them, tinted between two colours (dark -> colors[0], light -> colors[1]), tiled
over a room face every `scale` metres. Far away a texel is smaller than a pixel: each pixel samples the
level of a mip-map pyramid whose texels are about a pixel wide, as a camera's optics would blur it.
"""

from __future__ import annotations

import importlib.util
from functools import lru_cache
from pathlib import Path

import numpy as np

from loss_slam_cli.errors import UsageError

PHOTOS = ("brick", "grass", "gravel")


def _data_folder() -> Path:
    spec = importlib.util.find_spec("skimage")
    if spec is None or not spec.submodule_search_locations:
        raise UsageError("--room-texture photo needs scikit-image (pip install 'loss-slam[photo]')")
    return Path(list(spec.submodule_search_locations)[0]) / "data"


@lru_cache(maxsize=None)
def photo_pyramid(name: str) -> tuple[np.ndarray, ...]:
    """The photo as float32 grey in [0, 1], contrast-stretched, then halved level after level down to 8 px."""
    import cv2

    if name not in PHOTOS:
        raise UsageError(f"unknown photo texture '{name}' (known: {', '.join(PHOTOS)})")
    path = _data_folder() / f"{name}.png"
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise UsageError(f"{path}: scikit-image's sample photo '{name}' is missing from its package")
    g = image.astype(np.float32)
    lo, hi = np.percentile(g, [1, 99])
    levels = [np.clip((g - lo) / max(hi - lo, 1.0), 0.0, 1.0)]
    while min(levels[-1].shape) > 8:
        levels.append(cv2.pyrDown(levels[-1]))
    return tuple(levels)


def sample_photo(name: str, u: np.ndarray, v: np.ndarray, scale: float, texel_per_pixel: np.ndarray) -> np.ndarray:
    """Grey value in [0, 1] at surface coordinates (u, v) metres (tiled every `scale` m); texel_per_pixel:
    how many full-resolution texels one pixel covers there (picks the mip level)."""
    pyramid = photo_pyramid(name)
    level = np.clip(np.floor(np.log2(np.maximum(texel_per_pixel, 1.0))), 0, len(pyramid) - 1).astype(np.int64)
    out = np.empty(np.shape(u), np.float32)
    for k in np.unique(level):
        sel = level == k
        tex = pyramid[int(k)]
        h, w = tex.shape
        col = np.floor(np.mod(u[sel] / scale, 1.0) * w).astype(np.int64) % w
        row = np.floor(np.mod(v[sel] / scale, 1.0) * h).astype(np.int64) % h
        out[sel] = tex[row, col]
    return out
