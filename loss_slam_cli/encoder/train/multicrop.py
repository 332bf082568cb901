"""DINO's multi-crop augmentation (numpy + OpenCV, no torchvision): 2 global views and N local views of one image.

Every random choice comes from the numpy Generator passed in, so a view depends only on (image, seed),
never on global state. Per view, as in the official recipe: random resized crop, horizontal flip,
colour jitter (p 0.8, random order), grayscale (p 0.2), Gaussian blur (p 1.0 / 0.1 / 0.5 for global 1 /
global 2 / local), solarize (global 2, p 0.2), then ImageNet normalisation. Blur sigmas are the
official 0.1-2.0 px at 224 px, scaled to the crop size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import torch

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)


def normalize(img: np.ndarray) -> torch.Tensor:
    """HxWx3 float in [0, 1] -> 3xHxW ImageNet-normalised tensor."""
    return torch.from_numpy(np.ascontiguousarray(((img - IMAGENET_MEAN) / IMAGENET_STD).transpose(2, 0, 1)))


def grayscale(img: np.ndarray) -> np.ndarray:
    """ITU-R 601 luma (as torchvision's rgb_to_grayscale), repeated to 3 channels."""
    return np.repeat(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)[:, :, None], 3, axis=2)


def resized_crop_box(
    height: int, width: int, scale: tuple[float, float], rng: np.random.Generator,
    ratio: tuple[float, float] = (3 / 4, 4 / 3),
) -> tuple[int, int, int, int]:
    """(top, left, h, w) of a crop covering `scale` of the area with an aspect ratio in `ratio`
    (torchvision's RandomResizedCrop rule, 10 tries then a centre crop)."""
    area = height * width
    log_ratio = (math.log(ratio[0]), math.log(ratio[1]))
    for _ in range(10):
        target = area * rng.uniform(*scale)
        aspect = math.exp(rng.uniform(*log_ratio))
        w = int(round(math.sqrt(target * aspect)))
        h = int(round(math.sqrt(target / aspect)))
        if 0 < w <= width and 0 < h <= height:
            return int(rng.integers(0, height - h + 1)), int(rng.integers(0, width - w + 1)), h, w
    in_ratio = width / height
    if in_ratio < ratio[0]:
        w, h = width, int(round(width / ratio[0]))
    elif in_ratio > ratio[1]:
        h, w = height, int(round(height * ratio[1]))
    else:
        h, w = height, width
    return (height - h) // 2, (width - w) // 2, h, w


def random_resized_crop(rgb: np.ndarray, size: int, scale: tuple[float, float], rng: np.random.Generator) -> np.ndarray:
    """uint8 HxWx3 -> float32 size x size x 3 in [0, 1] (area interpolation when shrinking, else bilinear)."""
    top, left, h, w = resized_crop_box(rgb.shape[0], rgb.shape[1], scale, rng)
    crop = np.ascontiguousarray(rgb[top : top + h, left : left + w])
    interp = cv2.INTER_AREA if h > size or w > size else cv2.INTER_LINEAR
    return cv2.resize(crop, (size, size), interpolation=interp).astype(np.float32) / 255.0


def color_jitter(
    img: np.ndarray, rng: np.random.Generator,
    brightness: float = 0.4, contrast: float = 0.4, saturation: float = 0.2, hue: float = 0.1,
) -> np.ndarray:
    """torchvision ColorJitter(0.4, 0.4, 0.2, 0.1) semantics on float RGB: the four in a random order."""
    factors = {
        "brightness": rng.uniform(1 - brightness, 1 + brightness),
        "contrast": rng.uniform(1 - contrast, 1 + contrast),
        "saturation": rng.uniform(1 - saturation, 1 + saturation),
        "hue": rng.uniform(-hue, hue),
    }
    for name in rng.permutation(list(factors)):
        f = np.float32(factors[str(name)])
        if name == "brightness":
            img = np.clip(img * f, 0, 1)
        elif name == "contrast":
            mean = np.float32(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).mean())
            img = np.clip(img * f + mean * (1 - f), 0, 1)
        elif name == "saturation":
            img = np.clip(img * f + grayscale(img) * (1 - f), 0, 1)
        else:
            hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)  # float: H in degrees
            hsv[:, :, 0] = np.mod(hsv[:, :, 0] + f * 360.0, 360.0)
            img = np.clip(cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB), 0, 1)
    return img


def gaussian_blur(img: np.ndarray, sigma: float) -> np.ndarray:
    radius = max(1, int(math.ceil(3 * sigma)))
    return cv2.GaussianBlur(img, (2 * radius + 1, 2 * radius + 1), sigma, borderType=cv2.BORDER_REFLECT)


def solarize(img: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    return np.where(img >= threshold, 1.0 - img, img).astype(np.float32)


@dataclass(frozen=True)
class MultiCrop:
    global_size: int = 64
    local_size: int = 32
    n_local: int = 6
    global_scale: tuple[float, float] = (0.4, 1.0)
    local_scale: tuple[float, float] = (0.05, 0.4)
    blur_sigma_224: tuple[float, float] = (0.1, 2.0)

    @property
    def n_views(self) -> int:
        return 2 + self.n_local

    def _view(
        self, img: np.ndarray, size: int, scale: tuple[float, float], p_blur: float, p_solarize: float,
        rng: np.random.Generator,
    ) -> torch.Tensor:
        v = random_resized_crop(img, size, scale, rng)
        if rng.random() < 0.5:
            v = np.ascontiguousarray(v[:, ::-1])
        if rng.random() < 0.8:
            v = color_jitter(v, rng)
        if rng.random() < 0.2:
            v = grayscale(v)
        if rng.random() < p_blur:
            lo, hi = self.blur_sigma_224
            v = gaussian_blur(v, rng.uniform(lo, hi) * size / 224.0)
        if rng.random() < p_solarize:
            v = solarize(v)
        return normalize(v)

    def __call__(self, rgb: np.ndarray, rng: np.random.Generator) -> list[torch.Tensor]:
        """All views of one HxWx3 uint8 image: [global 1, global 2, local 1, ..., local N]."""
        img = np.ascontiguousarray(rgb[:, :, :3])
        views = [
            self._view(img, self.global_size, self.global_scale, 1.0, 0.0, rng),
            self._view(img, self.global_size, self.global_scale, 0.1, 0.2, rng),
        ]
        views += [self._view(img, self.local_size, self.local_scale, 0.5, 0.0, rng) for _ in range(self.n_local)]
        return views

    def batch(self, images: list[np.ndarray], rngs: list[np.random.Generator]) -> list[torch.Tensor]:
        """One (B, 3, s, s) tensor per view position."""
        per_image = [self(im, r) for im, r in zip(images, rngs)]
        return [torch.stack([views[v] for views in per_image]) for v in range(self.n_views)]
