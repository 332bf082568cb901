"""Pixel geometry between the descriptor grid, the load-size image and the source image.

Pixel (x, y) covers [x, x+1) x [y, y+1), its centre is (x + 0.5, y + 0.5). Descriptor (i, j) covers the
load-size pixels [i*stride, i*stride + patch) x [j*stride, j*stride + patch) (see encoder/store.py), so
its centre is at (j*stride + patch/2, i*stride + patch/2). Every "nearest" resampling here maps pixel
centres to pixel centres, so a mask keeps its place when it changes resolution.
"""

from __future__ import annotations

import numpy as np


def _nearest_grid_index(n_pixels: int, n_cells: int, patch: int, stride: int) -> np.ndarray:
    centres = np.arange(n_pixels, dtype=np.float64) + 0.5
    idx = np.floor((centres - patch / 2.0) / stride + 0.5).astype(np.int64)
    return np.clip(idx, 0, n_cells - 1)


def grid_to_image(grid: np.ndarray, load_shape: tuple[int, int], patch_size: int, stride: int) -> np.ndarray:
    """(gh, gw) grid values -> (H, W) image at load size: each pixel takes the value of the descriptor
    whose patch centre is nearest (pixels past the last patch take the last one)."""
    gh, gw = grid.shape[:2]
    rows = _nearest_grid_index(load_shape[0], gh, patch_size, stride)
    cols = _nearest_grid_index(load_shape[1], gw, patch_size, stride)
    return grid[np.ix_(rows, cols)]


def nearest_index(n_dst: int, n_src: int) -> np.ndarray:
    """Source index of each of n_dst cells (nearest, centre to centre); non-decreasing."""
    idx = np.floor((np.arange(n_dst, dtype=np.float64) + 0.5) * (n_src / n_dst)).astype(np.int64)
    return np.clip(idx, 0, n_src - 1)


def resize_nearest(image: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of an (H, W[, C]) array to `shape` = (H', W'), centre to centre."""
    if image.shape[:2] == tuple(shape):
        return image
    rows = nearest_index(shape[0], image.shape[0])
    cols = nearest_index(shape[1], image.shape[1])
    return image[np.ix_(rows, cols)]


def resize_nearest_window(part: np.ndarray, shape: tuple[int, int], full_shape: tuple[int, int],
                          origin: tuple[int, int]) -> tuple[np.ndarray, int, int]:
    """resize_nearest(full, shape) for a mask `full` (full_shape) that is zero outside `part` (its window at
    `origin`), computed on the target rows and columns that map into `part`'s set pixels only: the same
    pixels, at the cost of the object's size rather than the image's. Returns (window, row0, col0): the
    target is zero outside window's rectangle at (row0, col0)."""
    rows_any, cols_any = np.flatnonzero(part.any(axis=1)), np.flatnonzero(part.any(axis=0))
    if rows_any.size == 0:
        return np.zeros((0, 0), bool), 0, 0
    rows = nearest_index(shape[0], full_shape[0])
    cols = nearest_index(shape[1], full_shape[1])
    r0 = np.searchsorted(rows, rows_any[0] + origin[0])
    r1 = np.searchsorted(rows, rows_any[-1] + origin[0], side="right")
    c0 = np.searchsorted(cols, cols_any[0] + origin[1])
    c1 = np.searchsorted(cols, cols_any[-1] + origin[1], side="right")
    return part[np.ix_(rows[r0:r1] - origin[0], cols[c0:c1] - origin[1])], int(r0), int(c0)


def resize_rgb(rgb: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The colour image at `shape` = (H', W') for GrabCut: area averaging when shrinking, bilinear otherwise."""
    import cv2

    if rgb.shape[:2] == tuple(shape):
        return np.ascontiguousarray(rgb)
    shrink = shape[0] < rgb.shape[0] and shape[1] < rgb.shape[1]
    out = cv2.resize(rgb, (shape[1], shape[0]), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return np.ascontiguousarray(out)
