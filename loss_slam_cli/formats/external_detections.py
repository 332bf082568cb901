"""The closed-set baseline's input: an external detector's file (schema `loss-slam/external-detections` v1).

The format is described in segment/closed_set.py; these models check its structure (the header, each frame
record, each object), the reader there turns them into masks.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import ConfigDict, Field, model_validator

from loss_slam_cli.formats.validation import Finite, Open

Count = Annotated[int, Field(ge=0)]


class RleMask(Open):
    size: Annotated[list[Count], Field(min_length=2, max_length=2)]
    counts: list[int] | str


class ExternalObjectRecord(Open):
    class_id: Count
    score: Finite = 1.0
    bbox: Annotated[list[Finite], Field(min_length=4, max_length=4)] | None = None
    mask: str | RleMask | None = None

    @model_validator(mode="after")
    def _mask_or_box(self) -> "ExternalObjectRecord":
        if self.bbox is None and self.mask is None:
            raise ValueError("an object needs a mask or a bbox")
        if self.bbox is not None and not (self.bbox[2] > self.bbox[0] and self.bbox[3] > self.bbox[1]):
            raise ValueError("bbox must be [x0, y0, x1, y1] with x1 > x0 and y1 > y0")
        return self


class ExternalFrameRecord(Open):
    frame_index: Count | None = None
    timestamp: Finite | None = None
    objects: list[ExternalObjectRecord]

    @model_validator(mode="after")
    def _names_a_frame(self) -> "ExternalFrameRecord":
        if self.frame_index is None and self.timestamp is None:
            raise ValueError("a frame needs frame_index or timestamp")
        return self


class ExternalHeader(Open):
    """The optional first line; a line with `objects` is a frame, never the header."""

    model_config = ConfigDict(json_schema_extra={"not": {"required": ["objects"]}})
    schema_: Literal["loss-slam/external-detections"] = Field("loss-slam/external-detections", alias="schema")
    version: Literal[1] = 1
    num_classes: Count = 0
    class_names: list[str] = []


class ExternalDocument(ExternalHeader):
    """The one-document form: the header's keys and a `frames` list."""

    frames: list[ExternalFrameRecord]
