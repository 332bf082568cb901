"""input_files.sha256_file with digests noted by the writer (note_sha256): the noted digest is used only while
the file is the one written; any rewrite, in place or by rename, is hashed afresh."""

from __future__ import annotations

import hashlib
import os

import numpy as np

from loss_slam_cli.atomic import write_bytes_atomic
from loss_slam_cli.feature_store import FeatureStore, FrameFeatures
from loss_slam_cli.input_files import note_sha256, sha256_file


def _plain(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_noted_digest_is_the_files(tmp_path):
    path = tmp_path / "a.bin"
    data = os.urandom(3_000_000)
    write_bytes_atomic(path, data)
    note_sha256(path, data)
    assert sha256_file(path) == _plain(path) == hashlib.sha256(data).hexdigest()


def test_a_file_rewritten_after_it_was_noted_is_hashed_again(tmp_path):
    path = tmp_path / "a.bin"
    data = b"x" * 5000
    write_bytes_atomic(path, data)
    note_sha256(path, data)
    write_bytes_atomic(path, b"y" * 5000)  # replaced by rename: another inode
    assert sha256_file(path) == _plain(path) != hashlib.sha256(data).hexdigest()
    note_sha256(path, b"y" * 5000)
    before = os.stat(path)
    with open(path, "r+b") as fh:  # in place, same size, and the modification time put back
        fh.write(b"z")
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))
    assert sha256_file(path) == _plain(path) != hashlib.sha256(b"y" * 5000).hexdigest()


def test_a_note_that_does_not_match_the_file_is_not_kept(tmp_path):
    path = tmp_path / "a.bin"
    write_bytes_atomic(path, b"abc")
    note_sha256(path, b"abcd")  # not what is there (another size)
    assert sha256_file(path) == _plain(path)


def test_the_feature_store_notes_what_it_writes(tmp_path):
    store = FeatureStore(tmp_path)
    rng = np.random.default_rng(0)
    store.write(FrameFeatures(3, 1.5, rng.random((5, 6, 45), dtype=np.float32), rng.random((5, 6), dtype=np.float32), (28, 32), 8, 4))
    path = store.frame_path(3)
    assert sha256_file(path) == _plain(path)
    assert sha256_file(os.path.relpath(path)) == _plain(path)
    assert store.read(3).descriptors.dtype == np.float16
