"""A finished `slam` run folder, read for the views: trajectories, landmarks, detections, and what the
dataset (recorded in run.json, else named in report.json) adds: ground truth, the sim's objects, keyframe images.

Only files are read; no stage is imported. Missing optional parts (no report yet, no dataset, no
objects.json) come back as None; a missing trajectory or a malformed file is an InputError.
"""

from __future__ import annotations

import json
import logging
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from loss_slam_cli.detections import DetectionsFile, read_detections
from loss_slam_cli.errors import InputError
from loss_slam_cli.formats.landmarks import LandmarksDocument
from loss_slam_cli.formats.report import SlamReport
from loss_slam_cli.formats.validation import parse
from loss_slam_cli.input_files import read_text
from loss_slam_cli.pipeline.layout import RunLayout
from loss_slam_cli.trajectory import Trajectory, read_tum

OBJECTS = "objects.json"  # the sim's ground-truth objects, in the dataset folder
_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Landmark:
    id: int
    position: np.ndarray  # (3,) m, world = the run's frame
    covariance: np.ndarray  # (3,3) m^2
    frames: tuple[int, ...]  # frame_index of the keyframes that observed it
    gt_object_id: int | None = None


@dataclass(frozen=True)
class GroundTruthObject:
    id: int
    shape: str  # box | cylinder | ...
    center: np.ndarray  # (3,) m, sim world
    size: np.ndarray  # (3,) m: x, y, z extents (a cylinder: diameter, diameter, height)
    yaw: float  # rad about z

    def corners(self) -> np.ndarray:
        """(8,3) corners of the object's box (a cylinder: of its bounding box) in the world."""
        half = self.size / 2
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        return (signs * half) @ R.T + self.center

    @property
    def quaternion_xyzw(self) -> np.ndarray:
        return np.array([0.0, 0.0, np.sin(self.yaw / 2), np.cos(self.yaw / 2)])


def _json(path: Path) -> dict[str, Any]:
    """A JSON object (every file the views read is one)."""
    try:
        data = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise InputError(path, f"not valid JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(data, dict):
        raise InputError(path, f"expected a JSON object, not a JSON {type(data).__name__}")
    return data


def read_objects(path: Path) -> list[GroundTruthObject]:
    document = _json(path)
    try:
        return [
            GroundTruthObject(
                int(o["id"]),
                str(o.get("shape", "box")),
                np.asarray(o["center"], dtype=np.float64).reshape(3),
                np.asarray(o["size"], dtype=np.float64).reshape(3),
                float(o.get("yaw", 0.0)),
            )
            for o in document["objects"]
        ]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(path, f"malformed objects ({exc})") from None


@dataclass
class RunFolder:
    path: Path
    groundtruth_override: Trajectory | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        self.layout = RunLayout(self.path)
        if not self.path.is_dir():
            raise InputError(self.path, "no such run folder")
        if not self.layout.trajectory.is_file():
            raise InputError(self.path, f"not a finished slam run: no {self.layout.trajectory.name}")

    @cached_property
    def trajectory(self) -> Trajectory:
        return read_tum(self.layout.trajectory)

    @cached_property
    def odometry(self) -> Trajectory | None:
        path = self.layout.odometry
        return read_tum(path) if path.is_file() else None

    @cached_property
    def landmarks(self) -> list[Landmark]:
        path = self.layout.landmarks
        if not path.is_file():
            return []
        document = parse(LandmarksDocument, _json(path), path)  # the schema slam writes
        return [Landmark(lm.id, np.asarray(lm.position, dtype=np.float64), np.asarray(lm.covariance, dtype=np.float64),
                         tuple(lm.frames), lm.gt_object_id) for lm in document.landmarks]

    @cached_property
    def report(self) -> dict[str, Any] | None:
        """report.json, unless it is older than trajectory.tum (then it belongs to an earlier run in this folder,
        e.g. while slam is writing this one's outputs)."""
        path = self.layout.report
        if not path.is_file() or path.stat().st_mtime < self.layout.trajectory.stat().st_mtime:
            return None
        report = _json(path)
        parse(SlamReport, report, path)
        return report

    @cached_property
    def dataset(self) -> Path | None:
        """run.json's record of the dataset (an absolute path), else report.json's (as given to slam, maybe
        relative to where it ran); a dataset named but not there is said, not silently left out of the view."""
        from loss_slam_cli.pipeline.run_inputs import read_run_inputs

        recorded = read_run_inputs(self.layout)
        named = [str(p) for p in (recorded and recorded.dataset_path, (self.report or {}).get("dataset")) if p]
        for name in named:
            if Path(name).exists():
                return Path(name)
        if named:
            _log.warning(f"{self.path}: its dataset {named[0]} is not there: the view has no keyframe images and "
                         "no ground truth")
        return None

    @cached_property
    def detections_path(self) -> Path | None:
        own = self.layout.detections
        if own.is_file():
            return own
        named = ((self.report or {}).get("detections") or {}).get("path")
        return Path(named) if named and Path(named).is_file() else None

    @cached_property
    def detections(self) -> DetectionsFile | None:
        return read_detections(self.detections_path) if self.detections_path else None

    @cached_property
    def objects(self) -> list[GroundTruthObject] | None:
        for folder in (self.dataset, self.path):
            if folder is not None and folder.is_dir() and (folder / OBJECTS).is_file():
                return read_objects(folder / OBJECTS)
        return None

    @cached_property
    def groundtruth(self) -> Trajectory | None:
        if self.groundtruth_override is not None:
            return self.groundtruth_override
        if self.dataset is None:
            return None
        with self.open_dataset() as sequence:
            return sequence.groundtruth

    @cached_property
    def dataset_config(self):
        """The dataset options the run was made with (RUN/run.json, written by pipeline/run_inputs.py)."""
        import dataclasses

        from loss_slam_cli.config import DatasetConfig

        path = self.layout.inputs
        if not path.is_file():
            return DatasetConfig()
        recorded = ((_json(path).get("config") or {}).get("dataset")) or {}
        known = {f.name for f in dataclasses.fields(DatasetConfig)}
        return dataclasses.replace(DatasetConfig(), **{k: v for k, v in recorded.items() if k in known})

    @contextmanager
    def open_dataset(self) -> Iterator[Any]:
        from loss_slam_cli.datasets import open_sequence

        if self.dataset is None:
            raise InputError(self.path, "report.json names no dataset that exists here")
        with open_sequence(self.dataset, self.dataset_config) as sequence:
            yield sequence

    @property
    def name(self) -> str:
        return self.path.name
