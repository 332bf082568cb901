"""One writer per run folder: an OS lock (flock) on RUN/.lock, taken without waiting.

    with RunLock(run_dir):          # a second writer gets a one-line error naming the holder
        ...write the stage's outputs...

The lock file holds the holder's pid, command and start time (for that error message). The kernel drops the
lock when the holder exits, however it exits (SIGKILL too), so a stale .lock file never blocks a later run.
Taking the lock again in the process that holds it (a pipeline running extract, then segment, into one run)
is allowed and counted; the lock goes when the outermost holder leaves.

An output that is one file, not a folder (train-encoder's OUT and its OUT.ckpt), is locked the same way with
`RunLock.beside(OUT)`: the lock file is OUT.lock in OUT's folder, and the error names OUT.
"""

from __future__ import annotations

import datetime
import fcntl
import json
import os
import shlex
import sys
from pathlib import Path
from types import TracebackType

from loss_slam_cli.errors import InputError

LOCK_FILE = ".lock"

_held: dict[Path, tuple[int, int]] = {}  # resolved lock file -> (fd, depth) held by this process


class RunLockedError(InputError):
    """Another process is writing into the run folder."""


def default_command() -> str:
    return "loss-slam " + shlex.join(sys.argv[1:])


class RunLock:
    def __init__(self, run_dir: str | Path, command: str | None = None):
        self.run_dir = Path(run_dir)
        self.command = command or default_command()
        self.lock_file = LOCK_FILE
        self.subject = self.run_dir  # what the errors name
        self._key: Path | None = None

    @classmethod
    def beside(cls, output: str | Path, command: str | None = None) -> "RunLock":
        """The lock of an output file: OUT.lock in its folder."""
        output = Path(output)
        lock = cls(output.parent, command)
        lock.lock_file, lock.subject = f"{output.name}.lock", output
        return lock

    def __enter__(self) -> "RunLock":
        self.acquire()
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.release()

    def acquire(self) -> None:
        folder = "run folder" if self.subject == self.run_dir else "folder"
        key = _make_folder(self.run_dir, folder).resolve() / self.lock_file
        if key in _held:
            fd, depth = _held[key]
            _held[key] = (fd, depth + 1)
            self._key = key
            return
        try:
            fd = os.open(key, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise InputError(self.subject, f"cannot write the {folder}'s lock file {self.lock_file} ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _describe_holder(fd)
            os.close(fd)
            raise RunLockedError(self.subject, f"in use by another loss-slam run ({holder}); wait for it to finish "
                                               "or give another run folder") from None
        _write_holder(fd, self.command)
        _held[key] = (fd, 1)
        self._key = key

    def release(self) -> None:
        key, self._key = self._key, None
        if key is None or key not in _held:
            return
        fd, depth = _held[key]
        if depth > 1:
            _held[key] = (fd, depth - 1)
            return
        del _held[key]
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def _make_folder(run_dir: Path, folder: str) -> Path:
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise InputError(run_dir, f"is a file, expected a {folder}") from None
    except OSError as exc:
        raise InputError(run_dir, f"cannot make the {folder} ({exc.strerror})") from None
    if not run_dir.is_dir():
        raise InputError(run_dir, f"is a file, expected a {folder}")
    return run_dir


def _write_holder(fd: int, command: str) -> None:
    started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    text = json.dumps({"pid": os.getpid(), "command": command, "started": started}) + "\n"
    os.ftruncate(fd, 0)
    os.pwrite(fd, text.encode("utf-8"), 0)


def _describe_holder(fd: int) -> str:
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode("utf-8"))
        return f"pid {int(info['pid'])}: {str(info['command'])[:160]}, since {info['started']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "its pid is not recorded yet"
