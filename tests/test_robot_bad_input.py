"""Bad robot recordings: each a one-line error naming the file, the topic and the frame, exit != 0."""

import subprocess
import sys

import numpy as np
import pytest
from datasets_helpers import K, synthetic

from loss_slam_cli.datasets import ros_messages as rm
from loss_slam_cli.datasets.write import TransformStream, message_writer, write_sequence
from loss_slam_cli.detections import FrameDetections, write_detections
from loss_slam_cli.trajectory import Trajectory

CAMERA = "camera_color_optical_frame"


def cli(*args):
    return subprocess.run([sys.executable, "-m", "loss_slam_cli", *map(str, args)], capture_output=True, text=True)


def one_line(r) -> str:
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


def _detections(path, stamps):
    write_detections(path, [FrameDetections(i, float(t)) for i, t in enumerate(stamps)], 4, "test",
                     intrinsics=[K[0, 0], K[1, 1], K[0, 2], K[1, 2]])
    return path


def _bag(tmp_path, transforms, name="r.mcap"):
    data = synthetic(n=5, seed=9)
    path = write_sequence(tmp_path / name, data.frames(with_odometry=False), "mcap", K, camera_frame=CAMERA,
                          transforms=transforms)
    return path, _detections(tmp_path / "det.jsonl", data.stamps)


def _odom(stamps, shift=0.0):
    poses = np.tile(np.eye(4), (len(stamps), 1, 1))
    poses[:, 0, 3] = np.arange(len(stamps)) * 0.1
    return TransformStream("odom", "base_link", Trajectory.from_poses(np.asarray(stamps) + shift, poses))


def _static(parent, child, t0):
    return TransformStream(parent, child, Trajectory.from_poses(np.array([t0]), np.eye(4)[None]), static=True)


def test_a_tf_chain_that_does_not_connect(tmp_path):
    stamps = synthetic(n=5, seed=9).stamps
    bag, det = _bag(tmp_path, [_odom(stamps), _static("camera_link", CAMERA, stamps[0])])
    line = one_line(cli("slam", bag, "--detections", det, "--run", tmp_path / "run", "--no-progress"))
    assert str(bag) in line and "topic /tf" in line
    assert f"no TF chain from odom to {CAMERA}" in line
    assert f"frames: base_link, {CAMERA}, camera_link, odom" in line


def test_keyframe_stamps_outside_the_tf_buffer(tmp_path):
    stamps = synthetic(n=5, seed=9).stamps
    bag, det = _bag(tmp_path, [_odom(stamps, shift=100.0), _static("base_link", CAMERA, stamps[0])])
    line = one_line(cli("slam", bag, "--detections", det, "--run", tmp_path / "run", "--no-progress"))
    assert str(bag) in line and "topic /tf" in line and f"odom -> base_link -> {CAMERA}" in line
    assert "no keyframe stamp lies inside its time span" in line


def _custom_bag(path, rgb_fields=None, info_fields=None, depth_fields=None):
    data = synthetic(n=2, seed=1)
    with message_writer(path, "mcap") as add:
        for t, rgb, depth in zip(data.stamps, data.rgb, data.depth):
            h, w = depth.shape
            info = rm.camera_info_fields(t, CAMERA, K, w, h)
            info.update(info_fields or {})
            add("/camera/color/camera_info", rm.CAMERA_INFO, info, t)
            msg = rm.compressed_image_fields(t, CAMERA, rgb, "jpeg")
            msg.update(rgb_fields or {})
            add("/camera/color/image_raw/compressed", rm.COMPRESSED_IMAGE, msg, t)
            d = rm.depth_image_fields(t, CAMERA, depth, "16UC1")
            d.update(depth_fields or {})
            add("/camera/depth/image_rect_raw", rm.IMAGE, d, t)
    return path


def test_a_compressed_image_that_does_not_decode(tmp_path):
    bag = _custom_bag(tmp_path / "bad_jpeg.mcap", rgb_fields={"data": b"\xff\xd8 not a jpeg"})
    line = one_line(cli("info", bag, "--rgb-topic", "/camera/color/image_raw/compressed",
                        "--depth-topic", "/camera/depth/image_rect_raw"))
    assert str(bag) in line and "topic /camera/color/image_raw/compressed" in line
    assert "cannot decode CompressedImage" in line and f"frame_id {CAMERA}" in line


def test_a_distortion_model_it_cannot_handle(tmp_path):
    bag = _custom_bag(tmp_path / "fov.mcap", info_fields={"distortion_model": "fov", "d": [0.9]})
    line = one_line(cli("info", bag))
    assert str(bag) in line and "topic /camera/color/camera_info" in line and f"frame_id {CAMERA}" in line
    assert "distortion model 'fov'" in line and "not supported" in line


def test_plumb_bob_distortion_is_undistorted_not_ignored(tmp_path):
    from loss_slam_cli.datasets import open_sequence

    plain = _custom_bag(tmp_path / "plain.mcap")
    bent = _custom_bag(tmp_path / "bent.mcap", info_fields={"d": [-0.3, 0.1, 0.0, 0.0, 0.0]})
    with open_sequence(plain) as a, open_sequence(bent) as b:
        assert not np.array_equal(a[0].rgb, b[0].rgb)  # remapped
        assert a[0].rgb.shape == b[0].rgb.shape and np.allclose(a.K, b.K)


def test_depth_of_an_encoding_it_does_not_know(tmp_path):
    bag = _custom_bag(tmp_path / "mono16.mcap", depth_fields={"encoding": "8UC1"})
    line = one_line(cli("info", bag, "--rgb-topic", "/camera/color/image_raw/compressed",
                        "--depth-topic", "/camera/depth/image_rect_raw"))
    assert str(bag) in line and "topic /camera/depth/image_rect_raw" in line and f"frame_id {CAMERA}" in line
    assert "depth encoding '8UC1' is not supported" in line


def test_unregistered_depth_is_an_error_that_says_so(tmp_path):
    data = synthetic(n=2, seed=1)
    path = tmp_path / "unreg.mcap"
    with message_writer(path, "mcap") as add:
        for t, rgb, depth in zip(data.stamps, data.rgb, data.depth):
            h, w = depth.shape
            if t == data.stamps[0]:
                T = np.eye(4)
                T[0, 3] = 0.015
                add("/tf_static", rm.TF_MESSAGE, rm.tf_message_fields(t, "camera_link", CAMERA, np.eye(4)), t)
                add("/tf_static", rm.TF_MESSAGE, rm.tf_message_fields(t, "camera_link", "camera_depth_optical_frame", T), t)
            add("/camera/color/camera_info", rm.CAMERA_INFO, rm.camera_info_fields(t, CAMERA, K, w, h), t)
            add("/camera/color/image_raw", rm.IMAGE, rm.image_fields(t, CAMERA, rgb, "rgb8"), t)
            add("/camera/depth/image_rect_raw", rm.IMAGE, rm.depth_image_fields(t, "camera_depth_optical_frame", depth, "16UC1"), t)
    line = one_line(cli("info", path))
    assert str(path) in line and "/camera/depth/image_rect_raw" in line and "camera_depth_optical_frame" in line
    assert "not registered" in line and "1.5 cm" in line


@pytest.mark.parametrize("flag,value", [("--extrinsics", "1,2,3"), ("--max-depth", "0"), ("--depth-scale", "-1")])
def test_bad_depth_and_extrinsics_flags(tmp_path, flag, value):
    bag = _custom_bag(tmp_path / "ok.mcap")
    line = one_line(cli("info", bag, flag, value))
    assert flag in line
