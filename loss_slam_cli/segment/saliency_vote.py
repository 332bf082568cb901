"""Which clusters are objects: the saliency vote.

A cluster is salient when the mean saliency of its descriptors exceeds the threshold (paper: 0.11;
with a single image this is the authors' "85 % of one vote"). Clusters without any descriptor (k-means
can leave one empty) are never salient.
"""

from __future__ import annotations

import numpy as np


def cluster_saliency(labels: np.ndarray, saliency: np.ndarray, k: int) -> np.ndarray:
    """(k,) mean saliency per cluster; NaN for an empty cluster. labels and saliency: same shape."""
    labels = np.asarray(labels).ravel()
    sal = np.asarray(saliency, dtype=np.float64).ravel()
    counts = np.bincount(labels, minlength=k).astype(np.float64)
    sums = np.bincount(labels, weights=sal, minlength=k)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / np.maximum(counts, 1.0), np.nan)


def salient_clusters(mean_saliency: np.ndarray, threshold: float) -> list[int]:
    """Ids of the clusters whose mean saliency is above `threshold`, ascending."""
    m = np.nan_to_num(np.asarray(mean_saliency, dtype=np.float64), nan=-np.inf)
    return [int(c) for c in np.flatnonzero(m > threshold)]
