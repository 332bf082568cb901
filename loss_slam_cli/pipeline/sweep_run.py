"""Running a noise sweep's units: the stored ones reused, the rest computed in this process or as Ray tasks
(`experiment.run_cell` either way), each saved as it finishes; then the tables."""

from __future__ import annotations

import dataclasses
import json
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from loss_slam_cli.atomic import write_text_atomic
from loss_slam_cli.config import SlamConfig

from loss_slam_cli.pipeline.distributed.units import UnitFailure, run_on_ray, run_serial
from loss_slam_cli.pipeline.experiment import TIMING_FIELDS, SweepCell, SweepInputs, SweepUnit, run_cell, summarise, sweep_markdown
from loss_slam_cli.pipeline.sweep_cells import CellStore
from loss_slam_cli.progress import StageProgress


@dataclass
class SweepOutcome:
    cells: dict[SweepUnit, SweepCell]
    failures: list[UnitFailure]
    reused: int
    computed: int
    workers: int  # CPUs of the Ray cluster, 1 in this process
    wall_seconds: float
    runner: str = "serial"
    fresh: set[SweepUnit] = field(default_factory=set)


def run_sweep_units(
    inputs: SweepInputs, units: list[SweepUnit], store: CellStore, ray_address: str | None = None, progress: bool = True,
) -> SweepOutcome:
    """Every unit's cell (those that failed twice are missing and listed in `failures`)."""
    cells: dict[SweepUnit, SweepCell] = {}
    for unit in units:
        stored = store.load(unit)
        if stored is not None:
            cells[unit] = stored
    todo = [u for u in units if u not in cells]
    fresh: set[SweepUnit] = set()

    def keep(unit: SweepUnit, cell: SweepCell) -> None:
        store.save(unit, cell)
        cells[unit] = cell
        fresh.add(unit)

    name = lambda unit: unit.name  # noqa: E731
    started = time.perf_counter()
    with StageProgress("noise sweep", total=len(units), unit="runs", enabled=progress, done=len(cells)) as bar:
        if ray_address is None:
            failures, workers, runner = run_serial(run_cell, inputs, todo, name, keep, bar), 1, "serial"
        else:
            from loss_slam_cli.pipeline.distributed.session import cluster_cpus, ray_session

            with ray_session(ray_address) as ray:
                workers, runner = cluster_cpus(ray), f"ray ({ray_address})"
                failures = run_on_ray(ray, run_cell, inputs, todo, name, keep, bar) if todo else []
    reused = len(units) - len(todo)
    return SweepOutcome(cells, failures, reused, len(fresh), workers, time.perf_counter() - started, runner, fresh)


def write_sweep_outputs(
    out_dir: Path, meta: dict[str, Any], cells: list[SweepCell], slam_cfg: SlamConfig, outcome: SweepOutcome,
) -> str:
    """noise_sweep.md and noise_sweep.json (results only: the same inputs give the same bytes, serial or on Ray)
    and noise_sweep_timings.json (seconds per run, where it ran)."""
    markdown = sweep_markdown(summarise(cells), meta)
    write_text_atomic(out_dir / "noise_sweep.md", markdown)
    results = [{k: v for k, v in dataclasses.asdict(c).items() if k not in TIMING_FIELDS} for c in cells]
    doc = {"schema": "loss-slam/noise-sweep", "version": 2, **meta, "summary": summarise(cells),
           "cells": results, "slam_config": dataclasses.asdict(slam_cfg)}
    write_text_atomic(out_dir / "noise_sweep.json", json.dumps(doc, indent=2) + "\n")
    timings = {
        "schema": "loss-slam/noise-sweep-timings", "version": 1, "runner": outcome.runner, "workers": outcome.workers,
        "wall_seconds": outcome.wall_seconds, "computed": outcome.computed, "reused": outcome.reused,
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "cells": [{"variant": c.variant, "multiplier": c.multiplier, "seed": c.seed,
                   **{k: getattr(c, k) for k in TIMING_FIELDS}} for c in cells],
    }
    write_text_atomic(out_dir / "noise_sweep_timings.json", json.dumps(timings, indent=2) + "\n")
    return markdown
