"""The `--device cuda` path, run here on the CPU (no GPU in CI): the device k-means under the elbow rule chooses
what faiss chooses, the CPU keeps today's faiss path, and a missing GPU is a one-line error."""

from __future__ import annotations

import numpy as np
import pytest

from loss_slam_cli import cli as entry
from loss_slam_cli.config import SimConfig
from loss_slam_cli.errors import UsageError
from loss_slam_cli.segment.cluster import _kmeans, cluster_descriptors, kmeans_for
from loss_slam_cli.segment.device_kmeans import DeviceKMeans
from loss_slam_cli.sim.generate import generate
from segment_helpers import default_objects, features_for, paint_frame

torch = pytest.importorskip("torch")
NO_CUDA = not torch.cuda.is_available()


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal up to a renaming of the clusters."""
    pairs = set(zip(a.tolist(), b.tolist()))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


def frame_descriptors(seed: int) -> np.ndarray:
    f = features_for(paint_frame(objects=default_objects(), seed=seed), frame_index=seed)
    return f.descriptors.reshape(-1, f.descriptors.shape[-1]).astype(np.float32)


def test_the_cpu_keeps_todays_faiss_kmeans():
    assert kmeans_for("cpu") is _kmeans


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_device_kmeans_makes_the_elbow_choose_what_faiss_chooses(seed):
    x = frame_descriptors(seed)
    faiss_fit = cluster_descriptors(x, nredo=3)
    device_fit = cluster_descriptors(x, nredo=3, kmeans=DeviceKMeans("cpu"))
    assert device_fit.k == faiss_fit.k >= 2
    assert same_partition(device_fit.labels, faiss_fit.labels)
    np.testing.assert_allclose(device_fit.ssd, faiss_fit.ssd, rtol=1e-3)
    order = [int(np.argmax(device_fit.centroids @ c)) for c in faiss_fit.centroids]
    np.testing.assert_allclose(device_fit.centroids[order], faiss_fit.centroids, atol=1e-4)


def test_the_device_kmeans_is_seeded_and_uploads_a_frame_once():
    x = frame_descriptors(0)
    km = DeviceKMeans("cpu")
    train = np.ascontiguousarray(x[::10])
    first = km(train, x, 4, 300, 3, 7)
    again = DeviceKMeans("cpu")(train, x, 4, 300, 3, 7)
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])
    km(train, x, 5, 300, 3, 7)
    assert len(km._uploaded) == 2  # the training set and all descriptors, kept for every k of the frame


@pytest.mark.skipif(not NO_CUDA, reason="this machine has CUDA")
def test_a_missing_gpu_is_a_one_line_error(tmp_path, capsys):
    world = tmp_path / "room"
    generate(world, SimConfig(seed=5, frames=6, width=64, height=48, objects=8))
    with pytest.raises(SystemExit) as exc:
        entry.main(["slam", str(world), "--run", str(tmp_path / "run"), "--device", "cuda", "--encoder", "classic", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and "CUDA is not available here" in err[0]
    assert not (tmp_path / "run" / "features").exists()  # nothing started
    with pytest.raises(UsageError, match="CUDA is not available"):
        DeviceKMeans("cuda")
