import numpy as np
import pytest

from loss_slam_cli.errors import UsageError
from loss_slam_cli.segment import cluster as cluster_module
from loss_slam_cli.segment.cluster import cluster_descriptors, l2_normalise, zero_padded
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


@pytest.mark.parametrize("n_clusters,nredo,n", [(3, 4, 4000), (6, 3, 4000), (2, 4, 10000)])
def test_parallel_restarts_are_faiss_own_restart_loop_bit_for_bit(n_clusters, nredo, n):
    # the restarts run as one-restart faiss runs (threads > 1) must keep exactly what faiss' nredo loop keeps,
    # for every k the elbow tries, those faiss subsamples included (k * 256 below the training set: k = 1 of 400
    # training vectors, k <= 3 of 1000)
    import faiss

    x, _, _ = blobs(n_clusters, n=n, dim=32, noise=0.6, seed=3)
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
    faiss.cvar.distance_compute_blas_threshold = cluster_module.blas_threshold(xn[::10])  # as cluster_descriptors
    try:
        km = faiss.Kmeans(32, one.k, niter=300, nredo=nredo, seed=0, min_points_per_centroid=1)
        km.train(np.ascontiguousarray(xn[::10]))
    finally:
        faiss.cvar.distance_compute_blas_threshold = default
    np.testing.assert_array_equal(one.centroids, l2_normalise(km.centroids))


def test_faiss_settings_are_restored_after_clustering():
    # cluster_descriptors runs faiss on one thread with its own distance loop; faiss' global settings are put back
    import faiss

    x, _, _ = blobs(3, n=2000, dim=16, noise=0.5, seed=4)
    before = faiss.cvar.distance_compute_blas_threshold, faiss.omp_get_max_threads()
    cluster_descriptors(x, nredo=2, threads=2)
    assert (faiss.cvar.distance_compute_blas_threshold, faiss.omp_get_max_threads()) == before


def test_frames_clustered_at_once_on_threads_are_clustered_as_one_at_a_time():
    # faiss' BLAS threshold is one process-wide value that each clustering sets to its own training set's size:
    # two frames with different sizes clustered at once must each see their own (a frame waits for the other's to
    # end), so the results are those of one frame at a time, and the value before comes back at the end
    from concurrent.futures import ThreadPoolExecutor

    import faiss

    sets = [blobs(4, n=n, dim=45, noise=0.6, seed=s)[0] for n, s in ((3000, 1), (1700, 2), (2600, 3), (900, 4))]
    alone = [cluster_descriptors(x, nredo=3, threads=2) for x in sets]
    before = faiss.cvar.distance_compute_blas_threshold
    with ThreadPoolExecutor(4) as pool:
        together = list(pool.map(lambda x: cluster_descriptors(x, nredo=3, threads=2), sets * 3))
    assert faiss.cvar.distance_compute_blas_threshold == before
    for one, other in zip(alone * 3, together):
        np.testing.assert_array_equal(one.labels, other.labels)
        np.testing.assert_array_equal(one.centroids, other.centroids)
        assert one.ssd == other.ssd


def sim_descriptors(seed: int = 8123) -> np.ndarray:
    """Real descriptors: the classic encoder (45 dimensions, the offline default) on a view of a sim world."""
    from loss_slam_cli.encoder.classic import ClassicEncoder, ClassicParams
    from loss_slam_cli.sim.path import loop_trajectory
    from loss_slam_cli.sim.render import default_intrinsics, render
    from loss_slam_cli.sim.world import make_world

    world = make_world(seed)
    rgb, _, _ = render(world, loop_trajectory(3).poses()[1], default_intrinsics(320, 240), 320, 240,
                       np.random.default_rng(seed))
    dense = ClassicEncoder(ClassicParams(load_size=240, stride=4)).features(rgb)
    return dense.descriptors.reshape(-1, dense.descriptors.shape[-1]).astype(np.float32)


def test_zero_padding_appends_zero_columns_to_a_multiple_of_16():
    x = np.arange(6, dtype=np.float64).reshape(2, 3)
    p = zero_padded(x)
    assert p.shape == (2, 16) and p.dtype == np.float32 and p.flags.c_contiguous
    np.testing.assert_array_equal(p[:, :3], x)
    assert not p[:, 3:].any()
    assert zero_padded(np.ones((4, 32), np.float32)).shape == (4, 32)  # already whole registers (DINO's 384 too)
    assert zero_padded(np.ones((4, 45), np.float32)).shape == (4, 48)  # the classic encoder


@pytest.mark.parametrize("nredo,threads", [(3, 1), (4, 2)])
def test_padded_trainings_make_plain_faiss_kmeans_fits_on_real_descriptors(nredo, threads):
    # cluster_descriptors trains faiss on the vectors zero-padded to 48 floats; faiss.Kmeans with its defaults on
    # the 45-dimensional vectors (its own distance loop, one thread), every descriptor then assigned by BLAS
    # distances as cluster_descriptors assigns them, must give bit for bit the same fit at every k the elbow tried
    import faiss

    x = sim_descriptors()
    assert x.shape[1] == 45 and len(x) > 2000
    fit = cluster_descriptors(x, nredo=nredo, threads=threads)
    assert fit.k >= 4 and fit.centroids.shape == (fit.k, 45)
    xn = np.ascontiguousarray(l2_normalise(x))
    train = np.ascontiguousarray(xn[::10])
    faiss.omp_set_num_threads(1)
    for k, ssd in enumerate(fit.ssd, start=1):
        km = faiss.Kmeans(45, k, niter=300, nredo=nredo, seed=0, min_points_per_centroid=1)
        km.train(train)
        default = faiss.cvar.distance_compute_blas_threshold
        faiss.cvar.distance_compute_blas_threshold = 20  # BLAS for the assignment of all descriptors
        try:
            sq_dist, labels = km.index.search(xn, 1)
        finally:
            faiss.cvar.distance_compute_blas_threshold = default
        assert ssd == float(sq_dist.astype(np.float64).sum())
        if k == fit.k:
            np.testing.assert_array_equal(fit.centroids, l2_normalise(km.centroids))
            np.testing.assert_array_equal(fit.labels, labels[:, 0])


def test_train_min_lowers_the_stride_until_enough_vectors_train():
    x = np.arange(1200, dtype=np.float32).reshape(1200, 1)
    np.testing.assert_array_equal(cluster_module.training_set(x, 10), x[::10])  # off: every 10th
    np.testing.assert_array_equal(cluster_module.training_set(x, 10, 500), x[::2])  # 600 >= 500 vectors
    np.testing.assert_array_equal(cluster_module.training_set(x, 10, 5000), x)  # fewer than asked: all of them
    big = np.arange(9890, dtype=np.float32).reshape(9890, 1)
    np.testing.assert_array_equal(cluster_module.training_set(big, 10, 500), big[::10])  # already enough: unchanged
    assert cluster_module.training_set(x, 10, 500).flags["C_CONTIGUOUS"]


def test_train_min_is_the_lowered_stride_and_changes_nothing_where_it_does_not_bind():
    x, _, _ = blobs(5, n=1200, seed=3)
    lowered = cluster_descriptors(x, train_min=400, niter=30, nredo=2)
    stride_3 = cluster_descriptors(x, train_every=3, niter=30, nredo=2)
    np.testing.assert_array_equal(lowered.labels, stride_3.labels)
    np.testing.assert_array_equal(lowered.centroids, stride_3.centroids)
    unbound = cluster_descriptors(x, train_min=100, niter=30, nredo=2)  # every 10th is 120 >= 100 already
    default = cluster_descriptors(x, niter=30, nredo=2)
    np.testing.assert_array_equal(unbound.centroids, default.centroids)
    assert unbound.ssd == default.ssd


def test_train_min_recovers_the_clusters_of_a_small_grid():
    x, truth, _ = blobs(8, n=80, seed=2)  # every 10th -> 8 training vectors for 8 blobs
    sparse = cluster_descriptors(x, niter=20, nredo=2, elbow_pick="previous")
    whole = cluster_descriptors(x, niter=20, nredo=2, elbow_pick="previous", train_min=80)
    assert purity(sparse.labels, truth) < 0.9
    assert whole.k == 8 and purity(whole.labels, truth) == 1.0


def test_negative_train_min_is_a_usage_error():
    x, _, _ = blobs(2, n=100)
    with pytest.raises(UsageError, match="train_min"):
        cluster_descriptors(x, train_min=-1)
