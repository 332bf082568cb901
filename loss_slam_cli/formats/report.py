"""report.json (schema `loss-slam/slam-report` v1), written by `slam`: open-ended, the named parts are checked.

`report_document(report)` adds the units and frames and the `complete` flag (issue 12: a report says whether
the run's outputs are whole) and checks the result against SlamReport.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field

from loss_slam_cli.formats.validation import Open, parse

SCHEMA = "loss-slam/slam-report"
VERSION = 1
UNITS = {
    "*_seconds, stage_seconds": "s",
    "*_ms": "ms",
    "*_m, ape_vs_groundtruth": "m",
    "*_rad": "rad",
    "peak_rss_mb": "MiB",
    "keyframes_per_second": "1/s",
}
COORDINATE_FRAMES = {
    "trajectory.tum, odometry.tum": "T_world_cam of the camera optical frame; world = the odometry's frame",
    "landmarks.json": "positions in the world frame",
    "ape_vs_groundtruth": "against `groundtruth`, T_world_cam of the camera optical frame (its source, and how it is the camera's)",
}

Count = Annotated[int, Field(ge=0)]


class KeyframeCounts(Open):
    total: Count
    used: Count
    skipped_no_odometry: Count = 0


class DetectionsSource(Open):
    path: str | None = None


class SlamReport(Open):
    schema_: Literal["loss-slam/slam-report"] = Field(alias="schema")
    version: Literal[1]
    dataset: str | None = None  # as given to slam (run.json records it resolved)
    backend: str
    odometry: str
    groundtruth: str | None = None  # where the ground truth of ape_vs_groundtruth came from
    detections: DetectionsSource | None = None
    keyframes: KeyframeCounts
    landmarks: Count
    complete: bool | None = None
    units: dict[str, str] | None = None
    coordinate_frames: dict[str, str] | None = None


def report_document(report: dict[str, Any], complete: bool = True) -> dict[str, Any]:
    """The report as written: schema and version first, units, frames and `complete` added; checked."""
    out = {"schema": SCHEMA, "version": VERSION, **report, "complete": complete, "units": dict(UNITS),
           "coordinate_frames": dict(COORDINATE_FRAMES)}
    parse(SlamReport, out, "report.json")
    return out
