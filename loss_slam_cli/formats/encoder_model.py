"""The encoder model manifest (`<weights>.json` beside a trained ViT, schema `loss-slam/encoder-model` v1)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field

from loss_slam_cli.formats.validation import Open

Positive = Annotated[int, Field(ge=1)]


class ModelArch(Open):
    patch_size: Positive
    embed_dim: Positive
    depth: Positive
    num_heads: Positive
    mlp_ratio: Annotated[float, Field(gt=0)] = 4.0
    img_size: Positive = 224
    qkv_bias: bool = True


class EncoderModelManifest(Open):
    schema_: Literal["loss-slam/encoder-model"] = Field(alias="schema")
    version: Literal[1]
    weights: str = ""
    weights_sha256: str = ""
    arch: ModelArch
    training: dict[str, Any] | None = None
