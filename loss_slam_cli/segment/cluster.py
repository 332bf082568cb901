"""Per-frame clustering of dense descriptors: FAISS k-means with the elbow rule.

The elbow rule, precisely. Descriptors are L2-normalised. For k = 1, 2, ... k_max a `faiss.Kmeans`
(niter, nredo, seed) is trained on every `train_every`-th descriptor (row-major grid order; with `train_min`,
on every s-th, s = min(train_every, N // train_min) >= 1, so that at least train_min of the N descriptors train
it, or all of them) and ALL descriptors are assigned to their nearest centroid. SSD[k] is the sum over all
descriptors of the squared Euclidean distance to that centroid. The search stops at the first k >= 2 with
SSD[k] > ratio * SSD[k-1]:

- pick "stop" (the paper preset, what the authors' code does: it keeps the model it has just trained)
  takes that k;
- pick "previous" takes k - 1, the last k that still lowered SSD by more than (1 - ratio).

If no k satisfies the test, k_max is taken. A k is never tried when the training set has fewer than k
vectors, and a perfect fit (SSD[k-1] ~ 0, float rounding) stops the search at k - 1: there is nothing
left to explain.

Cost: faiss 1.16 ends a run once it has converged, so `niter` is only a cap (these small training sets
converge in 10-25 iterations); each of the `nredo` restarts costs a full run, for every k tried. Almost all
of a run is faiss' nearest-centroid search, one distance per (training vector, centroid) pair. The trainings
run faiss' own distance loop (fvec_L2sqr; BLAS's top-1 scan is scalar below 16 centroids) on the training
vectors zero-padded to a multiple of 16 floats, whole AVX-512 registers (45 classic dimensions -> 48): the same
squared distances up to float rounding, ~0.8x the k-means CPU time of BLAS distances on the 45 dimensions, and
the same k on every benchmark and dev frame measured (docs/segment.md, "k-means cost, session 6"). The
assignment of all descriptors (labels, SSD) is BLAS on the vectors as they are.

Restarts in parallel, same result: faiss' restart r of a `nredo` run is a one-restart run seeded
seed + r * 15486557, and the best (lowest final objective, the first on a tie) is kept. When faiss does not
subsample the training set (k * max_points_per_centroid >= its size) the restarts are run here as one-restart
runs on `threads` threads, each on one OpenMP thread, and the same best is kept: the centroids are bit-identical
to faiss' own nredo loop, whatever the thread count (tests/test_segment_cluster.py). Smaller k, which faiss
subsamples (k * max_points_per_centroid rows in the order of its rand_perm drawn from the seed), are subsampled
here the same way first, then run as the others.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from loss_slam_cli.errors import UsageError

ELBOW_PICKS = ("stop", "previous")
# Mean squared distance (unit vectors) below which a fit is perfect: FAISS computes |x|^2 + |c|^2 - 2 x.c
# in float32, so identical vectors come out ~1e-6 apart; real descriptors are ~0.1 from their centroid.
_PERFECT_FIT = 1e-5
_PAD_TO = 16  # floats: faiss' AVX-512 distance loop takes 16 at a time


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


def padded_width(dim: int, multiple: int = _PAD_TO) -> int:
    """dim rounded up to a multiple of `multiple`."""
    return -(-dim // multiple) * multiple


def zero_padded(x: np.ndarray, multiple: int = _PAD_TO) -> np.ndarray:
    """(N, D) as C-contiguous float32 with zero columns appended up to a multiple of `multiple`."""
    out = np.zeros((len(x), padded_width(x.shape[1], multiple)), np.float32)
    out[:, : x.shape[1]] = x
    return out


_REDO_SEED_STEP = 15486557  # faiss Clustering: restart r draws its initial centroids with seed + 1 + r * this
_MAX_POINTS_PER_CENTROID = 256  # faiss' default: larger training sets are subsampled to k * this


def _train(train: np.ndarray, k: int, niter: int, nredo: int, seed: int) -> tuple[np.ndarray, float]:
    """One faiss training on this thread's single OpenMP thread: (centroids (k, D), final objective)."""
    import faiss

    faiss.omp_set_num_threads(1)  # per thread: worker threads start at the machine's core count
    clus = faiss.Clustering(train.shape[1], k)
    clus.niter, clus.nredo, clus.seed = niter, nredo, seed
    clus.min_points_per_centroid = 1  # only controls a warning on stderr; everything else is faiss' default
    clus.max_points_per_centroid = _MAX_POINTS_PER_CENTROID
    clus.train(train, faiss.IndexFlatL2(train.shape[1]))
    stats = clus.iteration_stats
    return faiss.vector_to_array(clus.centroids).reshape(k, -1), float(stats.at(stats.size() - 1).obj)


def blas_threshold(train: np.ndarray) -> int:
    """faiss' distance_compute_blas_threshold for this (N, D) training set. faiss 1.16 computes distances with
    BLAS when queries x dimensions reach it (measured): its own loop for the trainings (N padded vectors or a
    subsample), BLAS for the assignment of all descriptors (train_every x as many queries)."""
    return len(train) * padded_width(train.shape[1]) + 1


class _ProcessWideSetting:
    """A process-wide faiss setting held at one value while any clustering needs it: frames clustered at once on
    several threads share it (one value at a time; a frame that needs another waits), and the value it had
    before comes back when the last one is done."""

    def __init__(self, name: str):
        self._name = name
        self._cv = threading.Condition()
        self._holders = 0
        self._value: int | None = None
        self._before: int | None = None

    @contextmanager
    def holding(self, value: int) -> Iterator[None]:
        import faiss

        with self._cv:
            while self._holders and self._value != value:
                self._cv.wait()
            if not self._holders:
                self._before, self._value = getattr(faiss.cvar, self._name), value
                setattr(faiss.cvar, self._name, value)
            self._holders += 1
        try:
            yield
        finally:
            with self._cv:
                self._holders -= 1
                if not self._holders:
                    setattr(faiss.cvar, self._name, self._before)
                    self._cv.notify_all()


_BLAS_THRESHOLD = _ProcessWideSetting("distance_compute_blas_threshold")


def _faiss_subsample(train: np.ndarray, k: int, seed: int) -> np.ndarray:
    """The training vectors faiss' Clustering keeps for k centroids: all of them, or, above k *
    max_points_per_centroid, that many rows in the order of its rand_perm(len(train), seed)."""
    import faiss

    keep = k * _MAX_POINTS_PER_CENTROID
    if len(train) <= keep:
        return train
    perm = np.empty(len(train), np.int32)
    faiss.rand_perm(faiss.swig_ptr(perm), len(train), seed)
    return np.ascontiguousarray(train[perm[:keep]])


def _kmeans(train: np.ndarray, everything: np.ndarray, k: int, niter: int, nredo: int, seed: int, pool):
    """faiss k-means with nredo restarts (in `pool` when given, subsampled first as faiss subsamples) on the
    zero-padded training vectors, then every descriptor's nearest centroid: (centroids, labels, SSD)."""
    import faiss

    padded = zero_padded(train)
    if pool is None or nredo == 1:
        centroids, _ = _train(padded, k, niter, nredo, seed)
    else:
        padded = _faiss_subsample(padded, k, seed)
        runs = list(pool.map(lambda r: _train(padded, k, niter, 1, seed + r * _REDO_SEED_STEP), range(nredo)))
        centroids = runs[int(np.argmin([obj for _, obj in runs]))][0]
    centroids = np.ascontiguousarray(centroids[:, : train.shape[1]])
    index = faiss.IndexFlatL2(train.shape[1])
    index.add(centroids)
    sq_dist, labels = _assign(index, everything, pool)
    return centroids, labels[:, 0].astype(np.int64), float(sq_dist.astype(np.float64).sum())


def _search(index, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import faiss

    faiss.omp_set_num_threads(1)  # per thread, as in _train
    return index.search(rows, 1)


def _assign(index, everything: np.ndarray, pool) -> tuple[np.ndarray, np.ndarray]:
    """index.search(everything, 1), faiss' BLAS query blocks (distance_compute_blas_query_bs rows, each a BLAS
    product of its own in faiss) searched on the pool's threads: bit-identical to the one search."""
    import faiss

    block = faiss.cvar.distance_compute_blas_query_bs
    starts = range(0, len(everything), block)
    last_by_blas = (len(everything) - starts[-1]) * everything.shape[1] >= faiss.cvar.distance_compute_blas_threshold
    if pool is None or len(starts) == 1 or not last_by_blas:
        return index.search(everything, 1)
    parts = list(pool.map(lambda start: _search(index, everything[start:start + block]), starts))
    return np.concatenate([d for d, _ in parts]), np.concatenate([i for _, i in parts])


def _faiss_gpu_kmeans(train: np.ndarray, everything: np.ndarray, k: int, niter: int, nredo: int, seed: int, pool=None):
    """faiss' own GPU k-means (faiss built with GPU support), its restarts in faiss' loop."""
    import faiss

    km = faiss.Kmeans(train.shape[1], k, niter=niter, nredo=nredo, seed=seed, min_points_per_centroid=1, gpu=True)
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
        return _faiss_gpu_kmeans
    from loss_slam_cli.segment.device_kmeans import DeviceKMeans

    return DeviceKMeans(device)


def training_set(x: np.ndarray, train_every: int, train_min: int = 0) -> np.ndarray:
    """The rows k-means trains on: every train_every-th; with train_min > 0 the stride lowered until at least
    train_min rows (all of them when there are fewer), so a small descriptor grid keeps a usable training set."""
    step = train_every if train_min <= 0 else max(1, min(train_every, len(x) // train_min))
    return np.ascontiguousarray(x[::step])


@contextmanager
def _restart_pool(threads: int) -> Iterator[ThreadPoolExecutor | None]:
    if threads <= 1:
        yield None
        return
    with ThreadPoolExecutor(threads) as pool:
        yield pool


def _elbow_search(train: np.ndarray, x: np.ndarray, k_max: int, elbow_ratio: float, elbow_pick: str, niter: int,
                  nredo: int, seed: int, kmeans, pool) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[float], int]:
    """The fits for k = 1, 2, ... until the elbow (module docstring), their SSDs, and the k chosen."""
    fits: list[tuple[np.ndarray, np.ndarray]] = []
    ssd: list[float] = []
    for k in range(1, k_max + 1):
        if k > len(train) or (ssd and ssd[-1] <= _PERFECT_FIT * len(x)):
            return fits, ssd, k - 1
        centroids, labels, s = kmeans(train, x, k, niter, nredo, seed, pool)
        fits.append((centroids, labels))
        ssd.append(s)
        if k >= 2 and s > elbow_ratio * ssd[-2]:
            return fits, ssd, k if elbow_pick == "stop" else k - 1
    return fits, ssd, len(fits)


def cluster_descriptors(
    descriptors: np.ndarray,
    *,
    k_max: int = 14,
    elbow_ratio: float = 0.975,
    elbow_pick: str = "stop",
    train_every: int = 10,
    train_min: int = 0,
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
    if train_min < 0:
        raise UsageError(f"train_min must be >= 0 (0 = off), not {train_min}")
    import faiss

    x = np.ascontiguousarray(l2_normalise(np.asarray(descriptors).reshape(len(descriptors), -1)))
    if len(x) == 0:
        return Clustering(labels=np.zeros(0, np.int64), centroids=np.zeros((0, x.shape[1]), np.float32), ssd=[])
    train = training_set(x, train_every, train_min)
    previous_threads = faiss.omp_get_max_threads()
    faiss.omp_set_num_threads(1)  # the searches too: one thread, as in every training
    # faiss computes distances with BLAS from this many queries x dimensions on: the trainings below it (faiss' own
    # loop), the assignment of all descriptors above it (BLAS, as since session 4; module docstring)
    try:
        with _BLAS_THRESHOLD.holding(blas_threshold(train)), _restart_pool(threads) as pool:
            fits, ssd, chosen = _elbow_search(train, x, k_max, elbow_ratio, elbow_pick, niter, nredo, seed, kmeans, pool)
    finally:
        faiss.omp_set_num_threads(previous_threads)
    centroids, labels = fits[chosen - 1]
    return Clustering(labels=labels, centroids=l2_normalise(centroids), ssd=ssd)
