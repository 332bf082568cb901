"""Where `eval` gets its trajectories: TUM files, or the ground truth of a dataset (folder or bag)."""

from __future__ import annotations

from pathlib import Path

from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.errors import InputError
from loss_slam_cli.trajectory import Trajectory, read_tum

# Files that are recordings, not trajectory text: their ground truth comes from a dataset reader.
RECORDING_SUFFIXES = {".bag", ".mcap", ".db3"}


def read_estimate(path: str | Path) -> Trajectory:
    return read_tum(path)


def read_reference(path: str | Path, dataset: DatasetConfig | None = None) -> Trajectory:
    """A TUM file, or the ground truth of anything `datasets.open_sequence` reads."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file or folder")
    if path.is_file() and path.suffix.lower() not in RECORDING_SUFFIXES:
        return read_tum(path)
    try:
        from loss_slam_cli.datasets import open_sequence
    except ImportError:
        raise InputError(
            path, "is not a TUM trajectory file, and this version has no dataset readers to take ground truth from"
        ) from None
    with open_sequence(path, dataset or DatasetConfig()) as sequence:
        groundtruth = sequence.groundtruth
    if groundtruth is None or len(groundtruth) == 0:
        raise InputError(path, "the dataset has no ground truth (for a bag, choose it with --groundtruth-topic)")
    return groundtruth
