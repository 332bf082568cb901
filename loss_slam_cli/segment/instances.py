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

from loss_slam_cli.segment.resample import resize_nearest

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
    dropped_duplicate: int = 0

    def add(self, other: "ComponentCounts") -> None:
        self.kept += other.kept
        self.dropped_small += other.dropped_small
        self.dropped_border += other.dropped_border
        self.dropped_duplicate += other.dropped_duplicate


def erode(mask: np.ndarray, kernel: int) -> np.ndarray:
    """Binary erosion by a kernel x kernel square (OpenCV: the image border does not erode)."""
    import cv2

    if kernel <= 1:
        return mask.astype(bool)
    out = cv2.erode(mask.astype(np.uint8), np.ones((kernel, kernel), np.uint8))
    return out.astype(bool)


def grabcut_init(mask: np.ndarray, erosion_kernel: int, unsure: np.ndarray | None = None) -> np.ndarray:
    """The GrabCut label image for a cluster mask: PR_FGD everywhere, BGD on erode(~mask), FGD on erode(mask).
    `unsure` (optional, same shape): pixels that are never background seeds (BGD on erode(~(mask | unsure)))."""
    import cv2

    init = np.full(mask.shape, cv2.GC_PR_FGD, np.uint8)
    init[erode(~(mask if unsure is None else mask | unsure), erosion_kernel)] = cv2.GC_BGD
    init[erode(mask, erosion_kernel)] = cv2.GC_FGD
    return init


def grabcut_refine(
    image: np.ndarray,
    mask: np.ndarray,
    erosion_kernel: int,
    iterations: int,
    seed: int,
    roi_margin: int = 0,
    max_pixels: int = 0,
    unsure: np.ndarray | None = None,
) -> np.ndarray:
    """GrabCut-refined foreground (bool, image size) of a cluster mask. `image`: HxWx3 uint8 at the mask's size.

    roi_margin > 0 runs GrabCut only on the mask's bounding box grown by that many pixels (everything
    outside is background): faster, and the colour models see local background only. 0 = whole image.
    max_pixels > 0 (with a region only) runs GrabCut on the region shrunk to at most that many pixels
    (area-averaged colours, nearest seeds, erosion kernel scaled alike); the result is resampled back
    bilinearly and the full-resolution seeds are re-imposed (FGD stays foreground, BGD background).
    With fewer than 5 background or foreground seeds GrabCut cannot fit its colour models; the
    initialisation (FGD | PR_FGD) is returned unrefined.
    """
    import cv2

    if iterations <= 0 or not mask.any() or roi_margin <= 0:
        return _whole_image_grabcut(image, mask, erosion_kernel, iterations, seed, unsure)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    height, width = mask.shape
    y0, y1 = max(int(rows[0]) - roi_margin, 0), min(int(rows[-1]) + 1 + roi_margin, height)
    x0, x1 = max(int(cols[0]) - roi_margin, 0), min(int(cols[-1]) + 1 + roi_margin, width)
    core = _region_init(mask, unsure, erosion_kernel, (y0, y1, x0, x1))
    scale = 1.0
    if max_pixels > 0 and (y1 - y0) * (x1 - x0) > max_pixels:
        scale = float(np.sqrt(max_pixels / ((y1 - y0) * (x1 - x0))))
    if scale == 1.0:
        labels = core.copy()
        crop = np.ascontiguousarray(image[y0:y1, x0:x1])
    else:
        shape = (max(int(round((y1 - y0) * scale)), 1), max(int(round((x1 - x0) * scale)), 1))
        crop = cv2.resize(image[y0:y1, x0:x1], (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
        small = resize_nearest(mask[y0:y1, x0:x1], shape)
        small_unsure = None if unsure is None else resize_nearest(unsure[y0:y1, x0:x1], shape)
        labels = grabcut_init(small, max(int(round(erosion_kernel * scale)), 1), small_unsure)
    if not _grabcut(crop, labels, iterations, seed):
        return _whole_image_grabcut(image, mask, erosion_kernel, 0, seed, unsure)
    fg = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
    if scale != 1.0:
        up = cv2.resize(fg.astype(np.uint8) * 255, (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR)
        fg = ((up >= 128) | (core == cv2.GC_FGD)) & (core != cv2.GC_BGD)
    out = np.zeros(mask.shape, bool)
    out[y0:y1, x0:x1] = fg
    return out


def _region_init(mask: np.ndarray, unsure: np.ndarray | None, erosion_kernel: int, region) -> np.ndarray:
    """grabcut_init(mask, erosion_kernel, unsure)[y0:y1, x0:x1], computed on the region grown by the kernel
    only: erosion there is the whole image's (it looks at most kernel // 2 pixels away)."""
    y0, y1, x0, x1 = region
    wy0, wx0 = max(y0 - erosion_kernel, 0), max(x0 - erosion_kernel, 0)
    wy1, wx1 = min(y1 + erosion_kernel, mask.shape[0]), min(x1 + erosion_kernel, mask.shape[1])
    window = (slice(wy0, wy1), slice(wx0, wx1))
    init = grabcut_init(mask[window], erosion_kernel, None if unsure is None else unsure[window])
    return np.ascontiguousarray(init[y0 - wy0:y1 - wy0, x0 - wx0:x1 - wx0])


def _whole_image_grabcut(image, mask, erosion_kernel: int, iterations: int, seed: int, unsure) -> np.ndarray:
    """GrabCut on the whole image at its size (the authors'); the initialisation's FGD | PR_FGD when it
    cannot run (no iterations, an empty mask, too few seeds)."""
    import cv2

    init = grabcut_init(mask, erosion_kernel, unsure)
    if iterations > 0 and mask.any():
        _grabcut(image, init, iterations, seed)  # in place; untouched when it cannot run
    return (init == cv2.GC_FGD) | (init == cv2.GC_PR_FGD)


def _grabcut(image: np.ndarray, labels: np.ndarray, iterations: int, seed: int) -> bool:
    """Run GrabCut in place on `labels` (GC_* values); False (labels untouched) when a colour model lacks seeds."""
    import cv2

    n_fg = int(np.count_nonzero((labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)))
    if n_fg < _GMM_COMPONENTS or labels.size - n_fg < _GMM_COMPONENTS:
        return False
    cv2.setRNGSeed(int(seed))  # GrabCut's GMM initialisation draws from OpenCV's RNG
    cv2.grabCut(np.ascontiguousarray(image), labels, None, np.zeros((1, 65), np.float64),
                np.zeros((1, 65), np.float64), int(iterations), cv2.GC_INIT_WITH_MASK)
    return True


def refine_clusters(
    image: np.ndarray,
    masks: list[np.ndarray],
    erosion_kernel: int,
    iterations: int,
    seed: int,
    roi_margin: int,
    max_pixels: int,
    min_candidate_area: int,
    unsure: list[np.ndarray | None],
    threads: int = 1,
    border_max_pixels: int = 0,
) -> list[np.ndarray]:
    """GrabCut per candidate of each cluster mask: each 4-connected component (at least `min_candidate_area`
    pixels) refined on its own region (unsure: one per mask, see grabcut_refine); per mask the union.
    roi_margin 0: one whole-image GrabCut per mask (the authors'). border_max_pixels > 0 (regions only): the
    working size of a candidate whose foreground seeds (FGD: the eroded candidate) touch the image border.
    GrabCut keeps its seeds, so that candidate's component touches the border and is dropped (the caller drops
    components on the border); what its result still decides is which neighbours join it and are dropped
    with it, and a coarse GrabCut tells that as well as a fine one (docs/segment.md, "GrabCut, session 7").
    The candidates of all masks run on `threads` threads, the largest regions first; each GrabCut seeds
    OpenCV's RNG of its own thread right before it runs (OpenCV's RNG is per thread), so the result does not
    depend on the thread count or the order."""
    # (which mask, the candidate: a component or the whole mask, its unsure pixels: regions only,
    # its working size in pixels for the threads' order, the working-size cap passed to grabcut_refine)
    tasks: list[tuple[int, np.ndarray, np.ndarray | None, int, int]] = []
    out = [np.zeros(m.shape, bool) for m in masks]
    for i, mask in enumerate(masks):
        if roi_margin <= 0:
            tasks.append((i, mask, None, mask.size, max_pixels))
            continue
        for component, area, box in components(mask):
            if area < min_candidate_area:
                continue
            pixels = max_pixels
            if border_max_pixels > 0 and seeds_touch_border(component, box, erosion_kernel):
                pixels = border_max_pixels
            size = (box[2] - box[0] + 2 * roi_margin) * (box[3] - box[1] + 2 * roi_margin)
            tasks.append((i, component, unsure[i], min(size, pixels or size), pixels))

    def run(task: tuple[int, np.ndarray, np.ndarray | None, int, int]) -> np.ndarray:
        _, candidate, candidate_unsure, _, pixels = task
        return grabcut_refine(image, candidate, erosion_kernel, iterations, seed, roi_margin, pixels, candidate_unsure)

    if threads > 1 and len(tasks) > 1:
        from concurrent.futures import ThreadPoolExecutor

        order = sorted(range(len(tasks)), key=lambda t: -tasks[t][3])  # the longest first: the threads end together
        refined: list[np.ndarray] = [np.empty(0)] * len(tasks)
        with ThreadPoolExecutor(min(threads, len(tasks))) as pool:
            for t, fg in zip(order, pool.map(run, [tasks[t] for t in order])):
                refined[t] = fg
    else:
        refined = [run(t) for t in tasks]
    for (i, *_), fg in zip(tasks, refined):
        out[i] |= fg
    return out


def seeds_touch_border(mask: np.ndarray, box: tuple[int, int, int, int], erosion_kernel: int) -> bool:
    """Does erode(mask, erosion_kernel), GrabCut's foreground seeds, touch the image border? box: the mask's
    [x0, y0, x1, y1); eroded on the box grown by the kernel only (erosion looks at most kernel // 2 away)."""
    height, width = mask.shape
    x0, y0, x1, y1 = box
    if x0 > 0 and y0 > 0 and x1 < width and y1 < height:
        return False
    wy0, wx0 = max(y0 - erosion_kernel, 0), max(x0 - erosion_kernel, 0)
    core = erode(mask[wy0:min(y1 + erosion_kernel, height), wx0:min(x1 + erosion_kernel, width)], erosion_kernel)
    top, left = wy0 == 0 and core[0].any(), wx0 == 0 and core[:, 0].any()
    bottom, right = y1 + erosion_kernel >= height and core[-1].any(), x1 + erosion_kernel >= width and core[:, -1].any()
    return bool(top or left or bottom or right)


def split_components(
    mask: np.ndarray, cluster: int, min_area: int, drop_border: bool
) -> tuple[list[Instance], ComponentCounts]:
    """4-connected components of `mask`, without those smaller than `min_area` or touching the border."""
    height, width = mask.shape
    counts = ComponentCounts()
    kept = []
    for component, area, (x0, y0, x1, y1) in components(mask):
        if area < min_area:
            counts.dropped_small += 1
            continue
        if drop_border and (x0 == 0 or y0 == 0 or x1 == width or y1 == height):
            counts.dropped_border += 1
            continue
        counts.kept += 1
        kept.append(Instance(mask=component, cluster=cluster, area=area, bbox=(x0, y0, x1, y1)))
    return kept, counts


def components(mask: np.ndarray) -> list[tuple[np.ndarray, int, tuple[int, int, int, int]]]:
    """The 4-connected components of a bool mask in OpenCV's label order (raster order of their first pixel):
    (component mask at the mask's size, area, bbox [x0, y0, x1, y1)). Labelled on the mask's bounding box
    only: the same components in the same order as on the whole image, at the cost of the box's size."""
    import cv2

    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return []
    y0, y1, x0, x1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    box = np.ascontiguousarray(mask[y0:y1, x0:x1], dtype=np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(box, connectivity=4)
    out = []
    for comp in range(1, n):  # 0 is the background
        x, y, w, h, area = (int(v) for v in stats[comp])
        full = np.zeros(mask.shape, bool)
        full[y0:y1, x0:x1] = labels == comp
        out.append((full, area, (x + x0, y + y0, x + x0 + w, y + y0 + h)))
    return out


def drop_duplicates(instances: list[Instance], max_iou: float) -> tuple[list[Instance], int]:
    """Without the instances that overlap a larger one by IoU >= max_iou (one object found from two of its
    clusters); the kept ones stay in their order. Returns (kept, number dropped)."""
    order = sorted(range(len(instances)), key=lambda i: -instances[i].area)  # stable: ties keep their order
    kept: list[int] = []
    for i in order:
        a = instances[i]
        if all(_iou(a, instances[j]) < max_iou for j in kept):
            kept.append(i)
    return [instances[i] for i in sorted(kept)], len(instances) - len(kept)


def _iou(a: Instance, b: Instance) -> float:
    x0, y0 = max(a.bbox[0], b.bbox[0]), max(a.bbox[1], b.bbox[1])
    x1, y1 = min(a.bbox[2], b.bbox[2]), min(a.bbox[3], b.bbox[3])
    if x0 >= x1 or y0 >= y1:
        return 0.0
    inter = int(np.count_nonzero(a.mask[y0:y1, x0:x1] & b.mask[y0:y1, x0:x1]))
    return inter / (a.area + b.area - inter)
