"""What the RGB-D odometry hands OpenCV: its own ICP normals of the smoothed depth and a smoothed grey image."""

import numpy as np

from loss_slam_cli.odometry.rgbd import RgbdOdometry, VoParams, depth_normals
from loss_slam_cli.sim.render import default_intrinsics


def _plane_depth(K: np.ndarray, w: int, h: int, normal: np.ndarray, offset: float) -> np.ndarray:
    """Depth of the plane n . p = offset seen through K."""
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, dtype=float)], axis=-1)
    return (offset / (rays @ normal)).astype(np.float32)


def test_the_normals_of_a_tilted_plane_are_its_normal_and_holes_have_none():
    w, h = 80, 60
    K = default_intrinsics(w, h)
    n = np.array([0.3, -0.2, -1.0])
    n /= np.linalg.norm(n)
    depth = _plane_depth(K, w, h, n, -2.0)
    depth[30, 40] = 0.0  # a hole
    normals = depth_normals(depth, K)
    assert normals.shape == (h, w, 4) and normals.dtype == np.float32
    valid = np.isfinite(normals[..., 0])
    # the border, the hole and its 4 neighbours have no normal; every other pixel has the plane's
    for r, c in [(30, 40), (29, 40), (31, 40), (30, 39), (30, 41), (0, 10), (59, 10), (10, 0), (10, 79)]:
        assert not valid[r, c]
    assert valid[30, 38] and valid[28, 40] and valid.sum() == (h - 2) * (w - 2) - 5
    cos = np.abs(normals[valid][:, :3] @ n)
    assert cos.min() > 1 - 1e-4
    assert np.all(normals[..., 3] == 0)


def test_opencv_gets_these_normals_and_the_smoothed_grey_image():
    w, h = 320, 240  # the smoothing is 2 px at this width
    K = default_intrinsics(w, h)
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    depth = _plane_depth(K, w, h, np.array([0.0, 0.0, -1.0]), -2.0)
    frame = RgbdOdometry(K, VoParams()).prepare(rgb, depth)
    normals = frame.getNormals()
    assert np.allclose(np.abs(normals[1:-1, 1:-1, 2]), 1.0)
    raw_grey = RgbdOdometry(K, VoParams(image_smoothing=0.0, own_normals=False)).prepare(rgb, depth).getGrayImage()
    grey = frame.getGrayImage()
    assert grey.shape == (h, w) and np.std(grey.astype(float)) < 0.5 * np.std(raw_grey.astype(float))
