"""k-means of one frame's descriptors on a torch device (`--device cuda`): the same contract as cluster._kmeans.

Used where faiss has no GPU support (with it, cluster.py runs faiss' own GPU k-means). The descriptors go to
the device once per frame; every fit of the elbow search (each k, each restart) and the assignment of all
descriptors run there, and only the k centroids, the labels and the SSD come back. The algorithm is faiss':
a training set larger than k * 256 is subsampled as faiss does it; each restart starts from the k training
vectors faiss starts from (its rand_perm and seeds: the elbow search is sensitive to which local minimum a
fit of a small k settles in, so the starts must be faiss'); Lloyd iterations, at most `niter`, end once the
objective stops falling; an empty cluster takes over the training vector farthest from its centroid; the
restart with the lowest objective is kept. Centroids differ from faiss' in the last digits; the elbow rule
that uses them is cluster.py's, unchanged.
"""

from __future__ import annotations

import numpy as np

from loss_slam_cli.errors import UsageError

_CONVERGED = 1e-6  # relative objective decrease that ends a restart
MAX_POINTS_PER_CENTROID = 256  # faiss' default: a larger training set is subsampled to k * this


def _squared_distances(x, centroids):
    import torch

    d = (x * x).sum(1, keepdim=True) - 2.0 * x @ centroids.T + (centroids * centroids).sum(1)[None, :]
    return torch.clamp_min(d, 0.0)


def _faiss_perm(n: int, seed: int) -> np.ndarray:
    import faiss

    perm = np.empty(n, dtype=np.int32)
    faiss.rand_perm(faiss.swig_ptr(perm), n, seed)
    return perm.astype(np.int64)


def _faiss_training_rows(n: int, k: int, seed: int) -> np.ndarray | None:
    """The rows faiss' Clustering::train keeps of a training set of n (None: all of them)."""
    return _faiss_perm(n, seed)[: k * MAX_POINTS_PER_CENTROID] if n > k * MAX_POINTS_PER_CENTROID else None


def _faiss_seeds(n: int, k: int, seed: int, redo: int) -> np.ndarray:
    """The training vectors faiss starts restart `redo` from (its own rand_perm and seeds)."""
    return _faiss_perm(n, seed + 1 + redo * 15486557)[:k]


def _lloyd(train, init, niter: int):
    import torch

    c = init.clone()
    previous = None
    for _ in range(niter):
        dist, labels = _squared_distances(train, c).min(1)
        objective = float(dist.double().sum())
        counts = torch.bincount(labels, minlength=len(c))
        sums = torch.zeros_like(c).index_add_(0, labels, train)
        c = torch.where(counts[:, None] > 0, sums / counts.clamp_min(1)[:, None].to(c.dtype), c)
        for j in torch.nonzero(counts == 0).flatten().tolist():  # empty: the farthest vector becomes its centroid
            far = int(torch.argmax(dist))
            c[j] = train[far]
            dist[far] = 0.0
        if previous is not None and previous - objective <= _CONVERGED * max(previous, 1e-30):
            break
        previous = objective
    dist = _squared_distances(train, c).min(1).values
    return c, float(dist.double().sum())


class DeviceKMeans:
    """cluster._kmeans' signature on `device`; the arrays of one frame are uploaded once for all its fits."""

    def __init__(self, device: str):
        import torch

        if device.startswith("cuda") and not torch.cuda.is_available():  # e.g. a run recorded on another machine
            raise UsageError(f"[segment] device {device}: CUDA is not available here; use device = \"cpu\"")
        self.device = device
        self._uploaded: dict[int, tuple[np.ndarray, object]] = {}

    def _on_device(self, x: np.ndarray):
        import torch

        held = self._uploaded.get(id(x))
        if held is None or held[0] is not x:
            if len(self._uploaded) >= 2:  # this frame's training set and all its descriptors
                self._uploaded.clear()
            held = (x, torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)).to(self.device))
            self._uploaded[id(x)] = held
        return held[1]

    def __call__(self, train: np.ndarray, everything: np.ndarray, k: int, niter: int, nredo: int,
                 seed: int, pool=None) -> tuple[np.ndarray, np.ndarray, float]:
        """(centroids (k, D) float32, labels (N,) int64, SSD of all descriptors) for k clusters of `train`;
        the restarts run one after another on the device (`pool`, the CPU path's threads, is not used)."""
        import torch

        x_train, x_all = self._on_device(train), self._on_device(everything)
        rows = _faiss_training_rows(len(train), k, int(seed))
        if rows is not None:
            x_train = x_train[torch.from_numpy(rows).to(self.device)]
        best = None
        for redo in range(nredo):
            start = torch.from_numpy(_faiss_seeds(len(x_train), k, int(seed), redo)).to(self.device)
            centroids, objective = _lloyd(x_train, x_train[start], niter)
            if best is None or objective < best[1]:
                best = (centroids, objective)
        dist, labels = _squared_distances(x_all, best[0]).min(1)
        return (best[0].cpu().numpy().astype(np.float32), labels.cpu().numpy().astype(np.int64),
                float(dist.double().sum().cpu()))
