"""Extraction into the feature store: keyframes, manifest, resume, corrupt files, parameter mismatch."""

from __future__ import annotations

import json

import numpy as np
import pytest

from extract_helpers import MemorySource, save_checkpoint, store_bytes, tiny_vit
from loss_slam_cli.config import ExtractConfig
from loss_slam_cli.encoder.extract import extract_frames, select_keyframes
from loss_slam_cli.encoder.registry import build_encoder, resolve_config
from loss_slam_cli.feature_store import FeatureStore
from loss_slam_cli.input_files import sha256_file
from loss_slam_cli.errors import InputError, UsageError


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory):
    return save_checkpoint(tiny_vit(), tmp_path_factory.mktemp("tiny") / "tiny.pth", arch=True)


def make(tiny_file, **kw):
    cfg = resolve_config(ExtractConfig(encoder="vit", weights=str(tiny_file), load_size=32, dtype="float32", **kw))
    return build_encoder(cfg), cfg


def test_keyframes_at_5_hz_from_faster_sources():
    assert select_keyframes(np.arange(31) / 30.0) == [0, 6, 12, 18, 24, 30]
    assert select_keyframes(np.arange(5) / 5.0) == [0, 1, 2, 3, 4]  # a 5 Hz source: every frame
    assert select_keyframes(np.arange(4) / 2.0) == [0, 1, 2, 3]
    assert select_keyframes(np.arange(21) / 10.0) == list(range(0, 21, 2))
    jittered = np.arange(61) / 30.0 + np.random.default_rng(0).uniform(-0.004, 0.004, 61)
    assert select_keyframes(jittered) == list(range(0, 61, 6))
    dropped = np.delete(np.arange(40) / 30.0, [6, 7])  # 0.2 and 0.233 s are missing: 0.267 s is taken, ...
    assert [round(float(dropped[i]) * 30) for i in select_keyframes(dropped)][:4] == [0, 8, 14, 20]
    assert select_keyframes(np.arange(10) / 30.0, every=4) == [0, 4, 8]
    assert select_keyframes(np.array([3.0])) == [0] and select_keyframes(np.array([])) == []
    with pytest.raises(UsageError):
        select_keyframes(np.arange(3.0), every=-1)


def test_store_files_and_manifest(tmp_path, tiny_file):
    encoder, cfg = make(tiny_file)
    source = MemorySource(13, path=tmp_path / "data")
    result = extract_frames(source, tmp_path / "run", encoder, cfg, progress=False)
    m = json.loads((tmp_path / "run" / "features" / "manifest.json").read_text())
    assert m == result.manifest and m["complete"] is True
    assert m["frames"] == [0, 6, 12] and m["timestamps"] == [float(source.timestamps[i]) for i in (0, 6, 12)]
    assert m["dataset"] == {"path": str((tmp_path / "data").resolve()), "format": "memory", "frames": 13}
    assert m["encoder"]["name"] == "vit" and m["weights_sha256"] == sha256_file(tiny_file)
    assert m["parameters"]["load_size"] == 32 and m["parameters"]["saliency_stride"] == 8
    assert m["runtime"]["weights"]["path"] == str(tiny_file.resolve()) and m["package_version"]
    store = FeatureStore(tmp_path / "run")
    assert store.indices() == [0, 6, 12]
    f = store.read(6)
    assert f.descriptors.dtype == np.float16 and f.descriptors.shape == (7, 9, 32)
    assert f.timestamp == source.timestamps[6] and f.load_shape == (32, 42) and (f.patch_size, f.stride) == (8, 4)
    direct = encoder.features(source[6].rgb)
    np.testing.assert_array_equal(f.descriptors, direct.descriptors.astype(np.float16))
    np.testing.assert_array_equal(f.saliency, direct.saliency)
    assert (result.computed, result.reused) == (3, 0)


def test_second_run_reuses_and_corrupt_or_missing_files_are_redone(tmp_path, tiny_file):
    encoder, cfg = make(tiny_file, every=2, batch_size=3)
    source = MemorySource(12)
    extract_frames(source, tmp_path / "run", encoder, cfg, progress=False)
    before = store_bytes(tmp_path / "run")
    again = extract_frames(source, tmp_path / "run", encoder, cfg, progress=False)
    assert (again.computed, again.reused) == (0, 6)

    store = FeatureStore(tmp_path / "run")
    truncated, flipped, removed = store.frame_path(2), store.frame_path(6), store.frame_path(8)
    truncated.write_bytes(truncated.read_bytes()[:1000])
    data = bytearray(flipped.read_bytes())
    data[len(data) // 2] ^= 0xFF  # inside the descriptor array: only the zip CRC can tell
    flipped.write_bytes(bytes(data))
    removed.unlink()
    assert not store.is_valid(2) and not store.is_valid(6)
    redo = extract_frames(source, tmp_path / "run", encoder, cfg, progress=False)
    assert (redo.computed, redo.reused) == (3, 3)
    assert store_bytes(tmp_path / "run") == before


def test_other_parameters_are_an_error_unless_overwrite(tmp_path, tiny_file):
    encoder, cfg = make(tiny_file)
    source = MemorySource(7)
    extract_frames(source, tmp_path / "run", encoder, cfg, progress=False)
    other, other_cfg = make(tiny_file, stride=8)
    with pytest.raises(InputError) as err:
        extract_frames(source, tmp_path / "run", other, other_cfg, progress=False)
    message = str(err.value)
    assert "manifest.json" in message and "encoder.stride: stored 4, asked 8" in message and "--overwrite" in message
    with pytest.raises(InputError, match="frames: stored"):
        extract_frames(source, tmp_path / "run", encoder, resolve_config(ExtractConfig(**{**cfg.__dict__, "every": 1})), progress=False)
    redone = extract_frames(source, tmp_path / "run", other, other_cfg, overwrite=True, progress=False)
    assert redone.computed == 2 and FeatureStore(tmp_path / "run").read(0).stride == 8
    # Runtime settings (batch size, where the weights live) are not parameters of the output.
    bigger_batch = resolve_config(ExtractConfig(**{**other_cfg.__dict__, "batch_size": 4}))
    assert extract_frames(source, tmp_path / "run", other, bigger_batch, progress=False).reused == 2


def test_frame_files_without_manifest_are_not_adopted(tmp_path, tiny_file):
    encoder, cfg = make(tiny_file)
    extract_frames(MemorySource(7), tmp_path / "run", encoder, cfg, progress=False)
    (tmp_path / "run" / "features" / "manifest.json").unlink()
    with pytest.raises(InputError, match="no manifest.json"):
        extract_frames(MemorySource(7), tmp_path / "run", encoder, cfg, progress=False)
    (tmp_path / "run" / "features" / "manifest.json").write_text("{ not json")
    with pytest.raises(InputError, match="corrupt feature-store manifest"):
        extract_frames(MemorySource(7), tmp_path / "run", encoder, cfg, progress=False)
    assert extract_frames(MemorySource(7), tmp_path / "run", encoder, cfg, overwrite=True, progress=False).computed == 2


def test_progress_bar_runs(tmp_path, tiny_file, capsys):
    encoder, cfg = make(tiny_file)
    extract_frames(MemorySource(7), tmp_path / "run", encoder, cfg, progress=True)
    assert "frames/s" in capsys.readouterr().err


def test_a_frame_of_another_descriptor_size_is_refused_and_redone(tmp_path, tiny_file):
    encoder, cfg = make(tiny_file, every=2)
    source = MemorySource(7)
    extract_frames(source, tmp_path / "run", encoder, cfg, progress=False)
    before = store_bytes(tmp_path / "run")
    store = FeatureStore(tmp_path / "run")
    f = store.read(2)
    f.descriptors = f.descriptors[..., :20]
    store.write(f)
    with pytest.raises(InputError, match=r"frame_000002\.npz: frame 2: descriptors of size 20, the store's are of size 32"):
        FeatureStore(tmp_path / "run").read(2)
    redo = extract_frames(source, tmp_path / "run", encoder, cfg, progress=False)
    assert (redo.computed, redo.reused) == (1, 3) and store_bytes(tmp_path / "run") == before

    manifest = tmp_path / "run" / "features" / "manifest.json"
    m = json.loads(manifest.read_text())
    del m["encoder"]["descriptor_dim"]  # a store written by hand: the first frame read sets the size
    manifest.write_text(json.dumps(m))
    store.write(f)
    hand = FeatureStore(tmp_path / "run")
    assert hand.read(0).descriptors.shape[-1] == 32
    with pytest.raises(InputError, match="frame 2: descriptors of size 20"):
        hand.read(2)
