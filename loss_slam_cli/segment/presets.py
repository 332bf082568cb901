"""Named parameter sets for `segment`: `paper` (the authors' values) and `fast`.

A preset only changes the parameters a user left at their paper value, so an explicit setting (config
file or flag) always wins, except one that repeats the paper value itself. Why `fast` exists and what it
costs in accuracy: docs/segment.md and bench/results/segment.json.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from loss_slam_cli.config import SegmentConfig
from loss_slam_cli.errors import UsageError

PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "fast": {"niter": 20, "nredo": 1, "grabcut_roi_margin": 24},
}


def apply_preset(cfg: SegmentConfig) -> SegmentConfig:
    """The configuration with its preset's values filled in where the paper value is still set."""
    if cfg.preset not in PRESETS:
        raise UsageError(f"unknown segment preset '{cfg.preset}' (known: {', '.join(PRESETS)})")
    paper = SegmentConfig()
    updates = {k: v for k, v in PRESETS[cfg.preset].items() if getattr(cfg, k) == getattr(paper, k)}
    return dataclasses.replace(cfg, **updates)
