"""A robot's recording as it comes off the robot: odometry from the TF tree or nav_msgs/Odometry, no flags.

The sim writes a ROS1 bag and a ROS2 (mcap storage) bag with JPEG colour, 16UC1 millimetre depth with 0
and 65535 holes, odom -> base_link on /tf at 50 Hz and base_link -> camera_link -> camera_color_optical_frame
on /tf_static (or nav_msgs/Odometry of the base on /odom instead of /tf).
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from scipy.spatial.transform import Rotation, Slerp

from loss_slam_cli.config import SimConfig
from loss_slam_cli.datasets import open_sequence
from loss_slam_cli.sim.generate import generate
from loss_slam_cli.trajectory import read_tum

FRAMES = 120


def cli(*args):
    return subprocess.run([sys.executable, "-m", "loss_slam_cli", *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("robot")
    out = {}
    for name, fmt, robot in [("ros1_tf", "rosbag1", "tf"), ("ros2_tf", "rosbag2-mcap", "tf"), ("ros2_odom", "rosbag2-mcap", "odometry")]:
        result = generate(root / name, SimConfig(seed=31, frames=FRAMES, loops=1, objects=12, format=fmt, robot=robot, odom_noise=4.0))
        out[name] = result.sequence
    return out


def _messages(bag: Path, topic: str):
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages(connections=[c for c in reader.connections if c.topic == topic]):
            yield reader.deserialize(raw, conn.msgtype)


def _matrix(t, q):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q).as_matrix()
    T[:3, 3] = t
    return T


def _composed_chain(bag: Path, stamps: np.ndarray, odometry_topic: str | None) -> np.ndarray:
    """T_odom_cam at the stamps, computed here from the raw messages: slerp / linear between the samples of
    odom -> base_link, then the static base_link -> camera_link -> optical frame."""
    static = {}
    for msg in _messages(bag, "/tf_static"):
        for tr in msg.transforms:
            r, p = tr.transform.rotation, tr.transform.translation
            static[tr.child_frame_id] = _matrix([p.x, p.y, p.z], [r.x, r.y, r.z, r.w])
    samples = []
    if odometry_topic:
        for msg in _messages(bag, odometry_topic):
            p, r = msg.pose.pose.position, msg.pose.pose.orientation
            samples.append((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, [p.x, p.y, p.z], [r.x, r.y, r.z, r.w]))
    else:
        for msg in _messages(bag, "/tf"):
            for tr in msg.transforms:
                p, r = tr.transform.translation, tr.transform.rotation
                stamp = tr.header.stamp
                samples.append((stamp.sec + stamp.nanosec * 1e-9, [p.x, p.y, p.z], [r.x, r.y, r.z, r.w]))
    t = np.array([s[0] for s in samples])
    pos = np.array([s[1] for s in samples])
    slerp = Slerp(t, Rotation.from_quat([s[2] for s in samples]))
    base = np.tile(np.eye(4), (len(stamps), 1, 1))
    base[:, :3, :3] = slerp(stamps).as_matrix()
    base[:, :3, 3] = np.stack([np.interp(stamps, t, pos[:, k]) for k in range(3)], axis=1)
    return base @ static["camera_link"] @ static["camera_color_optical_frame"]


def _check_run(bag: Path, run: Path, expected_label: str, odometry_topic: str | None, max_depth: float):
    report = json.loads((run / "report.json").read_text())
    assert report["odometry"] == expected_label
    assert report["keyframes"]["skipped_no_odometry"] == 0
    used = read_tum(run / "odometry.tum")
    expected = _composed_chain(bag, used.timestamps, odometry_topic)
    np.testing.assert_allclose(used.positions, expected[:, :3, 3], atol=1e-9)
    q = Rotation.from_matrix(expected[:, :3, :3]).as_quat()
    q *= np.sign(np.sum(q * used.quaternions, axis=1))[:, None]
    np.testing.assert_allclose(used.quaternions, q, atol=1e-9)
    ape = report["ape_vs_groundtruth"]
    assert ape["estimate"]["se3_rmse_m"] < ape["odometry"]["se3_rmse_m"]
    estimate = read_tum(run / "trajectory.tum")
    landmarks = json.loads((run / "landmarks.json").read_text())["landmarks"]
    assert landmarks
    for lm in landmarks:
        k = int(np.argmin(np.abs(estimate.timestamps - lm["first_seen"]["timestamp"])))
        assert np.linalg.norm(np.array(lm["position"]) - estimate.positions[k]) <= max_depth + 0.25


@pytest.mark.parametrize("name", ["ros1_tf", "ros2_tf"])
def test_slam_on_a_robot_bag_takes_the_tf_chain_with_no_flag(bags, tmp_path, name):
    bag = bags[name]
    r = cli("slam", bag, "--backend", "em", "--detections", "oracle", "--run", tmp_path / "run", "--no-progress",
            "--max-depth", "4.5")
    assert r.returncode == 0, r.stderr
    _check_run(bag, tmp_path / "run", "tf", None, 4.5)


def test_slam_on_a_robot_bag_with_nav_msgs_odometry(bags, tmp_path):
    bag = bags["ros2_odom"]
    r = cli("slam", bag, "--backend", "em", "--detections", "oracle", "--run", tmp_path / "run", "--no-progress")
    assert r.returncode == 0, r.stderr
    _check_run(bag, tmp_path / "run", "topic:/odom", "/odom", 10.0)
    details = json.loads((tmp_path / "run" / "report.json").read_text())["odometry_details"]
    assert details["moves"] == "base_link" and "camera_link" in details["extrinsics"]


def test_depth_holes_are_no_reading(bags):
    with open_sequence(bags["ros1_tf"]) as seq:
        assert seq.camera_frame == "camera_color_optical_frame"
        depth = seq[0].depth
        assert np.isnan(depth).any() and np.nanmax(depth) <= 10.0
        raw = next(_messages(bags["ros1_tf"], "/camera/depth/image"))
        mm = np.frombuffer(bytes(raw.data), dtype="<u2")
        assert (mm == 65535).any() and (mm == 0).any()  # both sentinels are in the bag, neither is a reading
    with open_sequence(bags["ros1_tf"], _cfg(max_depth=2.0)) as seq:
        assert np.nanmax(seq[0].depth) <= 2.0


def _cfg(**kw):
    from loss_slam_cli.config import DatasetConfig

    return DatasetConfig(**kw)


def test_info_prints_the_tf_tree_and_the_odometry_it_would_use(bags):
    r = cli("info", bags["ros2_tf"], "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    edges = {(e["parent"], e["child"]): e for e in doc["tf"]["edges"]}
    assert edges[("odom", "base_link")]["rate_hz"] == pytest.approx(50.0, rel=1e-3)
    assert edges[("base_link", "camera_link")]["static"]
    assert doc["odometry_source"] == "tf (chain odom -> base_link -> camera_link -> camera_color_optical_frame)"
