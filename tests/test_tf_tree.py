"""The TF buffer against tf2's semantics: chains through the tree, interpolation, extrapolation errors."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from loss_slam_cli.datasets.tf_tree import TfBuffer, TfError
from loss_slam_cli.transforms import invert


def _T(t, rotvec):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def _add(buf, parent, child, stamp, T, static=False):
    buf.add(parent, child, stamp, T[:3, 3].tolist(), Rotation.from_matrix(T[:3, :3]).as_quat().tolist(), static)


@pytest.fixture
def tree():
    rng = np.random.default_rng(3)
    buf = TfBuffer()
    stamps = np.arange(0.0, 2.0001, 0.1)
    odom_base = [_T(rng.normal(size=3), rng.normal(size=3) * 0.5) for _ in stamps]
    for t, T in zip(stamps, odom_base):
        _add(buf, "odom", "base_link", t, T)
    base_link = _T([0.1, 0.0, 0.3], [0.0, 0.1, 0.0])
    link_opt = _T([0.0, 0.02, 0.0], [-np.pi / 2, 0.0, -np.pi / 2])
    base_laser = _T([0.2, 0.0, 0.1], [0.0, 0.0, 0.3])
    _add(buf, "base_link", "camera_link", 0.0, base_link, static=True)
    _add(buf, "camera_link", "optical", 0.0, link_opt, static=True)
    _add(buf, "base_link", "laser", 0.0, base_laser, static=True)
    return buf, stamps, odom_base, base_link @ link_opt, base_laser


def test_chain_of_static_and_dynamic_edges_at_a_sample(tree):
    buf, stamps, odom_base, base_cam, _ = tree
    np.testing.assert_allclose(buf.lookup("odom", "optical", stamps[4]), odom_base[4] @ base_cam, atol=1e-12)
    assert buf.describe_chain("odom", "optical") == "odom -> base_link -> camera_link -> optical"
    assert buf.is_static("base_link", "optical") and not buf.is_static("odom", "optical")


def test_lookup_through_a_common_ancestor_and_inverse(tree):
    buf, *_ , base_cam, base_laser = tree
    T = buf.lookup("laser", "optical", 0.55)
    np.testing.assert_allclose(T, invert(base_laser) @ base_cam, atol=1e-12)
    np.testing.assert_allclose(buf.lookup("optical", "laser", 0.55), invert(T), atol=1e-12)


def test_interpolation_is_linear_translation_and_slerp(tree):
    buf, stamps, odom_base, *_ = tree
    t = 0.537
    k = int(np.searchsorted(stamps, t)) - 1
    w = (t - stamps[k]) / (stamps[k + 1] - stamps[k])
    expected = np.eye(4)
    expected[:3, 3] = (1 - w) * odom_base[k][:3, 3] + w * odom_base[k + 1][:3, 3]
    rots = Rotation.from_matrix([odom_base[k][:3, :3], odom_base[k + 1][:3, :3]])
    expected[:3, :3] = Slerp([stamps[k], stamps[k + 1]], rots)([t]).as_matrix()[0]
    np.testing.assert_allclose(buf.lookup("odom", "base_link", t), expected, atol=1e-12)


def test_extrapolation_and_gaps_are_errors(tree):
    buf, *_ = tree
    with pytest.raises(TfError, match=r"odom -> base_link: stamp 2\.500000 is outside the buffer \[0\.000000, 2\.000000\]"):
        buf.lookup("odom", "optical", 2.5)
    buf.lookup("odom", "optical", 2.01)  # within the end tolerance
    gappy = TfBuffer(max_gap=0.5)
    for t in (0.0, 0.1, 1.0):
        _add(gappy, "odom", "base_link", t, np.eye(4))
    with pytest.raises(TfError, match="gap"):
        gappy.lookup("odom", "base_link", 0.5)
    T, ok = gappy.lookup_where("odom", "base_link", np.array([0.05, 0.5, 3.0]))
    assert ok.tolist() == [True, False, False]


def test_disconnected_trees_name_both_frames_and_the_frames_there(tree):
    buf, *_ = tree
    _add(buf, "map", "marker", 0.0, np.eye(4), static=True)
    with pytest.raises(TfError, match=r"no TF chain from odom to marker: .*two separate trees \(frames: base_link, camera_link, laser, map, marker, odom, optical\)"):
        buf.lookup("odom", "marker", 0.5)
    with pytest.raises(TfError, match=r"no frame 'nowhere' in the TF tree \(frames: "):
        buf.lookup("odom", "nowhere", 0.5)


def test_edges_report_static_and_rate(tree):
    buf, *_ = tree
    edges = {(e["parent"], e["child"]): e for e in buf.edges()}
    assert edges[("odom", "base_link")]["rate_hz"] == pytest.approx(10.0)
    assert edges[("camera_link", "optical")]["static"] and edges[("camera_link", "optical")]["rate_hz"] is None
