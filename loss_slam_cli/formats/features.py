"""The feature-store manifest (RUN/features/manifest.json, format "loss-slam features" v1) written by `extract`."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from loss_slam_cli.formats.validation import Finite, Open


class EncoderDescription(Open):
    name: str
    descriptor_dim: Annotated[int, Field(ge=1)] | None = None


class DatasetIdentity(Open):
    """Which dataset the features were made from (compared by `plausibility.check_same_dataset`)."""

    path: str
    format: str = ""
    frames: Annotated[int, Field(ge=0)] | None = None


class FeatureManifest(Open):
    """What `extract` writes. Readers need only some keys (segment: frames, dataset, encoder): the others are
    checked where present, so a store written by hand with the keys a reader needs stays readable."""

    format: Literal["loss-slam features"] = "loss-slam features"
    version: Literal[1] = 1
    encoder: EncoderDescription | None = None
    parameters: dict[str, Any] = {}
    dataset: DatasetIdentity | None = None
    frames: list[Annotated[int, Field(ge=0)]] | None = None
    timestamps: list[Finite] | None = None
    complete: bool = False

    @model_validator(mode="after")
    def _one_stamp_per_frame(self) -> "FeatureManifest":
        if self.frames is not None and self.timestamps is not None and len(self.frames) != len(self.timestamps):
            raise ValueError(f"{len(self.frames)} frames but {len(self.timestamps)} timestamps")
        return self
