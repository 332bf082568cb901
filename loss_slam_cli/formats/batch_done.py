"""RUN/batch_done.json, written by `batch` when a recording is done: the inputs' key and the table line."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from loss_slam_cli.formats.validation import Finite, Open


class BatchSummary(Open):
    keyframes: Annotated[int, Field(ge=0)]
    landmarks: Annotated[int, Field(ge=0)]
    ape_unaligned_m: Finite | None
    run: str


class BatchDone(Open):
    key: str
    summary: BatchSummary
