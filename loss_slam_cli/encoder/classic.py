"""The `classic` encoder: hand-made dense descriptors and saliency, no learning, cheap on a CPU.

Descriptor of the patch at grid cell (i, j): statistics of the pixels in a window centred on the patch,
at three log-spaced window sizes (1, 3 and 9 patches wide: the multi-scale context of Amir et al.'s
log-binning, pooled without its spatial layout so that it does not change with small rotations):
- colour: mean and standard deviation of CIE Lab (L/100, a/100, b/100; chroma weighted up so that shading,
  which changes L, matters less than hue);
- gradient: a histogram of unsigned gradient orientation (8 bins, soft-assigned, weighted by the gradient
  magnitude of L), as a share of the window's total plus the window's mean gradient magnitude (texture energy).
Each scale's block is weighted, the whole vector is L2-normalised.

Saliency from the image itself: the colour contrast of each patch to the image border (the distance of its
Lab colour to the border patches' colours, at the 30th percentile so that an object touching the border does
not cancel itself), plus a little of a smoothed spectral-residual map (Hou & Zhang 2007), min-max normalised.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import cv2
import numpy as np

from loss_slam_cli.encoder.base import DenseFeatures

ORIENTATION_BINS = 8


@dataclass(frozen=True)
class ClassicParams:
    load_size: int = 350  # smaller image side after resizing
    patch_size: int = 8
    stride: int = 4
    scales: tuple[int, ...] = (1, 3, 9)  # window widths in patches
    scale_weights: tuple[float, ...] = (1.0, 1.0, 1.0)
    chroma_weight: float = 2.0  # a, b relative to L
    std_weight: float = 1.0
    gradient_weight: float = 0.5
    border_percentile: float = 30.0
    spectral_weight: float = 0.25  # saliency = (1 - w) contrast + w spectral residual

    def __post_init__(self) -> None:
        if not 1 <= self.stride <= self.patch_size:
            raise ValueError(f"stride must be between 1 and the patch size {self.patch_size}")
        if len(self.scale_weights) != len(self.scales):
            raise ValueError("one weight per scale")


def resize_to_load_size(rgb: np.ndarray, load_size: int) -> np.ndarray:
    """Smaller side to `load_size`, aspect kept (area interpolation when shrinking)."""
    h, w = rgb.shape[:2]
    scale = load_size / min(h, w)
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    if size == (w, h):
        return rgb
    return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)


def grid_shape(height: int, width: int, patch: int, stride: int) -> tuple[int, int]:
    return 1 + (height - patch) // stride, 1 + (width - patch) // stride


def _window_means(maps: np.ndarray, window: int, centres_y: np.ndarray, centres_x: np.ndarray) -> np.ndarray:
    """Mean of each channel of maps (H, W, C) over a window x window box centred at each grid centre."""
    k = (window, window)
    pooled = cv2.boxFilter(maps, -1, k, normalize=True, borderType=cv2.BORDER_REFLECT)
    if pooled.ndim == 2:
        pooled = pooled[:, :, None]
    return pooled[np.ix_(centres_y, centres_x)]


def pixel_channels(rgb: np.ndarray, chroma_weight: float) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel: weighted Lab (H, W, 3) and gradient channels (H, W, bins + 1): soft orientation
    histogram weighted by magnitude, then the magnitude itself."""
    lab = cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab) / 100.0
    lab[:, :, 1:] *= chroma_weight
    L = lab[:, :, 0]
    gx = cv2.Sobel(L, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(L, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.sqrt(gx * gx + gy * gy)
    theta = np.mod(np.arctan2(gy, gx), np.pi) / np.pi * ORIENTATION_BINS  # unsigned, in bins
    lo = np.floor(theta).astype(np.int64) % ORIENTATION_BINS
    hi = (lo + 1) % ORIENTATION_BINS
    frac = (theta - np.floor(theta)).astype(np.float32)
    grad = np.zeros(L.shape + (ORIENTATION_BINS + 1,), dtype=np.float32)
    # lo != hi at every pixel, so each bin receives one share: writing it is adding it to zero
    np.put_along_axis(grad, lo[:, :, None], (mag * (1 - frac))[:, :, None], axis=2)
    np.put_along_axis(grad, hi[:, :, None], (mag * frac)[:, :, None], axis=2)
    grad[:, :, ORIENTATION_BINS] = mag
    return lab, grad


def spectral_residual(gray: np.ndarray, out_shape: tuple[int, int]) -> np.ndarray:
    """Hou & Zhang's spectral-residual saliency on a 64-px-wide copy, resized to out_shape (h, w)."""
    h, w = gray.shape
    small_w = 64
    small = cv2.resize(gray, (small_w, max(1, round(h * small_w / w))), interpolation=cv2.INTER_AREA)
    spectrum = np.fft.fft2(small)
    log_amp = np.log(np.abs(spectrum) + 1e-8)
    phase = np.angle(spectrum)
    residual = log_amp - cv2.blur(log_amp, (3, 3), borderType=cv2.BORDER_REPLICATE)
    sal = np.abs(np.fft.ifft2(np.exp(residual + 1j * phase))) ** 2
    sal = cv2.GaussianBlur(sal.astype(np.float32), (0, 0), 2.5)
    return cv2.resize(sal, (out_shape[1], out_shape[0]), interpolation=cv2.INTER_LINEAR)


def minmax(x: np.ndarray) -> np.ndarray:
    lo, hi = float(x.min()), float(x.max())
    return np.zeros_like(x) if hi - lo < 1e-12 else (x - lo) / (hi - lo)


@dataclass
class ClassicEncoder:
    params: ClassicParams = field(default_factory=ClassicParams)
    name: str = "classic"

    def describe(self) -> dict[str, Any]:
        d = asdict(self.params)
        d["name"] = self.name
        d["dtype"] = "float32"
        d["descriptor_dim"] = 15 * len(self.params.scales)
        d["scales"] = list(self.params.scales)
        d["scale_weights"] = list(self.params.scale_weights)
        return d

    def features(self, rgb: np.ndarray) -> DenseFeatures:
        p = self.params
        img = resize_to_load_size(np.ascontiguousarray(rgb[:, :, :3]), p.load_size)
        H, W = img.shape[:2]
        if H < p.patch_size or W < p.patch_size:
            raise ValueError(f"image {H}x{W} is smaller than one {p.patch_size}-px patch")
        gh, gw = grid_shape(H, W, p.patch_size, p.stride)
        cy = np.arange(gh) * p.stride + p.patch_size // 2
        cx = np.arange(gw) * p.stride + p.patch_size // 2
        lab, grad = pixel_channels(img, p.chroma_weight)
        lab_sq = lab * lab
        blocks = []
        colour_scale1 = None
        for scale, weight in zip(p.scales, p.scale_weights):
            win = p.patch_size * scale
            mean = _window_means(lab, win, cy, cx)
            var = np.maximum(_window_means(lab_sq, win, cy, cx) - mean * mean, 0.0)
            g = _window_means(grad, win, cy, cx)
            total = g[:, :, :ORIENTATION_BINS].sum(-1, keepdims=True)
            hist = g[:, :, :ORIENTATION_BINS] / np.maximum(total, 1e-6) - 1.0 / ORIENTATION_BINS
            energy = g[:, :, ORIENTATION_BINS:]
            block = np.concatenate(
                [mean - np.array([0.5, 0.0, 0.0], np.float32), p.std_weight * np.sqrt(var),
                 p.gradient_weight * hist * np.minimum(energy * 4.0, 1.0), p.gradient_weight * energy], axis=-1)
            blocks.append(weight * block)
            if colour_scale1 is None:
                colour_scale1 = mean
        desc = np.concatenate(blocks, axis=-1).astype(np.float32)
        desc /= np.maximum(np.linalg.norm(desc, axis=-1, keepdims=True), 1e-8)
        saliency = self.saliency(img, colour_scale1, (gh, gw))
        return DenseFeatures(desc, saliency.astype(np.float32), (H, W), p.patch_size, p.stride)

    def saliency(self, img: np.ndarray, colour: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
        p = self.params
        border = np.concatenate([colour[0], colour[-1], colour[1:-1, 0], colour[1:-1, -1]])
        # distance of every cell to every border cell, in Lab; the percentile ignores a minority of border cells
        flat, border = colour.reshape(-1, 3), np.ascontiguousarray(border[::2].T)
        # squared distances summed channel by channel (the same float32 additions as a sum over the last axis,
        # without its (cells, border, 3) temporary); the percentile runs along the border axis of a
        # (border, cells) view, which numpy's percentile needs first and would otherwise copy into place
        d2 = np.square(flat[:, 0:1] - border[0])
        d2 += np.square(flat[:, 1:2] - border[1])
        d2 += np.square(flat[:, 2:3] - border[2])
        contrast = np.sqrt(np.percentile(d2.T, p.border_percentile, axis=0, overwrite_input=True)).reshape(grid)
        gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
        spectral = minmax(spectral_residual(gray, grid))
        contrast = minmax(contrast)
        w = p.spectral_weight
        return minmax((1.0 - w) * contrast + w * spectral)


# chosen by bench/encoder.py (bench/results/encoder.json)
CLASSIC_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"load_size": 350, "stride": 4},
    "fast": {"load_size": 240, "stride": 8},
}


def build_classic(cfg: Any) -> ClassicEncoder:
    from loss_slam_cli.errors import UsageError

    if cfg.load_size < 8 or not 1 <= cfg.stride <= ClassicParams.patch_size:
        raise UsageError(f"classic: load size must be >= 8 and stride 1..{ClassicParams.patch_size}")
    if cfg.device != "cpu":
        import logging

        logging.getLogger(__name__).warning(f"the classic encoder runs on the CPU; --device {cfg.device} is not used by it")
    return ClassicEncoder(ClassicParams(load_size=cfg.load_size, stride=cfg.stride))


def _register() -> None:
    from loss_slam_cli.encoder.registry import register_encoder

    register_encoder("classic", build_classic, presets=CLASSIC_PRESETS,
                     summary="hand-made colour + gradient statistics, no learning (cheap, offline)")


_register()
