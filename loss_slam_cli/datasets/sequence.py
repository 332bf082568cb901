"""The protocol every dataset reader implements.

A `Sequence` is an indexable list of synchronised RGB-D `Frame`s. Opening one reads only the
indexes (file lists, message stamps and positions) and the first frame (to learn the image size);
`seq[i]` loads frame i from disk.
"""

from __future__ import annotations

import abc
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from loss_slam_cli.datasets.depth_units import DEFAULT_MAX_DEPTH, clean_depth
from loss_slam_cli.datasets.intrinsics import describe_intrinsics

if TYPE_CHECKING:  # kept out of the import path of `loss-slam info` errors (scipy is slow to import)
    from loss_slam_cli.datasets.tf_tree import TfBuffer
    from loss_slam_cli.frame import Frame
    from loss_slam_cli.trajectory import Trajectory


@dataclass(frozen=True)
class Stream:
    """One input stream of a sequence for `describe()`: a bag topic or a TUM index file."""

    name: str
    type: str
    count: int | None
    role: str = ""  # rgb | depth | camera_info | odometry | groundtruth, "+"-joined; "" = unused


@dataclass(frozen=True)
class PoseStream:
    """The poses of one pose topic (Odometry, PoseStamped, ...): which frame they move, in which frame."""

    topic: str
    msgtype: str
    trajectory: Trajectory  # T_parent_child at each message stamp
    parent_frame: str  # header.frame_id
    child_frame: str  # Odometry / TransformStamped child_frame_id; "" where the message names none
    covariance: np.ndarray | None = None  # (N,6) variances x y z rx ry rz; None where unset (all zero)


class Sequence(abc.ABC):
    """An RGB-D sequence: `len(seq)` frames, `seq[i]` -> Frame, plus the source's poses."""

    format: str = ""

    def __init__(self, path: Path):
        self.path = Path(path)

    @property
    def name(self) -> str:
        return self.path.stem if self.path.is_file() else self.path.name

    @abc.abstractmethod
    def __len__(self) -> int: ...

    @abc.abstractmethod
    def _load(self, index: int) -> Frame:
        """Load frame `index` (0 <= index < len)."""

    def __getitem__(self, index: int) -> Frame:
        n = len(self)
        if not isinstance(index, (int, np.integer)):
            raise TypeError(f"frame index must be an integer, got {type(index).__name__}")
        i = int(index) + n if index < 0 else int(index)
        if not 0 <= i < n:
            raise IndexError(f"frame {index} out of range (sequence has {n} frames)")
        return self._load(i)

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self._load(i)

    @property
    @abc.abstractmethod
    def timestamps(self) -> np.ndarray:
        """(N,) float64 seconds of the synchronised frames."""

    @property
    @abc.abstractmethod
    def K(self) -> np.ndarray:
        """3x3 intrinsics of the RGB images."""

    @property
    @abc.abstractmethod
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels."""

    @property
    def groundtruth(self) -> Trajectory | None:
        return None

    @property
    def odometry(self) -> Trajectory | None:
        """The source's own odometry (e.g. TUM odometry.txt, a bag's nav_msgs/Odometry topic)."""
        return None

    intrinsics_source: str = ""
    groundtruth_source: str = ""  # where `groundtruth` comes from and how it is the camera's (datasets/groundtruth.py)
    camera_frame: str = ""  # the images' header frame_id ("" where the source has no frames, e.g. TUM)
    tf: TfBuffer | None = None  # the recording's /tf and /tf_static
    pose_streams: dict[str, PoseStream] = {}  # every pose topic, by name
    odometry_stream_name: str = ""  # the pose topic chosen as odometry (sequence.odometry)

    def streams(self) -> list[Stream]:
        """The inputs the reader saw, for `describe()`."""
        return []

    def sync_summary(self) -> dict[str, Any] | None:
        """How the RGB and depth streams were matched (counts, tolerance), for `describe()`."""
        return None

    def close(self) -> None:
        """Release open files (bags keep their reader open for lazy loading)."""

    def __enter__(self) -> "Sequence":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def describe(self) -> dict[str, Any]:
        """A JSON-ready summary: what `loss-slam info` prints."""
        stamps = self.timestamps
        n = len(stamps)
        span = float(stamps[-1] - stamps[0]) if n else 0.0
        width, height = self.image_size

        def poses(traj: Trajectory | None, role: str) -> dict[str, Any] | None:
            if traj is None:
                return None
            source = next((s.name for s in self.streams() if role in s.role.split("+")), "")
            entry = {
                "source": source,
                "poses": len(traj),
                "start": float(traj.timestamps[0]),
                "end": float(traj.timestamps[-1]),
            }
            if role == "groundtruth" and self.groundtruth_source:
                entry["choice"] = self.groundtruth_source
            return entry

        return {
            "path": str(self.path),
            "name": self.name,
            "format": self.format,
            "reader": type(self).__name__,
            "frames": n,
            "start": float(stamps[0]) if n else None,
            "end": float(stamps[-1]) if n else None,
            "duration_s": span,
            "rate_hz": (n - 1) / span if n > 1 and span > 0 else None,
            "resolution": {"width": width, "height": height},
            "intrinsics": describe_intrinsics(self.K),
            "intrinsics_source": self.intrinsics_source,
            "groundtruth": poses(self.groundtruth, "groundtruth"),
            "odometry": poses(self.odometry, "odometry"),
            "sync": self.sync_summary(),
            "streams": [
                {"name": s.name, "type": s.type, "count": s.count, "role": s.role} for s in self.streams()
            ],
        }


class IndexedSequence(Sequence):
    """A reader that holds its whole index in memory once opened: frame stamps, K, image size,
    ground truth and odometry (whole trajectories and at each frame). Subclasses set these in __init__."""

    _stamps: np.ndarray
    _K: np.ndarray
    _size: tuple[int, int]
    _groundtruth: Trajectory | None = None
    _odometry: Trajectory | None = None
    _frame_odometry: np.ndarray | None = None  # (N,4,4) odometry at each frame's stamp
    _max_depth: float = DEFAULT_MAX_DEPTH

    def _frame(self, index: int, rgb: np.ndarray, depth: np.ndarray) -> Frame:
        from loss_slam_cli.frame import Frame

        odometry = self._frame_odometry[index] if self._frame_odometry is not None else None
        return Frame(float(self._stamps[index]), rgb, clean_depth(depth, self._max_depth), self._K.copy(), odometry)

    @property
    def timestamps(self) -> np.ndarray:
        return self._stamps.copy()

    @property
    def K(self) -> np.ndarray:
        return self._K.copy()

    @property
    def image_size(self) -> tuple[int, int]:
        return self._size

    @property
    def groundtruth(self) -> Trajectory | None:
        return self._groundtruth

    @property
    def odometry(self) -> Trajectory | None:
        return self._odometry
