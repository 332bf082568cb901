"""Checks made before any long work: a run that cannot finish fails in the first second, not after the front end."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from loss_slam_cli.config import Config
from loss_slam_cli.errors import InputError, UsageError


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


def check_odometry(cfg: Config, sequence) -> str:
    """The odometry the options ask for (or the automatic choice) exists in this dataset; returns its label."""
    from loss_slam_cli.odometry import check_odometry_available

    return check_odometry_available(sequence, cfg.dataset, cfg.slam)


def check_intrinsics(sequence, dataset_name: str) -> None:
    """The front end lifts masks to 3-D: it needs K, and a K that fits the images."""
    from loss_slam_cli.plausibility import check_intrinsics as check_fits

    if sequence.K is None:  # readers raise their own, more precise error where they can
        raise UsageError(f"{dataset_name}: no camera intrinsics: pass --intrinsics fx,fy,cx,cy ([dataset] intrinsics)")
    check_fits(sequence.K, sequence.image_size, dataset_name)


MIN_KEYFRAMES = 3  # fewer give no SE(3) alignment and no map worth the name


def check_keyframes(odometry, source: str | Path) -> None:
    """Enough keyframes have odometry for a run."""
    usable = int(odometry.valid.sum())
    if usable < MIN_KEYFRAMES:
        raise InputError(source, f"only {usable} keyframes with odometry: slam needs at least {MIN_KEYFRAMES}")
