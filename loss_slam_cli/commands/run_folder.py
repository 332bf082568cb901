"""The run-folder options every stage command shares: `--run/-r RUN` (old spellings `--out/-o`, hidden, for one
release) and `--overwrite`, and the settling of a command's settings against the run's record."""

from __future__ import annotations

from pathlib import Path
from contextlib import contextmanager
from typing import Any

import typer

from loss_slam_cli.errors import UsageError

RUN_PANEL = "Run"
RUN_HELP = "Run folder: features, detections, outputs and the record of the run's inputs. \\[default: runs/<dataset name>]"
OVERWRITE_HELP = "Start the run afresh when the given options contradict the run's record (its cached front end is removed)."


def run_option() -> Any:
    return typer.Option(None, "--run", "-r", help=RUN_HELP, rich_help_panel=RUN_PANEL)


def old_out_option() -> Any:
    return typer.Option(None, "--out", "-o", hidden=True)


def overwrite_option() -> Any:
    return typer.Option(False, "--overwrite", help=OVERWRITE_HELP, rich_help_panel=RUN_PANEL)


@contextmanager
def settled_run(ctx: typer.Context, dataset_path: Path | None, run: Path | None, flags: dict[str, dict[str, Any]], overwrite: bool):
    """(RunLayout, dataset path, Config) for a stage command, with the run folder checked writable and locked for
    this one writer: the run's record, the --config file and the flags settled (pipeline/run_inputs.py)."""
    from loss_slam_cli.pipeline import preflight
    from loss_slam_cli.pipeline.layout import RunLayout, default_run
    from loss_slam_cli.pipeline.run_inputs import settle_inputs
    from loss_slam_cli.run_lock import RunLock

    if run is None:
        if dataset_path is None:
            raise UsageError("Missing argument DATASET: give the DATASET, or --run RUN for a run folder that records it")
        run = default_run(dataset_path)
    layout = RunLayout(run)
    preflight.check_writable(layout.root)
    with RunLock(layout.root):
        flags = dict(flags, dataset=ctx.meta.get("dataset_flags", {}))
        path, cfg = settle_inputs(layout, dataset_path, ctx.obj, flags, overwrite)
        yield layout, path, cfg
