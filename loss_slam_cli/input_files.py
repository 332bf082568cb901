"""Reading the files users hand us: text with one-line errors, and content digests."""

from __future__ import annotations

import hashlib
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


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file's bytes, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()
