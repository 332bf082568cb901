"""Reading the files users hand us: text with one-line errors, and content digests."""

from __future__ import annotations

import hashlib
import os
import threading
from pathlib import Path

from loss_slam_cli.errors import InputError


def is_present(path: str | Path) -> bool:
    """Whether anything is at `path` (a file, a folder, a broken link). An optional input that is present is
    read, so a folder or an unreadable file in its place is an error, never taken for "there is none"."""
    path = Path(path)
    return path.exists() or path.is_symlink()


def read_text(path: str | Path, what: str = "file") -> str:
    """The UTF-8 text of `path`; a missing file, a folder or undecodable bytes are one-line InputErrors."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        if path.is_symlink():
            raise InputError(path, f"a broken link, expected a {what}") from None
        raise InputError(path, f"no such {what}") from None
    except IsADirectoryError:
        raise InputError(path, f"is a folder, expected a {what}") from None
    except UnicodeDecodeError:
        raise InputError(path, "not a text file (cannot decode as UTF-8)") from None
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror or type(exc).__name__})") from None


_KNOWN_DIGESTS: dict[str, tuple[tuple[int, ...], str]] = {}  # path -> (its stat when noted, hex sha256)
_KNOWN_LIMIT = 4096
_KNOWN_LOCK = threading.Lock()


def _stat_signature(path: str) -> tuple[int, ...] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns


def note_sha256(path: str | Path, data: bytes) -> None:
    """Remember the sha256 of `data`, which this process has just written to `path`, so that sha256_file(path)
    does not read and hash it again while the file is the one written (same device, inode, size, modification
    and change times). The feature store notes each frame file in the encoder's thread; segment's cache key
    then costs nothing on the thread that segments."""
    key = os.path.abspath(path)
    digest = hashlib.sha256(data).hexdigest()
    signature = _stat_signature(key)
    if signature is None or signature[2] != len(data):
        return
    with _KNOWN_LOCK:
        if len(_KNOWN_DIGESTS) >= _KNOWN_LIMIT:
            _KNOWN_DIGESTS.pop(next(iter(_KNOWN_DIGESTS)))
        _KNOWN_DIGESTS[key] = (signature, digest)


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file's bytes, read in 1 MiB chunks (or noted by note_sha256 when it wrote them)."""
    key = os.path.abspath(path)
    known = _KNOWN_DIGESTS.get(key)
    if known is not None and _stat_signature(key) == known[0]:
        return known[1]
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()
