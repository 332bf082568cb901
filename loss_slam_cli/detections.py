"""Object detections: the contract between `segment` (or the sim's oracle) and `slam`.

File format (JSON Lines, UTF-8), schema `loss-slam/detections`, version 1 (models: formats/detections.py,
JSON Schema: docs/schemas/detections.schema.json):

    line 1 (header): {"schema": "loss-slam/detections", "version": 1, "latent_dim": D,
                      "source": "segment" | "oracle" | "closed-set", "encoder": "...",
                      "units": {...}, "coordinate_frames": {...}, ...}
    each next line, one frame: {"frame_index": i, "timestamp": t, "image_size": [W, H],
                                 "dropped_no_depth": n, "objects": [ {...}, ... ]}

An object: latent (D floats, L2-normalised), pixel [u, v] (mask centroid), bbox [x0, y0, x1, y1]
(pixels, inclusive-exclusive), area (pixels), bearing (unit 3-vector, camera optical frame),
range (m), point (bearing * range, camera frame, m), depth_spread (m, MAD of depth inside the mask),
cluster (k-means cluster id, -1 where not from clustering), saliency (mean saliency of the cluster),
and optionally gt_object_id (sim only: the ground-truth object it came from), class_id and score
(closed-set only: the external detector's class and confidence).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from loss_slam_cli.atomic import write_text_atomic
from loss_slam_cli.errors import InputError
from loss_slam_cli.formats.detections import COORDINATE_FRAMES, SCHEMA, UNITS, VERSION, DetectionsHeader, FrameRecord
from loss_slam_cli.formats.validation import parse, parse_json
from loss_slam_cli.input_files import read_text
from loss_slam_cli.plausibility import check_detection_frames


@dataclass
class Detection:
    latent: np.ndarray
    pixel: tuple[float, float]
    bbox: tuple[int, int, int, int]
    area: int
    bearing: np.ndarray
    range: float
    point: np.ndarray
    depth_spread: float = 0.0
    cluster: int = -1
    saliency: float = 0.0
    gt_object_id: int | None = None
    class_id: int | None = None
    score: float | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "latent": [round(float(x), 7) for x in self.latent],
            "pixel": [round(float(self.pixel[0]), 3), round(float(self.pixel[1]), 3)],
            "bbox": [int(x) for x in self.bbox],
            "area": int(self.area),
            "bearing": [round(float(x), 9) for x in self.bearing],
            "range": round(float(self.range), 6),
            "point": [round(float(x), 6) for x in self.point],
            "depth_spread": round(float(self.depth_spread), 6),
            "cluster": int(self.cluster),
            "saliency": round(float(self.saliency), 6),
        }
        if self.gt_object_id is not None:
            out["gt_object_id"] = int(self.gt_object_id)
        if self.class_id is not None:
            out["class_id"] = int(self.class_id)
        if self.score is not None:
            out["score"] = round(float(self.score), 6)
        return out

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "Detection":
        return cls(
            latent=np.asarray(d["latent"], dtype=np.float64),
            pixel=(float(d["pixel"][0]), float(d["pixel"][1])),
            bbox=tuple(int(x) for x in d["bbox"]),  # type: ignore[arg-type]
            area=int(d["area"]),
            bearing=np.asarray(d["bearing"], dtype=np.float64),
            range=float(d["range"]),
            point=np.asarray(d["point"], dtype=np.float64),
            depth_spread=float(d.get("depth_spread", 0.0)),
            cluster=int(d.get("cluster", -1)),
            saliency=float(d.get("saliency", 0.0)),
            gt_object_id=d.get("gt_object_id"),
            class_id=d.get("class_id"),
            score=None if d.get("score") is None else float(d["score"]),
        )


@dataclass
class FrameDetections:
    frame_index: int
    timestamp: float
    objects: list[Detection] = field(default_factory=list)
    image_size: tuple[int, int] = (0, 0)
    dropped_no_depth: int = 0
    dropped_beyond_range: tuple[int, ...] = ()  # in memory only: file indices `keep_within_range` removed

    def file_indices(self) -> list[int]:
        """The index in the file's frame of each object held now (they keep their order)."""
        dropped = set(self.dropped_beyond_range)
        return [i for i in range(len(self.objects) + len(dropped)) if i not in dropped]

    def to_json(self) -> dict[str, Any]:
        return {
            "frame_index": int(self.frame_index),
            "timestamp": float(self.timestamp),
            "image_size": [int(self.image_size[0]), int(self.image_size[1])],
            "dropped_no_depth": int(self.dropped_no_depth),
            "objects": [o.to_json() for o in self.objects],
        }


@dataclass
class DetectionsFile:
    header: dict[str, Any]
    frames: list[FrameDetections]

    @property
    def latent_dim(self) -> int:
        return int(self.header["latent_dim"])


def format_detections(frames: Iterable[FrameDetections], latent_dim: int, source: str, **header: Any) -> str:
    head = {"schema": SCHEMA, "version": VERSION, "latent_dim": int(latent_dim), "source": source,
            "units": dict(UNITS), "coordinate_frames": dict(COORDINATE_FRAMES), **header}
    lines = [json.dumps(head, sort_keys=True)]
    lines.extend(json.dumps(f.to_json(), separators=(",", ":")) for f in frames)
    return "\n".join(lines) + "\n"


def write_detections(
    path: str | Path, frames: Iterable[FrameDetections], latent_dim: int, source: str, **header: Any
) -> None:
    """Write a detections file atomically."""
    write_text_atomic(path, format_detections(frames, latent_dim, source, **header))


def read_detections(path: str | Path) -> DetectionsFile:
    """Read and validate a detections file (formats/detections.py); every problem is a one-line InputError."""
    path = Path(path)
    text = read_text(path, "detections file")
    lines = [(n, ln) for n, ln in enumerate(text.splitlines(), start=1) if ln.strip()]
    if not lines:
        raise InputError(path, "empty detections file")
    raw_header = parse_json(lines[0][1], path, f"line {lines[0][0]}")
    if not isinstance(raw_header, dict) or raw_header.get("schema") != SCHEMA:
        raise InputError(path, f"line {lines[0][0]}: not a {SCHEMA} header")
    if raw_header.get("version") != VERSION:
        raise InputError(path, f"unsupported detections version {raw_header.get('version')} (this build reads {VERSION})")
    dim = parse(DetectionsHeader, raw_header, path, f"line {lines[0][0]}").latent_dim
    frames = []
    for lineno, line in lines[1:]:
        record = parse(FrameRecord, parse_json(line, path, f"line {lineno}"), path, f"line {lineno}")
        for i, o in enumerate(record.objects):
            if len(o.latent) != dim:
                raise InputError(path, f"line {lineno}: objects[{i}].latent of length {len(o.latent)}, header says {dim}")
        frames.append(_frame(record))
    check_detection_frames(frames, dim, path)
    return DetectionsFile(raw_header, frames)


def within_range(objects: Iterable[Detection], max_depth: float) -> list[Detection]:
    """The detections no farther than `max_depth` (beyond it depth is no reading: never a landmark)."""
    return [d for d in objects if d.range <= max_depth]


def keep_within_range(frames: Iterable[FrameDetections], max_depth: float) -> None:
    """`within_range` on every frame, in place; each frame remembers which of its file's objects it dropped."""
    for f in frames:
        kept = within_range(f.objects, max_depth)
        if len(kept) < len(f.objects):
            f.dropped_beyond_range = tuple(i for i, d in enumerate(f.objects) if d.range > max_depth)
        f.objects[:] = kept


def as_written(frame: FrameDetections) -> FrameDetections:
    """The frame as a reader of its detections file will see it (every value rounded as written), so a consumer
    fed in memory (the streamed back end) computes exactly what one fed the file does."""
    record = parse(FrameRecord, json.loads(json.dumps(frame.to_json())), "<detections in memory>", f"frame {frame.frame_index}")
    return _frame(record)


def _frame(record: FrameRecord) -> FrameDetections:
    objects = [
        Detection(
            latent=np.asarray(o.latent, dtype=np.float64), pixel=(o.pixel[0], o.pixel[1]),
            bbox=tuple(o.bbox),  # type: ignore[arg-type]
            area=o.area, bearing=np.asarray(o.bearing, dtype=np.float64), range=o.range,
            point=np.asarray(o.point, dtype=np.float64), depth_spread=o.depth_spread, cluster=o.cluster,
            saliency=o.saliency, gt_object_id=o.gt_object_id, class_id=o.class_id, score=o.score,
        )
        for o in record.objects
    ]
    return FrameDetections(record.frame_index, record.timestamp, objects,
                           (record.image_size[0], record.image_size[1]), record.dropped_no_depth)
