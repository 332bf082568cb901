"""From one salient cluster's mask to object instances: erosion, GrabCut, connected components, filters.

All of it happens at load size (the resolution the descriptor grid covers), as in the paper:
fg = erode(mask), bg = erode(~mask) with a k x k square; GrabCut is initialised with the mask
(PR_FGD everywhere, BGD on bg, FGD on fg) and run for a few iterations; FGD | PR_FGD is kept and split
into 4-connected components; components smaller than `min_area` pixels or touching the image border
are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# GrabCut fits a 5-component GMM to each of the foreground and background samples (OpenCV's fixed
# componentsCount); its k-means initialisation needs at least that many samples of each.
_GMM_COMPONENTS = 5


@dataclass
class Instance:
    """One connected component kept at load size. bbox = [x0, y0, x1, y1), pixels."""

    mask: np.ndarray
    cluster: int
    area: int
    bbox: tuple[int, int, int, int]


@dataclass
class ComponentCounts:
    kept: int = 0
    dropped_small: int = 0
    dropped_border: int = 0

    def add(self, other: "ComponentCounts") -> None:
        self.kept += other.kept
        self.dropped_small += other.dropped_small
        self.dropped_border += other.dropped_border


def erode(mask: np.ndarray, kernel: int) -> np.ndarray:
    """Binary erosion by a kernel x kernel square (OpenCV: the image border does not erode)."""
    import cv2

    if kernel <= 1:
        return mask.astype(bool)
    out = cv2.erode(mask.astype(np.uint8), np.ones((kernel, kernel), np.uint8))
    return out.astype(bool)


def grabcut_init(mask: np.ndarray, erosion_kernel: int) -> np.ndarray:
    """The GrabCut label image for a cluster mask: PR_FGD everywhere, BGD on erode(~mask), FGD on erode(mask)."""
    import cv2

    init = np.full(mask.shape, cv2.GC_PR_FGD, np.uint8)
    init[erode(~mask, erosion_kernel)] = cv2.GC_BGD
    init[erode(mask, erosion_kernel)] = cv2.GC_FGD
    return init


def grabcut_refine(
    image: np.ndarray, mask: np.ndarray, erosion_kernel: int, iterations: int, seed: int, roi_margin: int = 0
) -> np.ndarray:
    """GrabCut-refined foreground (bool, image size) of a cluster mask. `image`: HxWx3 uint8 at the mask's size.

    roi_margin > 0 runs GrabCut only on the mask's bounding box grown by that many pixels (everything
    outside is background): faster, and the colour models see local background only. 0 = whole image.
    With fewer than 5 background or foreground seeds GrabCut cannot fit its colour models; the
    initialisation (FGD | PR_FGD) is returned unrefined.
    """
    import cv2

    init = grabcut_init(mask, erosion_kernel)
    is_fg = (init == cv2.GC_FGD) | (init == cv2.GC_PR_FGD)
    if iterations <= 0 or not mask.any():
        return is_fg
    y0, y1, x0, x1 = 0, mask.shape[0], 0, mask.shape[1]
    if roi_margin > 0:
        ys, xs = np.nonzero(mask)
        y0, y1 = max(int(ys.min()) - roi_margin, 0), min(int(ys.max()) + 1 + roi_margin, mask.shape[0])
        x0, x1 = max(int(xs.min()) - roi_margin, 0), min(int(xs.max()) + 1 + roi_margin, mask.shape[1])
    labels = np.ascontiguousarray(init[y0:y1, x0:x1])
    n_fg = int(np.count_nonzero(is_fg[y0:y1, x0:x1]))
    if n_fg < _GMM_COMPONENTS or labels.size - n_fg < _GMM_COMPONENTS:
        return is_fg
    cv2.setRNGSeed(int(seed))  # GrabCut's GMM initialisation draws from OpenCV's RNG
    cv2.grabCut(
        np.ascontiguousarray(image[y0:y1, x0:x1]),
        labels,
        None,
        np.zeros((1, 65), np.float64),
        np.zeros((1, 65), np.float64),
        int(iterations),
        cv2.GC_INIT_WITH_MASK,
    )
    out = np.zeros(mask.shape, bool)
    out[y0:y1, x0:x1] = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
    return out


def split_components(
    mask: np.ndarray, cluster: int, min_area: int, drop_border: bool
) -> tuple[list[Instance], ComponentCounts]:
    """4-connected components of `mask`, without those smaller than `min_area` or touching the border."""
    import cv2

    n, label_image, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=4)
    height, width = mask.shape
    counts = ComponentCounts()
    kept = []
    for comp in range(1, n):  # 0 is the background
        x, y, w, h, area = (int(v) for v in stats[comp])
        if area < min_area:
            counts.dropped_small += 1
            continue
        if drop_border and (x == 0 or y == 0 or x + w == width or y + h == height):
            counts.dropped_border += 1
            continue
        counts.kept += 1
        kept.append(Instance(mask=label_image == comp, cluster=cluster, area=area, bbox=(x, y, x + w, y + h)))
    return kept, counts
