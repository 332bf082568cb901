"""Encoder weights shipped inside the package (each `NAME.pth` with its manifest `NAME.json`, made by
`loss-slam train-encoder`; see docs/encoders.md)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def shipped_weights(name: str) -> Path:
    """Path of the shipped `NAME.pth` (it may not exist in a source tree that was never trained)."""
    return Path(str(resources.files(__package__).joinpath(f"{name}.pth")))
