import numpy as np
import pytest

from loss_slam_cli.errors import UsageError
from loss_slam_cli.segment import cluster as cluster_module
from loss_slam_cli.segment.cluster import cluster_descriptors, l2_normalise
from loss_slam_cli.segment.saliency_vote import cluster_saliency, salient_clusters


def blobs(n_clusters: int, n: int = 3000, dim: int = 64, noise: float = 0.2, seed: int = 0):
    rng = np.random.default_rng(seed)
    codes = l2_normalise(rng.standard_normal((n_clusters, dim)))
    truth = rng.integers(0, n_clusters, n)
    x = codes[truth] + rng.standard_normal((n, dim)).astype(np.float32) * noise / np.sqrt(dim)
    return x, truth, codes


def purity(labels, truth):
    """Fraction of points whose cluster's majority truth is their own truth."""
    ok = 0
    for c in np.unique(labels):
        ok += np.bincount(truth[labels == c]).max()
    return ok / len(truth)


@pytest.mark.parametrize("n_clusters", [2, 4])
def test_elbow_stops_after_the_true_number_of_clusters(n_clusters):
    x, truth, _ = blobs(n_clusters)
    stop = cluster_descriptors(x, niter=30, nredo=2)
    previous = cluster_descriptors(x, niter=30, nredo=2, elbow_pick="previous")
    # SSD falls steeply up to the true k, then flattens: the first flat step is k_true + 1
    ssd = np.array(stop.ssd)
    assert len(ssd) == n_clusters + 1
    assert np.all(ssd[1:n_clusters] < 0.975 * ssd[: n_clusters - 1])
    assert ssd[n_clusters] > 0.975 * ssd[n_clusters - 1]
    assert stop.k == n_clusters + 1  # the authors' choice: the k that failed the test
    assert previous.k == n_clusters  # the elbow itself
    assert purity(previous.labels, truth) == 1.0 and purity(stop.labels, truth) == 1.0


def test_centroids_are_unit_and_labels_are_nearest_centroid():
    x, _, codes = blobs(3)
    c = cluster_descriptors(x, niter=30, nredo=2, elbow_pick="previous")
    assert c.centroids.shape == (3, 64)
    np.testing.assert_allclose(np.linalg.norm(c.centroids, axis=1), 1.0, atol=1e-5)
    xn = l2_normalise(x)
    np.testing.assert_array_equal(c.labels, np.argmax(xn @ c.centroids.T, axis=1))
    # each centroid is its blob's code (up to the noise)
    assert np.all(np.max(c.centroids @ codes.T, axis=1) > 0.99)


def test_same_inputs_same_clustering():
    x, _, _ = blobs(3, seed=4)
    a = cluster_descriptors(x, niter=50, nredo=3, seed=7)
    b = cluster_descriptors(x, niter=50, nredo=3, seed=7)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.centroids, b.centroids)
    assert a.ssd == b.ssd


def test_identical_descriptors_stop_at_one_cluster():
    x = np.tile(np.arange(1, 9, dtype=np.float32), (200, 1))
    c = cluster_descriptors(x)
    assert c.k == 1 and c.ssd == pytest.approx([0.0], abs=1e-6)
    assert np.all(c.labels == 0)


def test_tiny_training_set_never_asks_for_more_centroids_than_points():
    x, _, _ = blobs(8, n=40)  # every 10th -> 4 training vectors
    c = cluster_descriptors(x, niter=10, nredo=1)
    assert 1 <= c.k <= 4


def test_k_max_caps_the_search():
    x, _, _ = blobs(6)
    c = cluster_descriptors(x, k_max=3, niter=20, nredo=1)
    assert c.k == 3 and len(c.ssd) == 3


def test_bad_options_are_usage_errors():
    x, _, _ = blobs(2, n=100)
    with pytest.raises(UsageError):
        cluster_descriptors(x, elbow_pick="middle")
    with pytest.raises(UsageError):
        cluster_descriptors(x, niter=0)


def test_saliency_vote_uses_the_cluster_mean():
    labels = np.array([[0, 0, 1], [1, 2, 2]])
    saliency = np.array([[0.1, 0.1, 0.5], [0.3, 0.12, 0.10]])
    mean = cluster_saliency(labels, saliency, 4)
    np.testing.assert_allclose(mean[:3], [0.1, 0.4, 0.11])
    assert np.isnan(mean[3])  # an empty cluster
    assert salient_clusters(mean, 0.11) == [1]  # 0.11 itself is not above the threshold
    assert salient_clusters(mean, 0.05) == [0, 1, 2]


@pytest.mark.parametrize("n_clusters,nredo", [(3, 4), (6, 3)])
def test_parallel_restarts_are_faiss_own_restart_loop_bit_for_bit(n_clusters, nredo):
    # the restarts run as one-restart faiss runs (threads > 1) must keep exactly what faiss' nredo loop keeps,
    # for every k the elbow tries (k <= 3 here is subsampled by faiss and runs its own loop)
    import faiss

    x, _, _ = blobs(n_clusters, n=4000, dim=32, noise=0.6, seed=3)
    one = cluster_descriptors(x, nredo=nredo, threads=1)
    two = cluster_descriptors(x, nredo=nredo, threads=2)
    three = cluster_descriptors(x, nredo=nredo, threads=3)
    for other in (two, three):
        assert other.k == one.k and other.ssd == one.ssd
        np.testing.assert_array_equal(other.centroids, one.centroids)
        np.testing.assert_array_equal(other.labels, one.labels)
    xn = l2_normalise(x)
    faiss.omp_set_num_threads(1)
    default = faiss.cvar.distance_compute_blas_threshold
    faiss.cvar.distance_compute_blas_threshold = cluster_module._BLAS_FROM  # what cluster_descriptors runs faiss with
    try:
        km = faiss.Kmeans(32, one.k, niter=300, nredo=nredo, seed=0, min_points_per_centroid=1)
        km.train(np.ascontiguousarray(xn[::10]))
    finally:
        faiss.cvar.distance_compute_blas_threshold = default
    np.testing.assert_array_equal(one.centroids, l2_normalise(km.centroids))


def test_faiss_settings_are_restored_after_clustering():
    # cluster_descriptors runs faiss on one thread with distances by BLAS; faiss' global settings are put back
    import faiss

    x, _, _ = blobs(3, n=2000, dim=16, noise=0.5, seed=4)
    before = faiss.cvar.distance_compute_blas_threshold, faiss.omp_get_max_threads()
    cluster_descriptors(x, nredo=2, threads=2)
    assert (faiss.cvar.distance_compute_blas_threshold, faiss.omp_get_max_threads()) == before
