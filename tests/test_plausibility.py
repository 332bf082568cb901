"""Plausibility checks: each silent-wrong input of issue 12 becomes an error or a notice."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from loss_slam_cli.detections import Detection, FrameDetections, format_detections, read_detections
from loss_slam_cli.errors import InputError
from loss_slam_cli.plausibility import (
    FrameSizeCheck,
    check_depth_readings,
    check_depth_size,
    check_descriptor_sizes,
    check_detection_frames,
    check_intrinsics,
    check_same_dataset,
    notice_empty_detections,
)


@pytest.fixture
def notices(caplog):
    """Notices of loss_slam_cli.* (the CLI, once run in this process, stops them propagating to the root)."""
    logger = logging.getLogger("loss_slam_cli")
    logger.addHandler(caplog.handler)
    with caplog.at_level(logging.WARNING, logger="loss_slam_cli"):
        yield caplog
    logger.removeHandler(caplog.handler)


def K(fx=262.5, cx=159.5, cy=119.5):
    return np.array([[fx, 0, cx], [0, fx, cy], [0, 0, 1.0]])


def test_principal_point_outside_the_image_is_an_error():
    check_intrinsics(K(), (320, 240), "calibration.txt")
    with pytest.raises(InputError, match=r"calibration.txt: .*principal point lies outside the 320x240 image"):
        check_intrinsics(K(cx=900.0), (320, 240), "calibration.txt")
    with pytest.raises(InputError, match="outside"):
        check_intrinsics(K(cy=-40.0), (320, 240))
    with pytest.raises(InputError, match="a calibration for a 640x480 image"):
        check_intrinsics(K(cx=330.0, cy=250.0), (320, 240))
    with pytest.raises(InputError, match="focal lengths must be positive"):
        check_intrinsics(K(fx=-1.0), (320, 240))


def test_principal_point_far_off_centre_is_a_notice(notices):
    check_intrinsics(K(cx=300.0), (320, 240), "cam")
    assert "far from the centre" in notices.text


def test_a_frame_of_another_size_is_an_error():
    check = FrameSizeCheck("seq.bag")
    check(0, np.zeros((240, 320, 3)))
    check(1, np.zeros((240, 320, 3)))
    with pytest.raises(InputError, match=r"seq.bag: frame 2 is 640x480, frame 0 is 320x240"):
        check(2, np.zeros((480, 640, 3)))
    with pytest.raises(InputError, match="registered"):
        check_depth_size(3, np.zeros((240, 320, 3)), np.zeros((120, 160)))


def det(latent, point=(0.0, 0.0, 1.0)):
    p = np.asarray(point, dtype=np.float64)
    return Detection(latent=np.asarray(latent, dtype=np.float64), pixel=(1.0, 1.0), bbox=(0, 0, 2, 2), area=4,
                     bearing=p / max(np.linalg.norm(p), 1e-9), range=float(np.linalg.norm(p)), point=p)


def frames_of(*latents, stamps=None):
    stamps = stamps or [float(i) for i in range(len(latents))]
    return [FrameDetections(i, t, [det(lat)]) for i, (lat, t) in enumerate(zip(latents, stamps))]


def test_nan_latents_and_other_sizes_are_errors():
    good = [1.0, 0.0, 0.0]
    check_detection_frames(frames_of(good, good), 3)
    with pytest.raises(InputError, match="NaN, infinite or zero"):
        check_detection_frames(frames_of(good, [np.nan] * 3), 3, "d.jsonl")
    with pytest.raises(InputError, match="NaN, infinite or zero"):
        check_detection_frames(frames_of([0.0, 0.0, 0.0]), 3)
    with pytest.raises(InputError, match="latent of length 4, expected 3 .*another descriptor size"):
        check_detection_frames(frames_of(good, [1.0, 0, 0, 0]), 3)


def test_frames_out_of_time_order_are_an_error():
    good = [1.0, 0.0]
    with pytest.raises(InputError, match="strictly increasing time order"):
        check_detection_frames(frames_of(good, good, good, stamps=[0.0, 2.0, 1.0]), 2)
    with pytest.raises(InputError, match="strictly increasing time order"):
        check_detection_frames(frames_of(good, good, stamps=[1.0, 1.0]), 2)


def test_read_detections_applies_the_checks(tmp_path):
    frames = frames_of([1.0, 0.0], [0.0, 1.0], stamps=[2.0, 1.0])
    path = tmp_path / "d.jsonl"
    path.write_text(format_detections(frames, 2, "test"))
    with pytest.raises(InputError, match=r"d.jsonl: frame 1 .*increasing time order"):
        read_detections(path)
    header = json.loads(path.read_text().splitlines()[0])
    assert header["units"]["point"] == "m" and "optical" in header["coordinate_frames"]["bearing"]


def test_no_objects_anywhere_is_a_notice(notices):
    empty = [FrameDetections(i, float(i), [], dropped_no_depth=2) for i in range(3)]
    notice_empty_detections(empty, "run/detections.jsonl")
    assert check_depth_readings(4, np.full((4, 4), np.nan), "seq") is False
    assert check_depth_readings(5, np.ones((4, 4)), "seq") is True
    assert "no objects in any of 3 frames" in notices.text and "6 objects were dropped" in notices.text
    assert "frame 4: the depth image has no valid reading" in notices.text and "frame 5" not in notices.text


def test_descriptor_sizes_must_agree():
    check_descriptor_sizes([(0, 384), (1, 384)])
    with pytest.raises(InputError, match="frame 7 has 64-D descriptors, frame 0 384-D"):
        check_descriptor_sizes([(0, 384), (7, 64)], "run/features")


def test_a_run_from_another_dataset(tmp_path, notices):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    stamps = [0.0, 0.2, 0.4]
    recorded = {"path": str(a), "format": "tum", "frames": 3}
    check_same_dataset(recorded, a, 3, stamps, stamps)
    with pytest.raises(InputError, match=r"made from .*/a, not .*/b \(3 frames there, 5 here\)"):
        check_same_dataset(recorded, b, 5, [0.0, 0.2, 0.4, 0.6, 0.8], stamps, "run/features/manifest.json")
    with pytest.raises(InputError, match="other timestamps"):
        check_same_dataset(recorded, b, 3, [1.0, 1.2, 1.4], stamps)
    check_same_dataset(recorded, b, 3, stamps, stamps)  # a copy of the same recording
    assert "taken as the same recording" in notices.text
