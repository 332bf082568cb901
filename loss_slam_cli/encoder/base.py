"""What every encoder gives `extract`: dense descriptors and a saliency map for one image."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


@dataclass
class DenseFeatures:
    """descriptors: gh x gw x D float32; saliency: gh x gw float32 in [0, 1];
    load_shape: (H, W) of the resized image the grid covers; patch_size, stride: pixels at load size."""

    descriptors: np.ndarray
    saliency: np.ndarray
    load_shape: tuple[int, int]
    patch_size: int
    stride: int


class Encoder(Protocol):
    name: str

    def describe(self) -> dict[str, Any]:
        """Everything that determines the output (for the feature-store manifest)."""
        ...

    def features(self, rgb: np.ndarray) -> DenseFeatures:
        """rgb: HxWx3 uint8 at the source resolution."""
        ...
