"""Depth of a camera of its own, registered to the colour camera with T_color_depth from /tf_static and the depth
CameraInfo's K: equal to the depth the colour camera sees where both are defined; the z-buffer keeps the
nearest surface; no-reading values never become points; what is missing for registration is a one-line error.
"""

import json

import numpy as np
import pytest
from bad_input_helpers import assert_clean_error, run_cli
from scipy.spatial.transform import Rotation

from loss_slam_cli.config import SimConfig
from loss_slam_cli.datasets import open_sequence
from loss_slam_cli.datasets.depth_registration import register_depth
from loss_slam_cli.datasets.write import DepthCamera, write_sequence
from loss_slam_cli.frame import Frame
from loss_slam_cli.sim.generate import robot_trajectory
from loss_slam_cli.sim.render import cast, default_intrinsics, render
from loss_slam_cli.sim.world import make_world
from loss_slam_cli.transforms import pose_matrix

W, H = 160, 120
K_COLOR = default_intrinsics(W, H)
K_DEPTH = np.array([[0.9 * K_COLOR[0, 0], 0.0, 78.0], [0.0, 0.9 * K_COLOR[1, 1], 61.5], [0.0, 0.0, 1.0]])
# a Kinect-like rig: the depth camera 2.5 cm to the colour camera's right, turned 1.5 deg about y and 0.5 deg about x
T_COLOR_DEPTH = pose_matrix(np.array([0.025, 0.002, -0.003]), Rotation.from_euler("yx", [1.5, 0.5], degrees=True).as_quat())
COLOR, DEPTH = "camera_rgb_optical_frame", "camera_depth_optical_frame"


@pytest.fixture(scope="module")
def views():
    """(colour pose, colour z, depth-camera z) of three sim views, noise free."""
    world = make_world(38, 12)
    poses = robot_trajectory(world, SimConfig(seed=38, frames=30, loops=1, objects=12)).poses()[::10]
    out = []
    for T in poses:
        out.append((T, cast(world, T, K_COLOR, W, H).z, cast(world, T @ T_COLOR_DEPTH, K_DEPTH, W, H).z))
    return world, out


def _within_a_pixel(registered: np.ndarray, truth: np.ndarray, coverage: float = 0.75) -> float:
    """The share of the pixels both define where the registered depth is the colour camera's to within
    0.75 px of the surface's depth gradient + 1 mm: a point lands up to half a pixel off the pixel centre,
    so on a slanted surface (the floor far ahead: ~0.1 m per pixel row at 160x120) its depth is off by that
    much of the gradient. Depth edges, where the gradient is large, are left to the z-buffer tests."""
    gy, gx = np.gradient(truth.astype(np.float64))
    both = np.isfinite(registered) & np.isfinite(truth) & np.isfinite(gx) & np.isfinite(gy)
    assert both.mean() > coverage  # most of the image is covered
    bound = 0.75 * (np.abs(gx) + np.abs(gy)) + 0.001
    return float(np.mean(np.abs(registered - truth)[both] <= bound[both]))


def test_registered_depth_equals_the_colour_cameras_depth(views):
    _, frames = views
    for _, z_color, z_depth in frames:
        assert _within_a_pixel(register_depth(z_depth, K_DEPTH, T_COLOR_DEPTH, K_COLOR, (W, H)), z_color) > 0.99


def test_the_nearest_surface_wins_and_holes_stay_holes():
    # a depth camera with twice the colour's focal length: 2x2 depth pixels land on one colour pixel
    K_c = np.array([[10.0, 0, 4.5], [0, 10.0, 4.5], [0, 0, 1.0]])
    K_d = np.array([[20.0, 0, 9.5], [0, 20.0, 9.5], [0, 0, 1.0]])
    depth = np.full((20, 20), 2.0, dtype=np.float32)
    depth[10, 11] = 1.0  # a near point among far ones: depth pixels 10 and 11 both land on colour pixel 5
    depth[0:4, 0:4] = np.nan  # no reading: the colour pixels 0..1 only these land on stay empty
    out = register_depth(depth, K_d, np.eye(4), K_c, (10, 10))
    assert out[5, 5] == 1.0
    assert np.all(np.isnan(out[0:2, 0:2]))
    rest = np.ones((10, 10), dtype=bool)
    rest[5, 5] = rest[0:2, 0:2] = False
    assert np.all(out[rest] == 2.0)


def test_it_matches_a_pixel_by_pixel_z_buffer():
    rng = np.random.default_rng(4)
    depth = rng.uniform(0.5, 4.0, (30, 40)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = np.nan
    K_d = np.array([[35.0, 0, 19.5], [0, 35.0, 14.5], [0, 0, 1.0]])
    K_c = np.array([[30.0, 0, 17.0], [0, 31.0, 13.0], [0, 0, 1.0]])
    T = pose_matrix(np.array([0.05, -0.02, 0.01]), Rotation.from_euler("xyz", [2, -3, 1], degrees=True).as_quat())
    out = register_depth(depth, K_d, T, K_c, (36, 28))
    expected = np.full((28, 36), np.inf)
    for v in range(30):
        for u in range(40):
            z = depth[v, u]
            if not np.isfinite(z):
                continue
            p = T[:3, :3] @ (np.linalg.inv(K_d) @ np.array([u, v, 1.0]) * z) + T[:3, 3]
            q = K_c @ p
            uc, vc = int(np.rint(q[0] / q[2])), int(np.rint(q[1] / q[2]))
            if p[2] > 0 and 0 <= uc < 36 and 0 <= vc < 28:
                expected[vc, uc] = min(expected[vc, uc], p[2])
    expected[np.isinf(expected)] = np.nan
    np.testing.assert_allclose(out, expected.astype(np.float32), rtol=1e-6, equal_nan=True)


def _rig_bag(tmp_path, views, depth_camera=DepthCamera(DEPTH, K_DEPTH, T_COLOR_DEPTH), name="rig.bag"):
    """A ROS1 bag: colour images, 16UC1 depth of the depth camera with 0 and 65535 holes, both CameraInfos."""
    world, frames = views
    rng = np.random.default_rng(0)
    out = []
    for i, (T, _, z_depth) in enumerate(frames):
        rgb = render(world, T, K_COLOR, W, H, rng)[0]
        out.append(Frame(1700000000.0 + 0.2 * i, rgb, _with_holes(z_depth), K_COLOR))
    return write_sequence(tmp_path / name, out, "rosbag1", K_COLOR, camera_frame=COLOR, depth_encoding="16UC1",
                          depth_camera=depth_camera)


def _with_holes(z: np.ndarray) -> np.ndarray:
    d = z.astype(np.float32)
    d[:10] = np.inf  # written as 65535: "too far"
    d[-10:] = np.nan  # written as 0
    return d


def _as_read(z: np.ndarray) -> np.ndarray:
    """What the reader makes of _with_holes(z) written as 16UC1 millimetres."""
    d = (np.round(z.astype(np.float64) * 1000).astype(np.uint16).astype(np.float32) / np.float32(1000))
    d[:10] = np.nan
    d[-10:] = np.nan
    return d


def test_a_bag_with_an_unaligned_depth_camera_reads_aligned_depth(tmp_path, views, capsys):
    bag = _rig_bag(tmp_path, views)
    with open_sequence(bag) as seq:
        assert seq.depth_registration.startswith(f"registered to colour ({DEPTH} -> {COLOR}")
        for k, (_, z_color, z_depth) in enumerate(views[1]):
            depth = seq[k].depth
            expected = register_depth(_as_read(z_depth), K_DEPTH, T_COLOR_DEPTH, K_COLOR, (W, H))
            same = np.isclose(depth, expected, atol=1e-6) | (np.isnan(depth) & np.isnan(expected))
            assert same.mean() > 0.999  # (T through a message: a rounding may move a point across a pixel border)
            # (expected: the holes were never points; the sentinels as values would land too: 65.535 m far, 0 m at the lens)
            assert _within_a_pixel(depth, z_color, coverage=0.6) > 0.99  # (20 rows of holes)
    r = run_cli(capsys, "info", bag, "--json")
    assert r.code == 0, r.stderr
    assert json.loads(r.stdout)["depth_registration"].endswith("K from /camera/depth/camera_info)")


def test_without_the_depth_intrinsics_a_one_line_error(tmp_path, views, capsys):
    bag = _rig_bag(tmp_path, views, DepthCamera(DEPTH, None, T_COLOR_DEPTH))
    line = assert_clean_error(run_cli(capsys, "info", bag), str(bag), "/camera/depth/image", DEPTH, COLOR)
    assert f"needs the depth camera's intrinsics: no sensor_msgs/CameraInfo with frame_id {DEPTH}" in line
    assert "2.5 cm / 1.6 deg apart" in line


def test_without_the_extrinsics_a_one_line_error(tmp_path, views, capsys):
    bag = _rig_bag(tmp_path, views, DepthCamera(DEPTH, K_DEPTH, None))
    line = assert_clean_error(run_cli(capsys, "extract", bag, "--run", tmp_path / "run"),
                              str(bag), "/camera/depth/image", DEPTH, COLOR)
    assert f"no TF links frame {DEPTH} to {COLOR}: registering it needs T_color_depth on /tf_static" in line
