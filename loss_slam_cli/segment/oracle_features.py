"""Hand-built dense features from ground-truth instance ids: the "oracle encoder".

It stands in for DINO where the answer must be known: tests and benchmarks of `segment` (and of
anything downstream) on synthetic frames. Every ground-truth region gets its own fixed random code
(the same id always gets the same code, so an object looks alike in every frame), each descriptor is
its region's code plus Gaussian noise, and saliency is high on objects and low on background, plus noise.
The grid geometry is a ViT's: descriptor (i, j) takes the id at the centre of its patch.
"""

from __future__ import annotations

import zlib
from typing import Callable

import numpy as np

from loss_slam_cli.feature_store import FrameFeatures
from loss_slam_cli.segment.resample import resize_nearest


def region_code(region_id: int, dim: int, seed: int = 0) -> np.ndarray:
    """The unit code vector of one ground-truth region (deterministic in id, dim and seed)."""
    key = zlib.crc32(f"{seed}:{region_id}".encode())
    v = np.random.default_rng(key).standard_normal(dim)
    return (v / np.linalg.norm(v)).astype(np.float32)


def grid_shape(load_shape: tuple[int, int], patch_size: int, stride: int) -> tuple[int, int]:
    """The descriptor grid of a ViT with this patch and stride over an image of load_shape (H, W)."""
    return (load_shape[0] - patch_size) // stride + 1, (load_shape[1] - patch_size) // stride + 1


def load_shape_for(image_shape: tuple[int, int], load_size: int) -> tuple[int, int]:
    """(H, W) after resizing the smaller side to load_size (aspect kept, rounded)."""
    h, w = image_shape
    if h <= w:
        return load_size, int(round(w * load_size / h))
    return int(round(h * load_size / w)), load_size


def oracle_features(
    ids: np.ndarray,
    *,
    frame_index: int = 0,
    timestamp: float = 0.0,
    load_shape: tuple[int, int] | None = None,
    patch_size: int = 8,
    stride: int = 4,
    dim: int = 384,
    descriptor_noise: float = 0.3,
    saliency_object: float = 0.8,
    saliency_background: float = 0.02,
    saliency_noise: float = 0.05,
    is_object: Callable[[np.ndarray], np.ndarray] = lambda ids: ids > 0,
    seed: int = 0,
    rng: np.random.Generator | None = None,
) -> FrameFeatures:
    """Features for an (H, W) int id image. `descriptor_noise` is the expected norm of the noise added
    to each unit code; `is_object(ids)` says which ids are objects (default: ids > 0)."""
    rng = np.random.default_rng(seed) if rng is None else rng
    load_shape = tuple(ids.shape[:2]) if load_shape is None else tuple(load_shape)
    at_load = resize_nearest(np.asarray(ids), load_shape)
    gh, gw = grid_shape(load_shape, patch_size, stride)
    centre = patch_size // 2
    grid_ids = at_load[np.ix_(np.arange(gh) * stride + centre, np.arange(gw) * stride + centre)]
    unique, inverse = np.unique(grid_ids, return_inverse=True)
    codes = np.stack([region_code(int(u), dim, seed) for u in unique])
    desc = codes[inverse.reshape(gh, gw)]
    desc = desc + rng.standard_normal(desc.shape).astype(np.float32) * np.float32(descriptor_noise / np.sqrt(dim))
    sal = np.where(is_object(grid_ids), saliency_object, saliency_background)
    sal = np.clip(sal + rng.standard_normal(sal.shape) * saliency_noise, 0.0, 1.0).astype(np.float32)
    return FrameFeatures(
        frame_index=frame_index,
        timestamp=timestamp,
        descriptors=desc.astype(np.float16),
        saliency=sal,
        load_shape=(int(load_shape[0]), int(load_shape[1])),
        patch_size=patch_size,
        stride=stride,
    )
