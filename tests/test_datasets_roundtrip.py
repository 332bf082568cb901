"""The same frames written in every format read back identical through every reader."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from datasets_helpers import K, OUTPUT_NAMES, synthetic
from loss_slam_cli.datasets import open_sequence
from loss_slam_cli.datasets.write import WRITE_FORMATS, write_sequence

EXPECTED_READER = {"tum": "tum", "rosbag1": "rosbag1", "rosbag2": "rosbag2-sqlite3", "rosbag2-mcap": "rosbag2-mcap", "mcap": "mcap"}


@pytest.fixture(scope="module")
def data():
    return synthetic(n=6, seed=3)


@pytest.fixture(scope="module")
def written(tmp_path_factory, data):
    root = tmp_path_factory.mktemp("roundtrip")
    return {
        fmt: write_sequence(root / OUTPUT_NAMES[fmt], data.frames(), fmt, K, groundtruth=data.groundtruth)
        for fmt in WRITE_FORMATS
    }


@pytest.mark.parametrize("fmt", WRITE_FORMATS)
def test_every_format_reads_back_identical(written, data, fmt):
    with open_sequence(written[fmt]) as seq:
        assert seq.format == EXPECTED_READER[fmt]
        assert len(seq) == len(data.stamps)
        assert seq.image_size == (data.rgb[0].shape[1], data.rgb[0].shape[0])
        np.testing.assert_array_equal(seq.K, K)
        np.testing.assert_allclose(seq.timestamps, data.stamps, rtol=0, atol=1e-9)
        for i, frame in enumerate(seq):
            assert frame.rgb.dtype == np.uint8 and frame.depth.dtype == np.float32
            np.testing.assert_array_equal(frame.rgb, data.rgb[i])
            # NaN positions and every valid value exactly (assert_array_equal treats NaN == NaN)
            np.testing.assert_array_equal(np.isnan(frame.depth), np.isnan(data.depth[i]))
            np.testing.assert_array_equal(frame.depth, data.depth[i])
            np.testing.assert_array_equal(frame.K, K)
            assert abs(frame.timestamp - data.stamps[i]) < 1e-9
            np.testing.assert_allclose(frame.odometry, data.poses[i], rtol=0, atol=1e-8)
        gt = seq.groundtruth
        assert gt is not None and len(gt) == len(data.stamps)
        np.testing.assert_allclose(gt.timestamps, data.groundtruth.timestamps, rtol=0, atol=1e-9)
        np.testing.assert_allclose(gt.poses(), data.groundtruth.poses(), rtol=0, atol=1e-8)
        assert seq.odometry is not None and len(seq.odometry) == len(data.stamps)


def test_negative_index_and_out_of_range(written):
    with open_sequence(written["mcap"]) as seq:
        assert seq[-1].timestamp == seq[len(seq) - 1].timestamp
        with pytest.raises(IndexError):
            seq[len(seq)]


def _digest(path):
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    h = hashlib.sha256()
    for f in files:
        h.update(str(f.relative_to(path if path.is_dir() else path.parent)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


@pytest.mark.parametrize("fmt", WRITE_FORMATS)
def test_writing_is_deterministic(tmp_path, written, data, fmt):
    again = write_sequence(tmp_path / OUTPUT_NAMES[fmt], data.frames(), fmt, K, groundtruth=data.groundtruth)
    assert _digest(again) == _digest(written[fmt])


def test_writer_leaves_nothing_behind_on_failure(tmp_path, data):
    def frames_then_fail():
        yield from list(data.frames())[:2]
        raise RuntimeError("renderer crashed")

    with pytest.raises(RuntimeError):
        write_sequence(tmp_path / "broken.bag", frames_then_fail(), "rosbag1", K)
    assert list(tmp_path.iterdir()) == []


def test_writer_refuses_to_overwrite_unless_asked(tmp_path, data):
    from loss_slam_cli.errors import InputError

    out = write_sequence(tmp_path / "s", data.frames(), "tum", K)
    with pytest.raises(InputError, match="exists already"):
        write_sequence(out, data.frames(), "tum", K)
    write_sequence(out, data.frames(with_odometry=False), "tum", K, overwrite=True)
    assert not (out / "odometry.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]


def test_frames_load_lazily(tmp_path, monkeypatch, data):
    from loss_slam_cli.datasets import ros_sequence

    path = write_sequence(tmp_path / "lazy.bag", data.frames(), "rosbag1", K)
    calls = []
    real = ros_sequence.decode_rgb
    monkeypatch.setattr(ros_sequence, "decode_rgb", lambda msg, t: calls.append(1) or real(msg, t))
    with open_sequence(path) as seq:
        assert len(calls) == 1  # only the first frame, to learn the size and check the encodings
        seq[4]
        assert len(calls) == 2
