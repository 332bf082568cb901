"""Checks made before any long work: a run that cannot finish fails in the first second, not after the front end."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from loss_slam_cli.config import Config
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.slam.odometry_source import parse_odometry_spec


def check_writable(root: Path) -> None:
    """The run folder exists (or can be made) and takes files."""
    if root.exists() and not root.is_dir():
        raise InputError(root, "the run folder is a file")
    try:
        root.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-check-", dir=root)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(root, f"cannot write the run folder ({exc.strerror or exc})") from None


def check_odometry(cfg: Config, sequence, dataset_name: str) -> None:
    """The odometry the options ask for exists in this dataset."""
    spec = parse_odometry_spec(cfg.slam.odometry, cfg.slam.seed)
    if spec.kind == "noisy-gt" and sequence.groundtruth is None:
        raise UsageError(f"--odometry {spec.label} ([slam] odometry): {dataset_name} has no ground truth to perturb")
    if spec.kind == "dataset" and sequence.odometry is None:
        raise UsageError(
            f"{dataset_name} has no odometry of its own: pass --odometry noisy-gt:M or --odometry FILE.tum ([slam] odometry)"
        )


def check_intrinsics(sequence, dataset_name: str) -> None:
    """The front end lifts masks to 3-D: it needs K."""
    if sequence.K is None:  # readers raise their own, more precise error where they can
        raise UsageError(f"{dataset_name}: no camera intrinsics: pass --intrinsics fx,fy,cx,cy ([dataset] intrinsics)")
