"""`loss-slam eval EST [EST ...] GT`: APE / RPE of trajectories against ground truth, as evo computes them."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

_ALIGN = "Alignment"
_SYNC = "Time association"
_RPE = "Relative pose error"
_OUT = "Outputs"
_DATASET = "Ground truth from a dataset"


def register(app: typer.Typer) -> None:
    @app.command("eval")
    def eval(
        ctx: typer.Context,
        trajectories: List[Path] = typer.Argument(
            ...,
            metavar="EST... GT",
            help="Estimated TUM trajectories, then the ground truth (a TUM file or a dataset).",
        ),
        align: Optional[bool] = typer.Option(
            None, "--align/--no-align", "-a", help="SE(3) Umeyama alignment (with -s: Sim(3)).", rich_help_panel=_ALIGN
        ),
        correct_scale: Optional[bool] = typer.Option(
            None,
            "--correct-scale/--no-correct-scale",
            "-s",
            help="Correct the scale (alone: scale only).",
            rich_help_panel=_ALIGN,
        ),
        align_origin: Optional[bool] = typer.Option(
            None,
            "--align-origin/--no-align-origin",
            help="Move the first estimated pose onto the first reference pose.",
            rich_help_panel=_ALIGN,
        ),
        n_to_align: Optional[int] = typer.Option(
            None,
            "--n-to-align",
            help="Fit the alignment on the first N matched poses (-1: all).",
            rich_help_panel=_ALIGN,
        ),
        t_max_diff: Optional[float] = typer.Option(
            None,
            "--t-max-diff",
            help="Max. time difference of matched poses, s \\[default: 0.01].",
            rich_help_panel=_SYNC,
        ),
        t_offset: Optional[float] = typer.Option(
            None, "--t-offset", help="Added to the estimate's stamps for matching, s.", rich_help_panel=_SYNC
        ),
        t_start: Optional[float] = typer.Option(
            None, "--t-start", help="Use ground truth from this stamp on, s.", rich_help_panel=_SYNC
        ),
        t_end: Optional[float] = typer.Option(
            None, "--t-end", help="Use ground truth up to this stamp, s.", rich_help_panel=_SYNC
        ),
        pose_relation: Optional[str] = typer.Option(
            None,
            "--pose-relation",
            "-r",
            help="trans | rot (deg) | rot-rad | rot-part | full | point-distance | "
            "point-distance-ratio (RPE only) \\[default: trans].",
            show_default=False,
        ),
        rpe: Optional[bool] = typer.Option(
            None, "--rpe/--no-rpe", help="Also compute the relative pose error.", rich_help_panel=_RPE
        ),
        delta: Optional[float] = typer.Option(
            None, "--delta", "-d", help="RPE pair spacing \\[default: 1].", rich_help_panel=_RPE
        ),
        delta_unit: Optional[str] = typer.Option(
            None,
            "--delta-unit",
            "-u",
            help="f (frames) | m (metres) | d (degrees) | r (radians) \\[default: f].",
            rich_help_panel=_RPE,
        ),
        delta_tol: Optional[float] = typer.Option(
            None,
            "--delta-tol",
            help="Relative tolerance of --all-pairs in m / d / r \\[default: 0.1].",
            rich_help_panel=_RPE,
        ),
        all_pairs: Optional[bool] = typer.Option(
            None,
            "--all-pairs/--consecutive-pairs",
            help="RPE over all pairs at distance delta, not only consecutive ones.",
            rich_help_panel=_RPE,
        ),
        pairs_from_reference: Optional[bool] = typer.Option(
            None,
            "--pairs-from-reference/--pairs-from-estimate",
            help="Choose RPE pairs on the ground truth.",
            rich_help_panel=_RPE,
        ),
        json_path: Optional[Path] = typer.Option(
            None, "--json", help="Write the statistics and alignments to this JSON file.", rich_help_panel=_OUT
        ),
        plot_path: Optional[Path] = typer.Option(
            None,
            "--plot",
            help="Write a PNG: trajectory coloured by APE over the ground truth, errors over time.",
            rich_help_panel=_OUT,
        ),
        dataset_format: Optional[str] = typer.Option(
            None, "--format", help="Reader of a dataset given as GT (default: guessed).", rich_help_panel=_DATASET
        ),
        groundtruth_topic: Optional[str] = typer.Option(
            None, "--groundtruth-topic", help="Ground-truth topic of a bag given as GT.", rich_help_panel=_DATASET
        ),
    ) -> None:
        """Score trajectories against ground truth: absolute (and relative) pose error, numerically as evo.

        The last path is the ground truth; several estimates give one comparison table.

        Examples:

          loss-slam eval runs/em/trajectory.tum sample_data/sim_room/groundtruth.txt -a

          loss-slam eval ml.tum mm.tum em.tum gt.txt -as --rpe -d 1 -u m --json eval.json --plot eval.png
        """
        from rich.console import Console

        from loss_slam_cli.config import override
        from loss_slam_cli.errors import InputError, UsageError
        from loss_slam_cli.evaluate.evaluation import EvalOptions, evaluate
        from loss_slam_cli.evaluate.metrics import PoseRelation, parse_delta_unit, parse_pose_relation
        from loss_slam_cli.evaluate.sources import read_estimate, read_reference
        from loss_slam_cli.evaluate.table import metric_table

        if len(trajectories) < 2:
            raise UsageError("eval needs at least one estimate and the ground truth: loss-slam eval EST [EST ...] GT")
        cfg = override(
            ctx.obj.eval,
            t_max_diff=t_max_diff,
            t_offset=t_offset,
            pose_relation=pose_relation,
            align=align,
            correct_scale=correct_scale,
            align_origin=align_origin,
            n_to_align=n_to_align,
            rpe=rpe,
            delta=delta,
            delta_unit=delta_unit,
            delta_tol=delta_tol,
            all_pairs=all_pairs,
            pairs_from_reference=pairs_from_reference,
        )
        relation = parse_pose_relation(cfg.pose_relation)
        rpe_only = relation is PoseRelation.POINT_DISTANCE_RATIO
        if rpe_only and not cfg.rpe:
            raise UsageError("--pose-relation point-distance-ratio is defined for the RPE only: add --rpe")
        if cfg.n_to_align != -1 and cfg.n_to_align < 3:
            raise UsageError(f"--n-to-align must be -1 (all) or at least 3, got {cfg.n_to_align}")
        if cfg.t_max_diff < 0:
            raise UsageError(f"--t-max-diff must be >= 0, got {cfg.t_max_diff}")
        options = EvalOptions(
            t_max_diff=cfg.t_max_diff,
            t_offset=cfg.t_offset,
            t_start=t_start,
            t_end=t_end,
            align=cfg.align,
            correct_scale=cfg.correct_scale,
            align_origin=cfg.align_origin,
            n_to_align=None if cfg.n_to_align == -1 else cfg.n_to_align,
            pose_relation=relation,
            ape=not rpe_only,
            rpe=cfg.rpe,
            delta=cfg.delta,
            delta_unit=parse_delta_unit(cfg.delta_unit),
            delta_tol=cfg.delta_tol,
            all_pairs=cfg.all_pairs,
            pairs_from_reference=cfg.pairs_from_reference,
        )

        *estimate_paths, reference_path = trajectories
        dataset_cfg = override(ctx.obj.dataset, format=dataset_format, groundtruth_topic=groundtruth_topic)
        reference = read_reference(reference_path, dataset_cfg)
        rows = []
        for path in estimate_paths:
            estimate = read_estimate(path)
            try:
                result = evaluate(reference, estimate, options)
            except InputError as exc:
                if exc.path is not None:
                    raise
                raise InputError(path, f"{exc.problem} (against {reference_path})") from None
            rows.append((str(path), len(estimate), result))

        console = Console()
        console.print(f"reference: {reference_path} ({len(reference)} poses)")
        for which in ("ape", "rpe"):
            table = metric_table(rows, which, options)
            if table is not None:
                console.print(table)
        if json_path is not None:
            from loss_slam_cli.evaluate.report import report_dict, write_report

            write_report(json_path, report_dict(str(reference_path), len(reference), rows, options))
            console.print(f"wrote {json_path}")
        if plot_path is not None:
            from loss_slam_cli.evaluate.plot import write_plot

            write_plot(plot_path, reference, [(name, result) for name, _, result in rows])
            console.print(f"wrote {plot_path}")
