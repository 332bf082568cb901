"""The detections file (JSON Lines, schema `loss-slam/detections` v1): its header line and its frame lines.

Units and coordinate frames are written into the header (`units`, `coordinate_frames`) since this version of the writer; files
without them are read as before (their meaning was always the same: see UNITS and COORDINATE_FRAMES).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from loss_slam_cli.formats.validation import Finite, NonNegative, Open, Strict, Vec3

SCHEMA = "loss-slam/detections"
VERSION = 1

UNITS = {
    "timestamp": "s",
    "image_size": "px [width, height]",
    "pixel": "px [u, v], origin at the top-left image corner",
    "bbox": "px [x0, y0, x1, y1), inclusive-exclusive",
    "area": "px^2",
    "bearing": "unit vector",
    "range": "m",
    "point": "m",
    "depth_spread": "m (median absolute deviation of the depth inside the mask)",
    "latent": "unit vector (L2-normalised)",
}
COORDINATE_FRAMES = {
    "bearing": "camera optical frame (x right, y down, z forward)",
    "point": "camera optical frame (x right, y down, z forward), point = bearing * range",
    "pixel": "image of the dataset's colour camera",
}


class DetectionsHeader(Open):
    """Line 1. Writers add their own keys (intrinsics, encoder, world, ...), which are kept."""

    schema_: Literal["loss-slam/detections"] = Field(alias="schema")
    version: Literal[1]
    latent_dim: Annotated[int, Field(ge=1)]
    source: str = ""
    units: dict[str, str] | None = None
    coordinate_frames: dict[str, str] | None = None


class DetectionRecord(Strict):
    latent: Annotated[list[Finite], Field(min_length=1)]
    pixel: Annotated[list[Finite], Field(min_length=2, max_length=2)]
    bbox: Annotated[list[int], Field(min_length=4, max_length=4)]
    area: Annotated[int, Field(ge=0)]
    bearing: Vec3
    range: NonNegative
    point: Vec3
    depth_spread: NonNegative = 0.0
    cluster: int = -1
    saliency: Finite = 0.0
    gt_object_id: int | None = None
    class_id: Annotated[int, Field(ge=0)] | None = None
    score: Finite | None = None


class FrameRecord(Strict):
    """Each line after the header: one keyframe's detections."""

    frame_index: Annotated[int, Field(ge=0)]
    timestamp: Finite
    image_size: Annotated[list[Annotated[int, Field(ge=0)]], Field(min_length=2, max_length=2)] = [0, 0]
    dropped_no_depth: Annotated[int, Field(ge=0)] = 0
    objects: list[DetectionRecord]
