"""Bags and MCAPs written by rosbags / mcap with the encodings and message types real recordings use."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from datasets_helpers import K, synthetic
from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.datasets import open_sequence
from loss_slam_cli.datasets import ros_messages as rm
from loss_slam_cli.datasets.sync import associate_one_to_one, poses_at
from loss_slam_cli.datasets.write import message_writer, write_sequence
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.trajectory import Trajectory
from loss_slam_cli.transforms import pose_matrix


@pytest.mark.parametrize("fmt,name", [("rosbag1", "s.bag"), ("mcap", "s.mcap"), ("rosbag2", "s2")])
@pytest.mark.parametrize("rgb_encoding", ["bgr8", "mono8", "png"])
def test_lossless_colour_encodings(tmp_path, fmt, name, rgb_encoding):
    data = synthetic(n=3, seed=1)
    if rgb_encoding == "mono8":  # grey frames: mono8 holds them exactly and reads back as R = G = B
        data.rgb = [np.repeat(img[:, :, :1], 3, axis=2) for img in data.rgb]
    path = write_sequence(tmp_path / name, data.frames(), fmt, K, rgb_encoding=rgb_encoding)
    with open_sequence(path) as seq:
        expected_topic = "/camera/rgb/image_color" + ("/compressed" if rgb_encoding == "png" else "")
        assert seq.topics.rgb == expected_topic
        for i, frame in enumerate(seq):
            np.testing.assert_array_equal(frame.rgb, data.rgb[i])


def test_jpeg_compressed_image_decodes_close_to_the_original(tmp_path):
    data = synthetic(n=2, seed=2)
    smooth = np.clip(np.add.outer(np.arange(24) * 8, np.arange(32) * 6), 0, 255).astype(np.uint8)
    data.rgb = [np.stack([smooth, smooth[::-1], 255 - smooth], axis=2) for _ in range(2)]
    path = write_sequence(tmp_path / "j.mcap", data.frames(), "mcap", K, rgb_encoding="jpeg")
    with open_sequence(path) as seq:
        frame = seq[0]
        assert frame.rgb.shape == (24, 32, 3)
        assert np.abs(frame.rgb.astype(int) - data.rgb[0]).mean() < 6  # lossy, but RGB order kept


@pytest.mark.parametrize("depth_encoding", ["16UC1", "compressedDepth"])
@pytest.mark.parametrize("fmt,name", [("rosbag1", "s.bag"), ("rosbag2-mcap", "s2m")])
def test_millimetre_depth(tmp_path, fmt, name, depth_encoding):
    data = synthetic(n=3, seed=4, depth_unit=1000.0)
    path = write_sequence(tmp_path / name, data.frames(), fmt, K, depth_encoding=depth_encoding)
    with open_sequence(path) as seq:
        for i, frame in enumerate(seq):
            np.testing.assert_array_equal(frame.depth, data.depth[i])


def test_odometry_as_pose_stamped_and_tf(tmp_path):
    data = synthetic(n=4, seed=5)
    pose_bag = write_sequence(tmp_path / "p.bag", data.frames(), "rosbag1", K, odometry_type="pose",
                              topics={"odometry": "/robot/pose"})
    cfg = DatasetConfig(odometry_topic="/robot/pose")
    with open_sequence(pose_bag, cfg) as seq:
        for i, frame in enumerate(seq):
            np.testing.assert_allclose(frame.odometry, data.poses[i], atol=1e-12)

    tf_bag = write_sequence(tmp_path / "tf.mcap", data.frames(), "mcap", K, odometry_type="tf")
    with open_sequence(tf_bag, DatasetConfig(odometry_topic="/tf")) as seq:  # the whole tree, for the TF chain
        assert seq.odometry is None and seq.tf.frames == ["base_link", "odom"]
        np.testing.assert_allclose(seq.tf.lookup("odom", "base_link", seq.timestamps), data.poses, atol=1e-12)
    with open_sequence(tf_bag, DatasetConfig(odometry_topic="/tf", odometry_frames="odom,base_link")) as seq:
        assert seq.odometry is not None and len(seq.odometry) == 4
        for i, frame in enumerate(seq):
            np.testing.assert_allclose(frame.odometry, data.poses[i], atol=1e-12)


def test_camera_info_gives_K_and_intrinsics_option_wins(tmp_path):
    data = synthetic(n=2, seed=6)
    path = write_sequence(tmp_path / "s.bag", data.frames(), "rosbag1", K)
    with open_sequence(path) as seq:
        np.testing.assert_array_equal(seq.K, K)
        assert seq.intrinsics_source == "/camera/rgb/camera_info"
    with open_sequence(path, DatasetConfig(intrinsics=[100.0, 101.0, 50.0, 40.0])) as seq:
        np.testing.assert_array_equal(seq.K, [[100, 0, 50], [0, 101, 40], [0, 0, 1]])


def test_rgb_and_depth_paired_one_to_one_and_odometry_interpolated(tmp_path):
    """Depth 7 ms after RGB, odometry at 3x the rate at other stamps: pairs and slerp at RGB stamps."""
    data = synthetic(n=5, seed=7)
    t_rgb = data.stamps
    t_odo = np.round(t_rgb[0] - 0.05 + np.arange(25) * (0.2 / 3), 6)
    # a known motion: straight line and a constant yaw rate, so interpolation is exact
    yaw = 0.3 * (t_odo - t_odo[0])
    odo = Trajectory(t_odo, np.c_[t_odo - t_odo[0], 2 * (t_odo - t_odo[0]), np.zeros_like(t_odo)],
                     Rotation.from_euler("z", yaw[:, None]).as_quat())
    path = tmp_path / "async.mcap"
    with message_writer(path, "mcap") as add:
        for t, T in zip(odo.timestamps, odo.poses()):
            add("/odom", rm.ODOMETRY, rm.odometry_fields(t, "odom", "base_link", T), t)
        for i, t in enumerate(t_rgb):
            add("/cam/rgb/camera_info", rm.CAMERA_INFO, rm.camera_info_fields(t, "cam", K, 32, 24), t)
            add("/cam/rgb/image", rm.IMAGE, rm.image_fields(t, "cam", data.rgb[i], "rgb8"), t)
            add("/cam/depth/image", rm.IMAGE, rm.depth_image_fields(t + 0.007, "cam", data.depth[i], "32FC1"), t + 0.007)
    with open_sequence(path) as seq:
        assert len(seq) == 5
        for i, frame in enumerate(seq):
            assert frame.timestamp == pytest.approx(t_rgb[i], abs=1e-9)
            np.testing.assert_array_equal(frame.depth, data.depth[i])
            dt = frame.timestamp - t_odo[0]
            expected = pose_matrix([dt, 2 * dt, 0.0], Rotation.from_euler("z", 0.3 * dt).as_quat())
            np.testing.assert_allclose(frame.odometry, expected, atol=1e-9)
    with pytest.raises(InputError, match="within 0.005 s"):
        open_sequence(path, DatasetConfig(sync_tolerance=0.005))

def _associate_py(first, second, max_difference):
    """The TUM benchmark's associate.py algorithm, literally (on index keys)."""
    a_keys, b_keys = list(range(len(first))), list(range(len(second)))
    potential = [(abs(first[a] - second[b]), a, b) for a in a_keys for b in b_keys if abs(first[a] - second[b]) < max_difference]
    potential.sort()
    matches = []
    for _, a, b in potential:
        if a in a_keys and b in b_keys:
            a_keys.remove(a)
            b_keys.remove(b)
            matches.append((a, b))
    return sorted(matches)


@pytest.mark.parametrize("seed", range(5))
def test_association_matches_associate_py(seed):
    rng = np.random.default_rng(seed)
    first = np.sort(rng.uniform(0, 3, 60))
    second = np.sort(np.concatenate([first[::2] + rng.normal(0, 0.01, 30), rng.uniform(0, 3, 20)]))
    pairs = associate_one_to_one(first, second, 0.02)
    assert [tuple(p) for p in pairs] == _associate_py(first, second, 0.02)


def test_poses_at_outside_the_span():
    traj = Trajectory(np.array([1.0, 2.0]), np.array([[0, 0, 0], [1, 0, 0]]), np.array([[0, 0, 0, 1], [0, 0, 0, 1]]))
    out = poses_at(traj, np.array([0.99, 0.5, 1.5, 2.005, 3.0]), tolerance=0.02)
    assert out[0] is not None and out[1] is None and out[4] is None
    np.testing.assert_allclose(out[2][:3, 3], [0.5, 0, 0])
    np.testing.assert_allclose(out[3][:3, 3], [1, 0, 0])


@pytest.mark.parametrize("chunked", [True, False])
def test_ros1_payload_in_a_cdr_labelled_mcap_channel(tmp_path, chunked):
    """robocodec writes ROS1 bytes on channels labelled cdr with ros1msg schemas: the schema decides.
    Unchunked (no chunk index), frames are found by a linear pass."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    from loss_slam_cli.datasets.write import typestore_message

    data = synthetic(n=2, seed=8)
    store = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "ros1_in_cdr.mcap"
    with open(path, "wb") as fh:
        writer = Writer(fh, use_chunking=chunked)
        writer.start()
        schema = writer.register_schema("sensor_msgs/Image", "ros1msg", store.generate_msgdef(rm.IMAGE, ros_version=1)[0].encode())
        channels = {name: writer.register_channel(name, "cdr", schema) for name in ("/c/color/image_raw", "/c/depth/image_raw")}
        for i, t in enumerate(data.stamps):
            ns = int(round(t * 1e9))
            for topic, fields in (("/c/color/image_raw", rm.image_fields(t, "c", data.rgb[i], "rgb8")),
                                  ("/c/depth/image_raw", rm.depth_image_fields(t, "c", data.depth[i], "32FC1"))):
                raw = store.serialize_ros1(typestore_message(store, rm.IMAGE, fields), rm.IMAGE)
                writer.add_message(channels[topic], log_time=ns, data=bytes(raw), publish_time=ns)
        writer.finish()
    with open_sequence(path, DatasetConfig(intrinsics=[30.5, 31.0, 16.25, 12.0])) as seq:
        assert len(seq) == 2
        for i, frame in enumerate(seq):
            np.testing.assert_array_equal(frame.rgb, data.rgb[i])
            np.testing.assert_array_equal(frame.depth, data.depth[i])
            assert frame.timestamp == pytest.approx(data.stamps[i], abs=1e-9)


def test_header_stamps_win_over_receive_time_unless_zero(tmp_path):
    """Frames are ordered by header stamp (received out of order here); a zero stamp falls back to receive time."""
    data = synthetic(n=4, seed=9)
    path = tmp_path / "stamps.bag"
    received = data.stamps[0] + 10.0 + np.arange(4)  # receive times far from the header stamps, reversed order below
    with message_writer(path, "rosbag1") as add:
        for k, i in enumerate([3, 2, 1, 0]):
            stamp = 0.0 if i == 0 else data.stamps[i]
            add("/cam/rgb/camera_info", rm.CAMERA_INFO, rm.camera_info_fields(stamp, "c", K, 32, 24), received[k])
            add("/cam/rgb/image", rm.IMAGE, rm.image_fields(stamp, "c", data.rgb[i], "rgb8"), received[k])
            add("/cam/depth/image", rm.IMAGE, rm.depth_image_fields(stamp, "c", data.depth[i], "32FC1"), received[k])
    with open_sequence(path) as seq:
        assert len(seq) == 4
        np.testing.assert_allclose(seq.timestamps, np.r_[data.stamps[1:], received[3]], atol=1e-9)
        np.testing.assert_array_equal(seq[0].rgb, data.rgb[1])
        np.testing.assert_array_equal(seq[3].rgb, data.rgb[0])  # the zero-stamped frame, received last
