"""The noise sweep's finished units, one JSON file each under SWEEP/cells/, so that a second run (serial or on
Ray, after a crash or a killed cluster job) reuses them. A file counts only when it holds the same unit made
from the same inputs (`inputs_key`: the detections file's bytes, the ground truth, the settings); JSON floats
round-trip exactly, so a reused cell gives the same tables, byte for byte, as a recomputed one."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

from loss_slam_cli.atomic import write_text_atomic
from loss_slam_cli.pipeline.experiment import SweepCell, SweepInputs, SweepUnit

CELLS_DIR = "cells"
SCHEMA = "loss-slam/sweep-cell"


def inputs_key(inputs: SweepInputs, detections_path: Path) -> str:
    h = hashlib.sha256()
    h.update(Path(detections_path).read_bytes())
    gt = inputs.groundtruth
    for array in (gt.timestamps, gt.positions, gt.quaternions):
        h.update(array.tobytes())
    settings = [dataclasses.asdict(inputs.cfg), inputs.focal_length, inputs.geometric_backend, inputs.t_max_diff]
    h.update(json.dumps(settings, sort_keys=True, default=str).encode())
    return h.hexdigest()


class CellStore:
    def __init__(self, sweep_dir: Path, key: str):
        self.root, self.key = Path(sweep_dir) / CELLS_DIR, key

    def path(self, unit: SweepUnit) -> Path:
        return self.root / unit.file_name

    def load(self, unit: SweepUnit) -> SweepCell | None:
        """The stored cell of `unit`, or None (missing, unreadable, or made from other inputs)."""
        try:
            doc = json.loads(self.path(unit).read_text())
            if doc.get("schema") != SCHEMA or doc.get("key") != self.key or doc.get("unit") != dataclasses.asdict(unit):
                return None
            return SweepCell(**doc["cell"])
        except (OSError, ValueError, TypeError, KeyError, AttributeError):
            return None

    def save(self, unit: SweepUnit, cell: SweepCell) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        doc = {"schema": SCHEMA, "key": self.key, "unit": dataclasses.asdict(unit), "cell": dataclasses.asdict(cell)}
        write_text_atomic(self.path(unit), json.dumps(doc, indent=1) + "\n")
