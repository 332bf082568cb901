"""`loss-slam experiment`: the paper's experiments as single commands (`noise-sweep`)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from loss_slam_cli.commands.dataset_options import dataset_options
from loss_slam_cli.commands.ray_option import RayFlagCommand
from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.pipeline.distributed.session import RAY_HELP

experiment_app = typer.Typer(
    add_completion=False, rich_markup_mode="rich", no_args_is_help=True,
    help="The paper's experiments (Table I: noise-sweep).",
)


@experiment_app.command("noise-sweep", cls=RayFlagCommand)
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
    ray: Optional[str] = typer.Option(None, "--ray", metavar="[ADDRESS]", help=RAY_HELP + " One task per (multiplier, seed, variant)."),
    dataset: DatasetConfig = None,  # type: ignore[assignment]
) -> None:
    """Run noisy odometry, geometric-only, ML, MM and EM at each odometry noise multiplier (several seeds),
    score them against the ground truth (translation APE RMSE: unaligned, the headline, and SE(3)-aligned)
    and write a table shaped like the paper's Table I (markdown) plus every number (JSON).

    Examples:

      loss-slam experiment noise-sweep sample_data/sim_room --detections oracle --multipliers 1..5 --seeds 3

      loss-slam experiment noise-sweep worlds/s1 --detections oracle --variants odometry,em --seeds 1

      loss-slam experiment noise-sweep worlds/s1 --detections oracle --ray local

    Finished runs are kept in OUT/cells/ (one JSON file each): a second run, serial or on Ray, reuses them.
    A run that raises is retried once, then named on stderr (exit 1) and the others are kept.
    """
    import dataclasses

    from rich.console import Console
    from rich.markdown import Markdown

    from loss_slam_cli.config import override
    from loss_slam_cli.errors import UsageError
    from loss_slam_cli.pipeline.distributed.session import require_ray
    from loss_slam_cli.pipeline.distributed.units import UnitsFailed
    from loss_slam_cli.pipeline.experiment import SweepInputs, parse_multipliers, sweep_units
    from loss_slam_cli.pipeline.layout import RunLayout
    from loss_slam_cli.run_lock import RunLock
    from loss_slam_cli.pipeline.slam_run import prepare_run
    from loss_slam_cli.pipeline.sweep_cells import CellStore, inputs_key
    from loss_slam_cli.pipeline.sweep_run import run_sweep_units, write_sweep_outputs

    if ray is not None:
        require_ray()  # before the front end's long work
    ms = parse_multipliers(multipliers)
    if seeds < 1:
        raise UsageError(f"--seeds {seeds}: need at least 1")
    units = sweep_units(ms, list(range(seeds)), [v.strip() for v in variants.split(",") if v.strip()])
    cfg = dataclasses.replace(ctx.obj, dataset=dataset, slam=override(ctx.obj.slam, detections=detections))
    out_dir = out if out is not None else Path("runs") / f"{dataset_path.resolve().name}-noise-sweep"
    with RunLock(out_dir):  # one writer: the front end's files and the cells
        prep = prepare_run(dataset_path, RunLayout(out_dir), cfg, progress, with_odometry=False,
                           require_groundtruth="the noise sweep perturbs ground-truth motion")
        inputs = SweepInputs(prep.detections, prep.groundtruth, cfg.slam, prep.focal_length, geometric_backend, cfg.eval.t_max_diff)
        store = CellStore(out_dir, inputs_key(inputs, prep.detections_path))
        outcome = run_sweep_units(inputs, units, store, ray, progress)
        if outcome.failures:
            raise UnitsFailed("runs", outcome.failures, len(units), store.root)
        meta = {
            "dataset": str(dataset_path),
            "detections": f"{prep.detections_path} ({prep.detections_source})",
            "keyframes": len(prep.detections.frames),
            "seeds": seeds,
            "multipliers": ms,
            "base_std": cfg.slam.noisy_gt_base_std,
            "geometric_backend": geometric_backend,
            "ape": "translation RMSE vs ground truth; headline unaligned (all runs start at the ground-truth first pose)",
        }
        markdown = write_sweep_outputs(out_dir, meta, [outcome.cells[u] for u in units], cfg.slam, outcome)
        console = Console()
        console.print(Markdown(markdown))
        console.print(f"wrote {out_dir / 'noise_sweep.md'} and {out_dir / 'noise_sweep.json'} "
                      f"({outcome.computed} runs computed, {outcome.reused} reused; {outcome.runner})")


def register(app: typer.Typer) -> None:
    app.add_typer(experiment_app, name="experiment")
