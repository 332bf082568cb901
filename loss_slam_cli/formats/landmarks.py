"""landmarks.json (schema `loss-slam/landmarks` v1), written by `slam`.

`landmarks_document(doc)` adds the units and coordinate frames to a document a writer built and checks it
against the model, so what is written is what the published schema says; files without them still read.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field

from loss_slam_cli.formats.validation import Finite, Open, Strict, Vec3, parse

UNITS = {
    "position": "m",
    "covariance": "m^2 (3x3, marginal of the position from iSAM2)",
    "latent": "unit vector (L2-normalised)",
    "timestamp": "s",
}
COORDINATE_FRAMES = {
    "position": "world: the odometry's frame; the first keyframe's odometry pose is the prior",
    "covariance": "world axes",
}


class Seen(Strict):
    keyframe: Annotated[int, Field(ge=0)]
    frame_index: Annotated[int, Field(ge=0)]
    timestamp: Finite


class Landmark(Strict):
    id: Annotated[int, Field(ge=0)]
    position: Vec3
    covariance: Annotated[list[Vec3], Field(min_length=3, max_length=3)]
    latent: list[Finite]
    observations: Annotated[int, Field(ge=0)]
    first_seen: Seen
    last_seen: Seen
    frames: list[Annotated[int, Field(ge=0)]]
    gt_object_id: int | None = None


class LandmarksDocument(Open):
    schema_: Literal["loss-slam/landmarks"] = Field(alias="schema")
    version: Literal[1]
    backend: str
    latent_dim: Annotated[int, Field(ge=1)]
    frame: str = ""
    units: dict[str, str] | None = None
    coordinate_frames: dict[str, str] | None = None
    landmarks: list[Landmark]


def landmarks_document(doc: dict[str, Any]) -> dict[str, Any]:
    """`doc` with `units` and `coordinate_frames` added, checked against LandmarksDocument (raises InputError)."""
    out = {**doc, "units": dict(UNITS), "coordinate_frames": dict(COORDINATE_FRAMES)}
    parse(LandmarksDocument, out, "landmarks.json")
    return out
