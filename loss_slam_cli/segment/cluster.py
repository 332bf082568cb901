"""Per-frame clustering of dense descriptors: FAISS k-means with the elbow rule.

The elbow rule, precisely. Descriptors are L2-normalised. For k = 1, 2, ... k_max a `faiss.Kmeans`
(niter, nredo, seed) is trained on every `train_every`-th descriptor (row-major grid order) and ALL
descriptors are assigned to their nearest centroid. SSD[k] is the sum over all descriptors of the squared
Euclidean distance to that centroid. The search stops at the first k >= 2 with SSD[k] > ratio * SSD[k-1]:

- pick "stop" (the paper preset, what the authors' code does: it keeps the model it has just trained)
  takes that k;
- pick "previous" takes k - 1, the last k that still lowered SSD by more than (1 - ratio).

If no k satisfies the test, k_max is taken. A k is never tried when the training set has fewer than k
vectors, and a perfect fit (SSD[k-1] ~ 0, float rounding) stops the search at k - 1: there is nothing
left to explain.

Cost: faiss 1.16 ends a run once it has converged (ClusteringParameters.early_stop_threshold), so `niter`
is only a cap (these small training sets converge in a few iterations); each of the `nredo` restarts
costs a full run, for every k tried.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loss_slam_cli.errors import UsageError

ELBOW_PICKS = ("stop", "previous")
# Mean squared distance (unit vectors) below which a fit is perfect: FAISS computes |x|^2 + |c|^2 - 2 x.c
# in float32, so identical vectors come out ~1e-6 apart; real descriptors are ~0.1 from their centroid.
_PERFECT_FIT = 1e-5


@dataclass
class Clustering:
    """labels: (N,) cluster id of every descriptor; centroids: (k, D) float32, L2-normalised;
    ssd: SSD[k] for every k tried (index 0 is k = 1)."""

    labels: np.ndarray
    centroids: np.ndarray
    ssd: list[float]

    @property
    def k(self) -> int:
        return int(self.centroids.shape[0])


def l2_normalise(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Unit vectors along `axis` (float32); zero vectors stay zero."""
    x = np.asarray(x, dtype=np.float32)
    norm = np.linalg.norm(x, axis=axis, keepdims=True)
    return x / np.maximum(norm, np.float32(1e-12))


def _kmeans(train: np.ndarray, everything: np.ndarray, k: int, niter: int, nredo: int, seed: int, gpu: bool = False):
    import faiss

    # min_points_per_centroid only controls a warning on stderr; everything else is faiss' default.
    km = faiss.Kmeans(train.shape[1], k, niter=niter, nredo=nredo, seed=seed, min_points_per_centroid=1, gpu=gpu)
    km.train(train)
    sq_dist, labels = km.index.search(everything, 1)
    return km.centroids.copy(), labels[:, 0].astype(np.int64), float(sq_dist.astype(np.float64).sum())


def kmeans_for(device: str):
    """The k-means the elbow search fits with: faiss on the CPU; on a GPU faiss' own where faiss has GPU
    support, else the torch one (device_kmeans.py)."""
    if device == "cpu":
        return _kmeans
    import faiss

    if getattr(faiss, "get_num_gpus", lambda: 0)() > 0:
        return lambda *args: _kmeans(*args, gpu=True)
    from loss_slam_cli.segment.device_kmeans import DeviceKMeans

    return DeviceKMeans(device)


def cluster_descriptors(
    descriptors: np.ndarray,
    *,
    k_max: int = 14,
    elbow_ratio: float = 0.975,
    elbow_pick: str = "stop",
    train_every: int = 10,
    niter: int = 300,
    nredo: int = 10,
    seed: int = 0,
    threads: int = 1,
    kmeans=_kmeans,
) -> Clustering:
    """Cluster (N, D) descriptors (normalised here) with the elbow rule described in the module docstring."""
    if elbow_pick not in ELBOW_PICKS:
        raise UsageError(f"elbow_pick must be one of {', '.join(ELBOW_PICKS)}, not '{elbow_pick}'")
    if k_max < 1 or train_every < 1 or niter < 1 or nredo < 1 or threads < 1:
        raise UsageError("k_max, train_every, niter, nredo and threads must all be >= 1")
    import faiss

    x = np.ascontiguousarray(l2_normalise(np.asarray(descriptors).reshape(len(descriptors), -1)))
    if len(x) == 0:
        return Clustering(labels=np.zeros(0, np.int64), centroids=np.zeros((0, x.shape[1]), np.float32), ssd=[])
    train = np.ascontiguousarray(x[::train_every])
    previous_threads = faiss.omp_get_max_threads()
    faiss.omp_set_num_threads(threads)  # fixed thread count: same inputs -> bit-identical centroids
    try:
        fits: list[tuple[np.ndarray, np.ndarray]] = []
        ssd: list[float] = []
        chosen = None
        for k in range(1, k_max + 1):
            if k > len(train) or (ssd and ssd[-1] <= _PERFECT_FIT * len(x)):
                chosen = k - 1
                break
            centroids, labels, s = kmeans(train, x, k, niter, nredo, seed)
            fits.append((centroids, labels))
            ssd.append(s)
            if k >= 2 and s > elbow_ratio * ssd[-2]:
                chosen = k if elbow_pick == "stop" else k - 1
                break
        if chosen is None:
            chosen = len(fits)
    finally:
        faiss.omp_set_num_threads(previous_threads)
    centroids, labels = fits[chosen - 1]
    return Clustering(labels=labels, centroids=l2_normalise(centroids), ssd=ssd)
