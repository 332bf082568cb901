"""Where `eval` gets its trajectories: TUM / KITTI / EuRoC files, a pose topic or TF chain of a recording,
or the ground truth of a dataset (folder or bag)."""

from __future__ import annotations

from pathlib import Path

from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.evaluate.formats import read_trajectory_file
from loss_slam_cli.evaluate.topic_poses import TopicSpec, read_topic_trajectory
from loss_slam_cli.trajectory import Trajectory

# Files that are recordings, not trajectory text: their ground truth comes from a dataset reader.
RECORDING_SUFFIXES = {".bag", ".mcap", ".db3"}


def is_recording(path: Path) -> bool:
    return path.suffix.lower() in RECORDING_SUFFIXES or (path.is_dir() and (path / "metadata.yaml").is_file())


def load_estimate(path: str | Path, fmt: str = "auto", topic: TopicSpec | None = None) -> tuple[Trajectory, str]:
    """(trajectory, what it was read as: tum | kitti | euroc | topic) of an estimate file or recording."""
    path = Path(path)
    if topic is not None:
        return read_topic_trajectory(path, topic), "topic"
    if is_recording(path):
        raise UsageError(f"{path} is a recording: name the estimate's pose topic or TF chain with --est-topic")
    return read_trajectory_file(path, fmt)


def load_reference(
    path: str | Path, dataset: DatasetConfig | None = None, fmt: str = "auto", topic: TopicSpec | None = None
) -> tuple[Trajectory, str]:
    """A trajectory file, a topic of a recording, or the ground truth of anything `datasets.open_sequence` reads."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file or folder")
    if topic is not None:
        return read_topic_trajectory(path, topic), "topic"
    if path.is_file() and path.suffix.lower() not in RECORDING_SUFFIXES:
        return read_trajectory_file(path, fmt)
    try:
        from loss_slam_cli.datasets import open_sequence
    except ImportError:
        raise InputError(
            path, "is not a trajectory file, and this version has no dataset readers to take ground truth from"
        ) from None
    with open_sequence(path, dataset or DatasetConfig()) as sequence:
        groundtruth = sequence.groundtruth
    if groundtruth is None or len(groundtruth) == 0:
        raise InputError(path, "the dataset has no ground truth (for a bag, choose it with --ref-topic, "
                               "--groundtruth-topic or --groundtruth-frame)")
    return groundtruth, "dataset"


def read_estimate(path: str | Path, fmt: str = "auto", topic: TopicSpec | None = None) -> Trajectory:
    return load_estimate(path, fmt, topic)[0]


def read_reference(
    path: str | Path, dataset: DatasetConfig | None = None, fmt: str = "auto", topic: TopicSpec | None = None
) -> Trajectory:
    return load_reference(path, dataset, fmt, topic)[0]


def check_formats(estimate_format: str, reference_format: str, estimate: Path, reference: Path) -> None:
    """KITTI poses carry no time: they match only another KITTI file, pose by pose, of the same length."""
    if (estimate_format == "kitti") != (reference_format == "kitti"):
        kitti = estimate if estimate_format == "kitti" else reference
        raise UsageError(f"{kitti} is a KITTI pose file (no timestamps): compare it with another KITTI file only")
