"""`loss-slam batch`: many recordings, one run folder each; on Ray the same trajectories as serial; a second
batch skips the finished recordings."""

import pytest

from loss_slam_cli.config import SimConfig
from loss_slam_cli.pipeline.batch import BATCH_DONE
from loss_slam_cli.sim.generate import generate
from ray_helpers import ray_cluster  # noqa: F401 - the shared Ray instance
from test_slam_cli import main  # noqa: F401 - the CLI in-process


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    root = tmp_path_factory.mktemp("worlds")
    for seed in (7, 8):
        generate(root / f"w{seed}", SimConfig(seed=seed, frames=16, width=160, height=120, objects=6))
    return [root / "w7", root / "w8"]


def test_batch_on_ray_matches_serial_and_skips_finished_recordings(worlds, tmp_path, main, ray_cluster):
    args = ("batch", *worlds, "--detections", "oracle", "--no-progress")
    r = main(*args, "--runs", tmp_path / "serial")
    assert r.returncode == 0, r.stderr
    r = main("batch", "--ray", *worlds, "--detections", "oracle", "--no-progress", "--runs", tmp_path / "ray")
    assert r.returncode == 0, r.stderr  # `--ray` alone, before the datasets: a local instance
    for w in ("w7", "w8"):
        assert (tmp_path / "ray" / w / "trajectory.tum").read_bytes() == (tmp_path / "serial" / w / "trajectory.tum").read_bytes()
    stamps = {w: (tmp_path / "ray" / w / BATCH_DONE).stat().st_mtime_ns for w in ("w7", "w8")}
    (tmp_path / "ray" / "w8" / BATCH_DONE).unlink()  # w8 unfinished: only it runs again
    r = main(*args, "--runs", tmp_path / "ray", "--ray", "local")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "ray" / "w7" / BATCH_DONE).stat().st_mtime_ns == stamps["w7"]
    assert (tmp_path / "ray" / "w8" / BATCH_DONE).is_file()
    assert "2 recordings" in r.stdout


def test_batch_refuses_recordings_that_share_a_run_folder(worlds, tmp_path, main):
    r = main("batch", worlds[0], worlds[0], "--detections", "oracle", "--runs", tmp_path)
    assert r.returncode == 2 and "share the run folder" in r.stderr
