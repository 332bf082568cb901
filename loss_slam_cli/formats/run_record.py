"""RUN/run.json (schema `loss-slam/run` v2): the dataset and the resolved settings of the stages run so far.

v2: the [segment] fields a preset fills are 0 / -1 when unset (segment/presets.py PRESET_FIELDS); a v1 record
held the paper's value there, which its preset replaced, and is read that way (pipeline/run_inputs.py).

The envelope is checked by `RunRecord`; each recorded config section by the config's own section models
(formats/config_sections.py), so a record holds nothing a --config file could not. Keys of a section that
this version does not know (a record written by another version) are left out, not errors."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field

from loss_slam_cli.formats.validation import Strict

SCHEMA = "loss-slam/run"
VERSION = 2
STAGES = ("dataset", "extract", "segment", "slam")


class RecordedDataset(Strict):
    path: Annotated[str, Field(min_length=1, description="absolute path of the recording")]
    format: Annotated[str, Field(min_length=1, description="the reader that opened it: tum, rosbag1, ...")]


class RunRecord(Strict):
    schema_: Literal["loss-slam/run"] = Field(alias="schema")
    version: Literal[1, 2]
    loss_slam_version: str
    dataset: RecordedDataset
    stages: list[Literal[STAGES]]  # type: ignore[valid-type]
    config: dict[Literal["dataset", "extract", "segment", "slam"], dict[str, Any]]
