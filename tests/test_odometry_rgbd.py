"""Built-in RGB-D odometry: a TUM folder with no odometry runs with `rgbd` and no flag, on a 30 Hz sim drive."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loss_slam_cli.config import SimConfig
from loss_slam_cli.odometry.rgbd import RgbdOdometry, VoParams, decimate_depth, scaled_intrinsics
from loss_slam_cli.sim.generate import generate
from loss_slam_cli.sim.render import default_intrinsics
from loss_slam_cli.trajectory import read_tum
from loss_slam_cli.transforms import invert


@pytest.fixture(scope="module")
def tum30(tmp_path_factory):
    out = tmp_path_factory.mktemp("tum30") / "world"
    generate(out, SimConfig(seed=41, frames=300, loops=1, drive=0.15, rate=30.0, objects=16))
    (out / "odometry.txt").unlink()  # a TUM folder as it comes: no odometry of its own
    return out


@pytest.fixture(scope="module")
def rgbd_run(tum30, tmp_path_factory):
    run = tmp_path_factory.mktemp("rgbd") / "run"
    r = subprocess.run([sys.executable, "-m", "loss_slam_cli", "slam", str(tum30), "--backend", "em",
                        "--detections", "oracle", "--run", str(run), "--no-progress"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return run, json.loads((run / "report.json").read_text())


def test_a_tum_folder_without_odometry_runs_rgbd_vo_with_no_flag(rgbd_run):
    run, report = rgbd_run
    assert report["odometry"] == "rgbd"
    assert report["odometry_details"]["frames"] > 5 * report["keyframes"]["total"]  # every frame, not keyframes
    assert report["keyframes"]["skipped_no_odometry"] == 0
    assert report["noise"]["odometry_sigma_translation_m"] > 0


def test_em_on_top_of_the_vo_is_more_accurate_than_it(rgbd_run):
    _, report = rgbd_run
    ape = report["ape_vs_groundtruth"]
    assert ape["estimate"]["se3_rmse_m"] < ape["odometry"]["se3_rmse_m"]


def test_the_vo_states_a_covariance_its_errors_fit_over_a_keyframe_window(tum30, rgbd_run):
    """The stated 6x6 step covariance (cross-axis terms, bias inflated) against the VO's real errors over
    windows of 10 keyframe steps: the mean normalised squared error stays near its 6 dof (7.9 here; the old
    diagonal model of independent steps gave 37: over-confident, and EM on top of the VO was worse than it)."""
    run, report = rgbd_run
    C = np.array(report["noise"]["odometry_step_covariance"])
    assert C.shape == (6, 6) and np.allclose(C, C.T) and abs(C[0, 4]) > 0.5 * np.sqrt(C[0, 0] * C[4, 4])
    gt, odo = read_tum(tum30 / "groundtruth.txt"), read_tum(run / "odometry.tum")
    G, O = gt.poses()[np.searchsorted(gt.timestamps, odo.timestamps)], odo.poses()
    n, info, nees = 10, np.linalg.inv(10 * C), []
    for i in range(len(O) - n):
        E = invert(invert(G[i]) @ G[i + n]) @ invert(O[i]) @ O[i + n]
        e = np.concatenate([Rotation.from_matrix(E[:3, :3]).as_rotvec(), E[:3, 3]])
        nees.append(e @ info @ e)
    assert np.mean(nees) < 2 * 6, np.mean(nees)  # not over-confident where landmarks are re-observed


def test_vo_drift_is_at_most_3_percent_of_the_path(tum30, rgbd_run):
    run, _ = rgbd_run
    gt = read_tum(tum30 / "groundtruth.txt")
    odo = read_tum(run / "odometry.tum")
    k = np.searchsorted(gt.timestamps, odo.timestamps)
    G, O = gt.poses()[k], odo.poses()
    anchored = G[0] @ invert(O[0]) @ O  # the VO starts at the identity; compare from the same start
    full = gt.poses()[: k[-1] + 1, :3, 3]
    path_length = np.sum(np.linalg.norm(np.diff(full, axis=0), axis=1))
    drift = np.linalg.norm(anchored[-1, :3, 3] - G[-1, :3, 3])
    assert path_length > 1.0
    assert drift <= 0.03 * path_length, (drift, path_length)


def test_a_failed_registration_falls_back_to_constant_velocity():
    K = default_intrinsics(64, 48)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    depth = np.full((48, 64), 2.0, dtype=np.float32)
    empty = np.full((48, 64), np.nan, dtype=np.float32)  # no depth at all: nothing to register
    frames = [(0.0, rgb, depth), (0.1, rgb, depth), (0.2, rgb, empty), (0.3, rgb, depth)]
    result = RgbdOdometry(K, VoParams()).run(iter(frames))
    assert result.frames == 4 and 2 in result.fallback_frames
    assert np.all(np.isfinite(result.trajectory.poses()))


def test_the_per_level_settings_reach_opencv():
    """OpenCV 5 reads per-level settings as a vector of Mats; a plain 1-D array would set one level only."""
    vo = RgbdOdometry(default_intrinsics(64, 48), VoParams(iterations=(3, 5, 7), min_gradient=2.0))
    settings = vo._settings_for(64)
    assert settings.getIterCounts().ravel().tolist() == [3, 5, 7]
    assert settings.getMinGradientMagnitudes().ravel().tolist() == [2.0, 2.0, 2.0]


def test_a_wide_frame_is_registered_decimated_without_blending_depth_edges():
    depth = np.full((4, 8), 2.0, dtype=np.float32)
    depth[:, 5:] = 3.0  # an edge inside the block of columns 4-5
    depth[0, 0] = np.nan
    half = decimate_depth(depth, 2)
    assert half.shape == (2, 4)
    assert half[0, 0] == 0 and half[1, 0] == 2.0 and np.all(half[:, 2] == 0) and np.all(half[:, 3] == 3.0)
    K2 = scaled_intrinsics(default_intrinsics(640, 480), 2)
    assert np.allclose(K2, default_intrinsics(320, 240))
