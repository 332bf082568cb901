"""A finished `slam` run folder, read for the views: trajectories, landmarks, detections, the back end's
associations (associations.jsonl; runs made before it have none), and what the dataset (recorded in run.json,
else named in report.json) adds: ground truth, the sim's objects, keyframe images.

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
from loss_slam_cli.formats.associations import SCHEMA as ASSOCIATIONS_SCHEMA
from loss_slam_cli.formats.associations import AssociationsHeader, DetectionAssociation
from loss_slam_cli.formats.landmarks import LandmarksDocument
from loss_slam_cli.formats.report import SlamReport
from loss_slam_cli.formats.validation import parse, parse_json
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
class Association:
    """One detection's line of associations.jsonl, as the views draw it."""

    decision: str  # associated | new_landmark | rejected
    landmark: int | None  # final id (in landmarks.json when on_map)
    on_map: bool
    status: str | None  # confirmed | tentative | discarded; None: rejected
    components: tuple[tuple[int, float, bool], ...] = ()  # mixtures: (landmark, weight, on the map)
    winner: int | None = None
    rejected_by: str | None = None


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


def read_associations(path: Path) -> dict[tuple[int, int], Association]:
    """associations.jsonl -> {(frame_index, detection index): Association}; a malformed line is an InputError."""
    lines = [(n, ln) for n, ln in enumerate(read_text(path).splitlines(), start=1) if ln.strip()]
    header = parse_json(lines[0][1], path, "line 1") if lines else None
    if not isinstance(header, dict) or header.get("schema") != ASSOCIATIONS_SCHEMA:
        raise InputError(path, f"line 1: not a {ASSOCIATIONS_SCHEMA} header")
    parse(AssociationsHeader, header, path, "line 1")
    out = {}
    for n, line in lines[1:]:
        r = parse(DetectionAssociation, parse_json(line, path, f"line {n}"), path, f"line {n}")
        components = tuple((c.landmark, c.weight, c.landmark_status == "confirmed") for c in r.components)
        out[(r.frame_index, r.detection)] = Association(r.decision, r.landmark, r.on_map, r.landmark_status, components, r.winner, r.rejected_by)
    return out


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
    def associations(self) -> dict[tuple[int, int], Association] | None:
        """What the back end decided for each detection, or None for a run made before slam wrote it (or while
        slam is writing this one: a file older than trajectory.tum is an earlier run's)."""
        return read_associations(self.layout.associations) if self.has_associations else None

    @property
    def has_associations(self) -> bool:
        path = self.layout.associations
        return path.is_file() and path.stat().st_mtime >= self.layout.trajectory.stat().st_mtime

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
