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

import math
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


def _window_means(maps: np.ndarray, window: int, rows: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Mean of each channel of maps (H, W, C) over a window x window box centred at each grid centre
    (rows: np.ix_ of the centres' rows and columns).

    One multi-channel call on purpose: OpenCV's single-channel path sums in another order, and its means
    differ from these in the last bit at some pixels."""
    pooled = cv2.boxFilter(maps, -1, (window, window), normalize=True, borderType=cv2.BORDER_REFLECT)
    if pooled.ndim == 2:
        pooled = pooled[:, :, None]
    return pooled[rows]


def unsigned_angle(theta: np.ndarray) -> np.ndarray:
    """np.mod(theta, np.pi) of float32 angles from arctan2 (in [-pi, pi] as float32), to the bit and in place:
    numpy's float remainder is fmod, which is exact and returns theta itself below pi, plus pi where that is
    negative, and +0 where it is zero (at -pi, pi and -0). Checked against np.mod on every float32 in
    [-pi, pi] (2.2e9 values, bitwise) with numpy 2.4."""
    pi = np.float32(np.pi)
    theta[(theta == pi) | (theta == 0)] = 0.0
    np.add(theta, pi, out=theta, where=theta < 0)
    return theta


def pixel_channels(rgb: np.ndarray, chroma_weight: float) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel: weighted Lab (H, W, 3) and gradient channels (H, W, bins + 1): soft orientation
    histogram weighted by magnitude, then the magnitude itself."""
    img = rgb.astype(np.float32)
    img /= 255.0
    lab = cv2.cvtColor(img, cv2.COLOR_RGB2Lab)
    lab /= 100.0
    lab *= np.array([1.0, chroma_weight, chroma_weight], np.float32)  # L times 1: unchanged
    L = np.ascontiguousarray(lab[:, :, 0])
    gx = cv2.Sobel(L, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(L, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.sqrt(gx * gx + gy * gy)
    theta = unsigned_angle(np.arctan2(gy, gx))
    theta /= np.pi
    theta *= ORIENTATION_BINS  # in bins
    floor = np.floor(theta)
    frac = theta - floor
    lo = floor.astype(np.int32)
    lo &= ORIENTATION_BINS - 1  # % bins (a power of two)
    hi = lo + 1
    hi &= ORIENTATION_BINS - 1
    grad = np.zeros(L.shape + (ORIENTATION_BINS + 1,), dtype=np.float32)
    # lo != hi at every pixel, so each bin receives one share: writing it is adding it to zero
    pixel = np.arange(0, grad.size, ORIENTATION_BINS + 1).reshape(L.shape)
    flat = grad.reshape(-1)
    flat[pixel + lo] = mag * (1 - frac)
    flat[pixel + hi] = mag * frac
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
        centres = np.ix_(cy, cx)
        lab, grad = pixel_channels(img, p.chroma_weight)
        lab_sq = lab * lab
        hist_end = 6 + ORIENTATION_BINS  # per scale: Lab mean (3), Lab std (3), histogram, gradient energy (1)
        block_dim = hist_end + 1
        desc = np.empty((gh, gw, block_dim * len(p.scales)), np.float32)
        colour_scale1 = None
        for i, (scale, weight) in enumerate(zip(p.scales, p.scale_weights)):
            win = p.patch_size * scale
            mean = _window_means(lab, win, centres)
            var = np.maximum(_window_means(lab_sq, win, centres) - mean * mean, 0.0)
            g = _window_means(grad, win, centres)
            total = g[:, :, :ORIENTATION_BINS].sum(-1, keepdims=True)
            hist = g[:, :, :ORIENTATION_BINS] / np.maximum(total, 1e-6) - 1.0 / ORIENTATION_BINS
            energy = g[:, :, ORIENTATION_BINS:]
            # written in place, the same float32 operations as concatenating the parts and scaling the block
            block = desc[:, :, i * block_dim:(i + 1) * block_dim]
            np.subtract(mean, np.array([0.5, 0.0, 0.0], np.float32), out=block[:, :, 0:3])
            np.multiply(p.std_weight, np.sqrt(var), out=block[:, :, 3:6])
            np.multiply(p.gradient_weight * hist, np.minimum(energy * 4.0, 1.0), out=block[:, :, 6:hist_end])
            np.multiply(p.gradient_weight, energy, out=block[:, :, hist_end:block_dim])
            block *= weight
            if colour_scale1 is None:
                colour_scale1 = mean
        desc /= np.maximum(np.linalg.norm(desc, axis=-1, keepdims=True), 1e-8)
        saliency = self.saliency(img, colour_scale1, (gh, gw))
        return DenseFeatures(desc, saliency.astype(np.float32), (H, W), p.patch_size, p.stride)

    def saliency(self, img: np.ndarray, colour: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
        p = self.params
        border = np.concatenate([colour[0], colour[-1], colour[1:-1, 0], colour[1:-1, -1]])
        # distance of every cell to every border cell, in Lab; the percentile ignores a minority of border cells
        contrast = np.sqrt(border_contrast(colour.reshape(-1, 3), border[::2], p.border_percentile)).reshape(grid)
        gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
        spectral = minmax(spectral_residual(gray, grid))
        contrast = minmax(contrast)
        w = p.spectral_weight
        return minmax((1.0 - w) * contrast + w * spectral)


def border_contrast(cells: np.ndarray, border: np.ndarray, percentile: float, chunk: int = 1024) -> np.ndarray:
    """Per cell (N, 3): the `percentile` of its squared distances to the border colours (B, 3), float32, equal
    to the bit to np.percentile(d2, percentile, axis=1) (method linear, a float percentile) of the (N, B)
    squared distances summed channel by channel.

    Cheaper than np.percentile, which partitions every row at four places (first, last and the two
    neighbours of the percentile): one partition at the lower neighbour, the upper one is the least value
    above it, then numpy's own interpolation (the same float32 operations, a weak float weight). Cells go
    in chunks whose distances stay in the cache."""
    n = len(border)
    virtual = (n - 1) * (percentile / 100)
    lower = min(math.floor(virtual), n - 1)
    gamma = virtual - lower
    border = np.ascontiguousarray(border.T)
    out = np.empty(len(cells), np.float32)
    for start in range(0, len(cells), chunk):
        c = cells[start:start + chunk]
        d2 = np.square(c[:, 0:1] - border[0])
        d2 += np.square(c[:, 1:2] - border[1])
        d2 += np.square(c[:, 2:3] - border[2])
        d2.partition(lower, axis=1)
        a = d2[:, lower]
        if lower == n - 1:
            out[start:start + chunk] = a
            continue
        b = d2[:, lower + 1:].min(axis=1)
        diff = b - a
        out[start:start + chunk] = b - diff * (1 - gamma) if gamma >= 0.5 else a + diff * gamma
    return out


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
