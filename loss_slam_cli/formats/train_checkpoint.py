"""The train-encoder checkpoint (OUT.ckpt, a torch file loaded with weights_only=True): its plain parts.

The tensors and the optimiser state are checked by loading them into the models; this model checks the
rest, so a checkpoint with a missing or mistyped entry is a one-line error, not a KeyError."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field

from loss_slam_cli.formats.validation import Open


class TrainCheckpoint(Open):
    format: Literal["loss-slam/dino-train-checkpoint"]
    version: Literal[1]
    config: dict[str, Any]
    data_fingerprint: str
    init_sha256: str = ""
    step: Annotated[int, Field(ge=0)]
    student: dict[str, Any]
    teacher: dict[str, Any]
    student_head: dict[str, Any]
    teacher_head: dict[str, Any]
    optimizer: dict[str, Any]
    center: Any
    history: list[dict[str, Any]]
