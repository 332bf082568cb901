"""The trained encoder on disk: the teacher backbone as a bare state dict in the official DINO key layout
(what `extract --weights` / `--encoder vit` read), and a manifest beside it (`<stem>.json`) with the
architecture, the weights' sha256 and how the model was trained (command, data, seed, steps, final loss and
the collapse diagnostics)."""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import Any

import torch

from loss_slam_cli.atomic import write_bytes_atomic, write_text_atomic
from loss_slam_cli.errors import InputError
from loss_slam_cli.formats.encoder_model import EncoderModelManifest
from loss_slam_cli.formats.validation import parse, parse_json
from loss_slam_cli.input_files import read_text

MANIFEST_SCHEMA = "loss-slam/encoder-model"
MANIFEST_VERSION = 1


def manifest_path(weights: str | Path) -> Path:
    return Path(weights).with_suffix(".json")


def save_model(weights: str | Path, backbone: dict[str, torch.Tensor], manifest: dict[str, Any]) -> dict[str, Any]:
    """Write the weights (float32) and the manifest atomically; returns the manifest as written."""
    buf = io.BytesIO()
    torch.save({k: v.detach().float().contiguous().clone() for k, v in backbone.items()}, buf)
    data = buf.getvalue()
    full = {"schema": MANIFEST_SCHEMA, "version": MANIFEST_VERSION, "weights": Path(weights).name,
            "weights_sha256": hashlib.sha256(data).hexdigest(), "weights_bytes": len(data), **manifest}
    write_bytes_atomic(weights, data)
    write_text_atomic(manifest_path(weights), json.dumps(full, indent=2) + "\n")
    return full


def read_manifest(weights: str | Path) -> dict[str, Any]:
    """The manifest beside `weights`, checked against formats.EncoderModelManifest."""
    path = manifest_path(weights)
    if not path.exists():
        raise InputError(path, "no model manifest beside the weights")
    data = parse_json(read_text(path, "model manifest"), path)
    if not isinstance(data, dict) or data.get("schema") != MANIFEST_SCHEMA:
        raise InputError(path, f"not a {MANIFEST_SCHEMA} manifest")
    parse(EncoderModelManifest, data, path)
    return data
