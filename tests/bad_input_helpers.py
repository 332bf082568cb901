"""The bad-input corpus' shared parts: the CLI run in-process, and what a clean error is.

A clean error: exit code != 0, no traceback, exactly one `loss-slam: error:` line on stderr (other stderr
lines may only be `loss-slam: note:` lines), and that line names the file, option or key at fault.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import pytest

from loss_slam_cli.config import SimConfig
from loss_slam_cli.sim.generate import generate

PIPELINE = pytest.mark.xfail(reason="needs pipeline/ (issue 10)", strict=True)  # flipped below where built


@dataclass
class Outcome:
    code: int
    stdout: str
    stderr: str

    def __iter__(self):  # `code, out, err = run_cli(...)`
        return iter((self.code, self.stdout, self.stderr))


def run_cli(capsys, *args) -> Outcome:
    from loss_slam_cli import cli

    capsys.readouterr()
    try:
        cli.main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    out = capsys.readouterr()
    return Outcome(code, out.out, out.err)


def assert_clean_error(r: Outcome, *named: str) -> str:
    """The one error line, after checking it is a clean error naming every string in `named`."""
    assert r.code != 0, f"exit 0 (stdout: {r.stdout[-300:]!r}, stderr: {r.stderr[-300:]!r})"
    assert "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("loss-slam: error:")]
    assert len(errors) == 1, r.stderr
    assert all(ln.startswith(("loss-slam: error:", "loss-slam: note:")) for ln in lines), r.stderr
    assert "internal error" not in errors[0], errors[0]
    for name in named:
        assert str(name) in errors[0], f"{name!r} not in {errors[0]!r}"
    return errors[0]


def sim_dataset(root: Path, seed: int = 3, frames: int = 12) -> Path:
    out = root / f"sim{seed}"
    generate(out, SimConfig(seed=seed, frames=frames, width=160, height=120, objects=8))
    return out


def write(path: Path, text: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def jsonl(path: Path, *records) -> Path:
    return write(path, "\n".join(r if isinstance(r, str) else json.dumps(r) for r in records) + "\n")


class Planted:
    """A pickle that makes a folder when unpickled: proof of code execution if the folder appears."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def planted_pickle(path: Path, marker: Path, wrap: str | None = None) -> Path:
    import torch

    payload = {"student": Planted(marker)} if wrap is None else {wrap: {"x": Planted(marker)}}
    torch.save(payload, path)
    return path
