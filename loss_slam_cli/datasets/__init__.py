"""Dataset readers: one per source format, all yielding the same `Frame`.

    seq = open_sequence("rgbd_dataset_freiburg1_xyz")      # format guessed from the path
    frame = seq[0]                                         # Frame(t, rgb, depth, K, odometry)

The guess: a folder with `metadata.yaml` is a ROS2 bag, `*.bag` a ROS1 bag, `*.mcap` an MCAP
file, a folder with `rgb.txt` a TUM RGB-D folder; `DatasetConfig.format` (`--format`) overrides.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.datasets.sequence import Sequence, Stream
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.input_files import is_present


def _open_tum(path: Path, cfg: DatasetConfig) -> Sequence:
    from loss_slam_cli.datasets.tum import TumSequence

    return TumSequence(path, cfg)


def _open_rosbag(path: Path, cfg: DatasetConfig) -> Sequence:
    from loss_slam_cli.datasets.rosbag import open_rosbag

    return open_rosbag(path, cfg)


def _open_mcap(path: Path, cfg: DatasetConfig) -> Sequence:
    from loss_slam_cli.datasets.mcap_file import open_mcap

    if path.is_dir():  # a ROS2 bag folder with mcap storage read as plain MCAP
        files = sorted(path.glob("*.mcap"))
        if len(files) != 1:
            raise InputError(path, f"--format mcap needs one .mcap file, the folder holds {len(files)}")
        path = files[0]
    return open_mcap(path, cfg)


# format name -> opener; "rosbag1" and "rosbag2" share rosbags' AnyReader
READERS: dict[str, Callable[[Path, DatasetConfig], Sequence]] = {
    "tum": _open_tum,
    "rosbag1": _open_rosbag,
    "rosbag2": _open_rosbag,
    "mcap": _open_mcap,
}
FORMATS = ("auto", *READERS)


def guess_format(path: Path) -> str:
    """The reader for `path`, from its name and contents; InputError when nothing fits."""
    if not path.exists():
        raise InputError(path, "no such file or folder")
    if path.is_dir():
        # a folder or broken link in the name's place still says what the dataset is: its reader reports it
        if is_present(path / "metadata.yaml"):
            return "rosbag2"
        if is_present(path / "rgb.txt"):
            return "tum"
        inside = sorted(p.name for p in path.iterdir())
        if not inside:
            raise InputError(path, "empty folder: expected a TUM RGB-D folder (rgb.txt, depth.txt) or a ROS2 bag (metadata.yaml)")
        shown = ", ".join(inside[:8]) + (", ..." if len(inside) > 8 else "")
        raise InputError(
            path,
            f"not a dataset folder: no rgb.txt (TUM RGB-D) and no metadata.yaml (ROS2 bag); it holds {shown}",
        )
    suffix = path.suffix.lower()
    if suffix == ".bag":
        return "rosbag1"
    if suffix == ".mcap":
        return "mcap"
    if suffix == ".db3" or (path.parent / "metadata.yaml").is_file():
        return "rosbag2"
    raise InputError(path, "unknown dataset file: expected a .bag, a .mcap, a ROS2 bag folder or a TUM RGB-D folder")


def open_sequence(path: str | Path, cfg: DatasetConfig | None = None) -> Sequence:
    """Open a dataset; `cfg.format` ('auto' or a key of READERS) picks the reader."""
    cfg = cfg or DatasetConfig()
    path = Path(path)
    fmt = cfg.format or "auto"
    if fmt not in FORMATS:
        raise UsageError(f"--format {fmt}: unknown format (known: {', '.join(FORMATS)})")
    if fmt == "auto":
        fmt = guess_format(path)
    elif not path.exists():
        raise InputError(path, "no such file or folder")
    if fmt == "rosbag2" and path.is_file():
        path = path.parent  # a storage file inside a ROS2 bag folder
    return READERS[fmt](path, cfg)


__all__ = ["FORMATS", "READERS", "Sequence", "Stream", "guess_format", "open_sequence"]
