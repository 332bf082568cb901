"""associations.jsonl (JSON Lines, schema `loss-slam/associations` v1), written by `slam`: what became of
each detection of detections.jsonl.

Line 1 is the header; every next line one detection, in the detections file's order. Landmark ids are
landmarks.json's (after duplicate merging: a detection of a merged landmark names its survivor); a landmark
that is not on the map says so in `landmark_status` (`tentative`: never confirmed; `discarded`: its
confirmation window passed) and `on_map` is false.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from loss_slam_cli.formats.validation import Finite, NonNegative, Open, Strict

SCHEMA = "loss-slam/associations"
VERSION = 1

UNITS = {
    "timestamp": "s",
    "cosine": "cosine similarity of the detection's and the landmark's unit latents (the latent gate: > alpha)",
    "d2": "squared Mahalanobis distance of the bearing-range residual, 3 dof (the gate: < chi2.ppf(beta, 3))",
    "gate_weight": "probability: the measurement likelihood N(r; 0, C) normalised over the hypotheses kept",
    "prior_weight": "probability: the mixture component's weight w_i in the factor",
    "weight": "probability: softmax(-c_i), c_i = 0.5 |e_i|^2 - log w_i at the final estimate "
              "(EM: the E-step responsibility; MM: the normalised component likelihood, `winner` = argmin c_i)",
}
COORDINATE_FRAMES = {
    "detection": "index into `objects` of the detections.jsonl line with this frame_index",
    "keyframe": "pose index: the line of trajectory.tum (null: the frame was not a keyframe)",
    "landmark": "id in landmarks.json",
}

Id = Annotated[int, Field(ge=0)]
LandmarkStatus = Literal["confirmed", "tentative", "discarded"]


class AssociationsHeader(Open):
    """Line 1."""

    schema_: Literal["loss-slam/associations"] = Field(alias="schema")
    version: Literal[1]
    backend: str
    detections: str = ""  # the detections file the run read
    units: dict[str, str] | None = None
    coordinate_frames: dict[str, str] | None = None


class CandidateRecord(Strict):
    """A landmark within the search radius of the detection, and what the gates did with it."""

    landmark: Id
    decided_landmark: Id  # its id when the gates looked at it (before merges)
    landmark_status: LandmarkStatus
    outcome: Literal["accepted", "latent", "mahalanobis", "same_frame"]
    cosine: Finite | None = None  # null: geometric-only run
    d2: NonNegative | None = None  # null: the latent gate stopped it first
    gate_weight: NonNegative | None = None  # accepted candidates only


class ComponentRecord(Strict):
    """One component of the detection's max-mixture or EM factor."""

    landmark: Id
    landmark_status: LandmarkStatus
    prior_weight: NonNegative
    weight: NonNegative


class DetectionAssociation(Strict):
    """Each line after the header: one detection."""

    frame_index: Id
    timestamp: Finite
    detection: Id
    keyframe: Id | None
    decision: Literal["associated", "new_landmark", "rejected"]
    rejected_by: Literal["max_depth", "no_odometry"] | None = None
    landmark: Id | None = None  # null: rejected
    landmark_status: LandmarkStatus | None = None
    on_map: bool = False
    decided_landmark: Id | None = None
    factor: Literal["plain", "max_mixture", "em"] | None = None
    gt_object_id: int | None = None
    candidates: list[CandidateRecord] = []
    components: list[ComponentRecord] = []  # max-mixture and EM factors only
    winner: Id | None = None
