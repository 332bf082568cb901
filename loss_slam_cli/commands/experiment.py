"""`loss-slam experiment`: the paper's experiments as single commands (`noise-sweep`)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from loss_slam_cli.commands.dataset_options import dataset_options
from loss_slam_cli.config import DatasetConfig

experiment_app = typer.Typer(
    add_completion=False, rich_markup_mode="rich", no_args_is_help=True,
    help="The paper's experiments (Table I: noise-sweep).",
)


@experiment_app.command("noise-sweep")
@dataset_options
def noise_sweep(
    ctx: typer.Context,
    dataset_path: Path = typer.Argument(..., metavar="DATASET", help="A dataset with ground truth (e.g. from `loss-slam sim`)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Folder for noise_sweep.md / noise_sweep.json (and the front end's files). \\[default: runs/<dataset name>-noise-sweep]"),
    multipliers: str = typer.Option("1..5", "--multipliers", help="Noise multipliers M (std 0.001 x M): A..B or a list."),
    seeds: int = typer.Option(3, "--seeds", help="Seeds per multiplier (0..N-1)."),
    variants: str = typer.Option("odometry,geometric,ml,mm,em", "--variants", help="Comma-separated subset of odometry, geometric, ml, mm, em."),
    geometric_backend: str = typer.Option("em", "--geometric-backend", help="Back end of the geometric-only ablation."),
    detections: Optional[str] = typer.Option(None, "--detections", help="oracle | a detections file. \\[default: RUN/detections.jsonl via extract + segment]"),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show the progress bar."),
    dataset: DatasetConfig = None,  # type: ignore[assignment]
) -> None:
    """Run noisy odometry, geometric-only, ML, MM and EM at each odometry noise multiplier (several seeds),
    score them against the ground truth (translation APE RMSE: unaligned, the headline, and SE(3)-aligned)
    and write a table shaped like the paper's Table I (markdown) plus every number (JSON).

    Examples:

      loss-slam experiment noise-sweep sample_data/sim_room --detections oracle --multipliers 1..5 --seeds 3

      loss-slam experiment noise-sweep worlds/s1 --detections oracle --variants odometry,em --seeds 1
    """
    import dataclasses
    import json
    import platform

    from rich.console import Console
    from rich.markdown import Markdown

    from loss_slam_cli.atomic import write_text_atomic
    from loss_slam_cli.config import override
    from loss_slam_cli.errors import UsageError
    from loss_slam_cli.pipeline.experiment import noise_sweep as sweep, parse_multipliers, summarise, sweep_markdown
    from loss_slam_cli.pipeline.layout import RunLayout
    from loss_slam_cli.progress import StageProgress
    from loss_slam_cli.pipeline.slam_run import prepare_run

    ms = parse_multipliers(multipliers)
    if seeds < 1:
        raise UsageError(f"--seeds {seeds}: need at least 1")
    chosen = [v.strip() for v in variants.split(",") if v.strip()]
    cfg = dataclasses.replace(ctx.obj, dataset=dataset, slam=override(ctx.obj.slam, detections=detections))
    out_dir = out if out is not None else Path("runs") / f"{dataset_path.resolve().name}-noise-sweep"
    prep = prepare_run(dataset_path, RunLayout(out_dir), cfg, progress, with_odometry=False,
                       require_groundtruth="the noise sweep perturbs ground-truth motion")
    groundtruth, dets, f = prep.groundtruth, prep.detections, prep.focal_length
    det_path, det_source = prep.detections_path, prep.detections_source
    total = len(ms) * seeds * len(chosen)
    console = Console()
    with StageProgress("noise sweep", total=total, unit="runs", enabled=progress) as bar:
        started = [0]

        def tick(label: str) -> None:  # called as each run starts: the runs before it are done
            bar.advance(started[0] - bar.done, note=label)
            started[0] += 1

        cells = sweep(dets, groundtruth, cfg.slam, f, ms, list(range(seeds)), chosen, geometric_backend,
                      cfg.eval.t_max_diff, progress=tick)
        bar.advance(total - bar.done, note="done")
    summary = summarise(cells)
    meta = {
        "dataset": str(dataset_path),
        "detections": f"{det_path} ({det_source})",
        "keyframes": len(dets.frames),
        "seeds": seeds,
        "multipliers": ms,
        "base_std": cfg.slam.noisy_gt_base_std,
        "geometric_backend": geometric_backend,
        "ape": "translation RMSE vs ground truth; headline unaligned (all runs start at the ground-truth first pose)",
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
    }
    markdown = sweep_markdown(summary, meta)
    write_text_atomic(out_dir / "noise_sweep.md", markdown)
    doc = {"schema": "loss-slam/noise-sweep", "version": 1, **meta, "summary": summary,
           "cells": [dataclasses.asdict(c) for c in cells], "slam_config": dataclasses.asdict(cfg.slam)}
    write_text_atomic(out_dir / "noise_sweep.json", json.dumps(doc, indent=2) + "\n")
    console.print(Markdown(markdown))
    console.print(f"wrote {out_dir / 'noise_sweep.md'} and {out_dir / 'noise_sweep.json'}")


def register(app: typer.Typer) -> None:
    app.add_typer(experiment_app, name="experiment")
