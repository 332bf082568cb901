"""TUM RGB-D folders: association, intrinsics resolution, odometry.txt, format guessing."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from datasets_helpers import K, synthetic
from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.datasets import guess_format, open_sequence
from loss_slam_cli.datasets.intrinsics import GIVEN_INTRINSICS, PUBLISHED_TUM_INTRINSICS, published_tum_camera
from loss_slam_cli.datasets.write import write_sequence
from loss_slam_cli.errors import InputError
from loss_slam_cli.trajectory import read_tum


@pytest.fixture()
def tum(tmp_path):
    data = synthetic(n=5, seed=11)
    return data, write_sequence(tmp_path / "seq", data.frames(), "tum", K, groundtruth=data.groundtruth)


def test_written_folder_has_the_tum_layout(tum):
    data, path = tum
    assert guess_format(path) == "tum"
    names = sorted(p.name for p in path.iterdir())
    assert names == ["calibration.txt", "depth", "depth.txt", "groundtruth.txt", "odometry.txt", "rgb", "rgb.txt"]
    first = (path / "rgb.txt").read_text().splitlines()[2]
    assert first == f"{data.stamps[0]:.6f} rgb/{data.stamps[0]:.6f}.png"
    import cv2

    raw = cv2.imread(str(path / "depth" / f"{data.stamps[0]:.6f}.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16
    valid = ~np.isnan(data.depth[0])
    np.testing.assert_array_equal(raw[valid], np.round(data.depth[0][valid] * 5000).astype(np.uint16))
    assert np.all(raw[~valid] == 0)
    assert len(read_tum(path / "groundtruth.txt")) == 5


@pytest.mark.parametrize(
    "name,camera",
    [("rgbd_dataset_freiburg1_xyz", "freiburg1"), ("fr2_desk", "freiburg2"), ("rgbd_dataset_freiburg3_long_office", "freiburg3"),
     ("frame_dump", None), ("fr12", None), ("my_room", None)],
)
def test_published_camera_from_folder_name(name, camera):
    assert published_tum_camera(name) == camera


def test_intrinsics_calibration_file_then_published_then_option(tum, tmp_path):
    _, path = tum
    with open_sequence(path) as seq:
        np.testing.assert_array_equal(seq.K, K)
        assert seq.intrinsics_source == "calibration.txt"
    (path / "calibration.txt").unlink()
    fr2 = shutil.move(path, tmp_path / "rgbd_dataset_freiburg2_desk")
    with open_sequence(fr2) as seq:
        fx, fy, cx, cy = PUBLISHED_TUM_INTRINSICS["freiburg2"]
        np.testing.assert_array_equal(seq.K, [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
        assert seq[0].K[0, 0] == 520.9
    plain = shutil.move(fr2, tmp_path / "room")
    with pytest.raises(InputError, match="--intrinsics fx,fy,cx,cy"):
        open_sequence(plain)
    with open_sequence(plain, DatasetConfig(intrinsics=[500, 501, 16, 12])) as seq:
        assert seq.K[1, 1] == 501 and seq.intrinsics_source == GIVEN_INTRINSICS


def test_bad_calibration_file_names_itself(tum):
    _, path = tum
    (path / "calibration.txt").write_text("# fx fy cx cy\n500 500 320\n")
    with pytest.raises(InputError, match=r"calibration.txt: line 2: expected 4 numbers"):
        open_sequence(path)


def test_depth_association_and_interpolated_odometry(tum):
    """Depth stamps shifted by 10 ms and one depth image dropped; odometry.txt at other stamps."""
    data, path = tum
    lines = (path / "depth.txt").read_text().splitlines()
    shifted = [lines[0], lines[1]]
    for k, line in enumerate(lines[2:]):
        t, name = line.split()
        if k != 2:
            shifted.append(f"{float(t) + 0.01:.6f} {name}")
    (path / "depth.txt").write_text("\n".join(shifted) + "\n")
    stamps = data.stamps
    mid = (stamps[:-1] + stamps[1:]) / 2
    odo_text = "".join(f"{t:.6f} {t - stamps[0]:.9f} 0 0 0 0 0 1\n" for t in np.sort(np.r_[stamps[0], mid, stamps[-1]]))
    (path / "odometry.txt").write_text(odo_text)
    with open_sequence(path) as seq:
        assert len(seq) == 4
        np.testing.assert_allclose(seq.timestamps, np.delete(stamps, 2), atol=1e-9)
        assert seq.sync_summary() == {"rgb": 5, "depth": 4, "pairs": 4, "tolerance_s": 0.02}
        for frame in seq:
            assert frame.odometry[0, 3] == pytest.approx(frame.timestamp - stamps[0], abs=1e-6)
    with pytest.raises(InputError, match="within 0.005 s"):
        open_sequence(path, DatasetConfig(sync_tolerance=0.005))


def test_depth_png_must_be_16_bit(tum):
    import cv2

    data, path = tum
    first = path / "depth" / f"{data.stamps[0]:.6f}.png"
    cv2.imwrite(str(first), np.zeros((24, 32), np.uint8))
    with pytest.raises(InputError, match="16-bit single-channel") as err:
        open_sequence(path)
    assert err.value.path == first
