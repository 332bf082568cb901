"""`loss-slam eval EST [EST ...] GT`: APE / RPE of trajectories against ground truth, as evo computes them."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer
from typer.core import TyperCommand

_ALIGN = "Alignment"
_SYNC = "Time association"
_RPE = "Relative pose error"
_OUT = "Outputs"
_DATASET = "Ground truth from a dataset"
_INPUT = "Trajectory sources"

# evo's own spellings (evo_ape / evo_rpe), accepted as hidden aliases of ours
EVO_SPELLINGS = {
    "--t_max_diff": "--t-max-diff",
    "--t_offset": "--t-offset",
    "--t_start": "--t-start",
    "--t_end": "--t-end",
    "--pose_relation": "--pose-relation",
    "--align_origin": "--align-origin",
    "--correct_scale": "--correct-scale",
    "--n_to_align": "--n-to-align",
    "--delta_unit": "--delta-unit",
    "--delta_tol": "--delta-tol",
    "--all_pairs": "--all-pairs",
    "--pairs_from_reference": "--pairs-from-reference",
    "--save_results": "--save-results",
    "--save_plot": "--plot",
    "--ref_topic": "--ref-topic",
    "--est_topic": "--est-topic",
}


def evo_to_ours(args: list[str]) -> list[str]:
    """Rewrite evo's underscore flags (also `--flag=value`) to this command's; everything else as given."""
    out = []
    for arg in args:
        if arg == "--":
            out.extend(args[len(out) :])
            break
        flag, eq, value = arg.partition("=")
        out.append(EVO_SPELLINGS.get(flag, flag) + eq + value if flag.startswith("--") else arg)
    return out


class EvoSpellingCommand(TyperCommand):
    def parse_args(self, ctx, args):  # type: ignore[no-untyped-def]
        return super().parse_args(ctx, evo_to_ours(list(args)))


def register(app: typer.Typer) -> None:
    @app.command("eval", cls=EvoSpellingCommand)
    def eval(
        ctx: typer.Context,
        trajectories: List[Path] = typer.Argument(
            ...,
            metavar="EST... GT",
            help="Estimated trajectories (TUM, KITTI, EuRoC or a recording with --est-topic), then the ground "
            "truth (a trajectory file, a dataset, or a recording with --ref-topic).",
        ),
        est_format: str = typer.Option(
            "auto", "--est-format", help="auto | tum | kitti | euroc: the estimates' file format.", rich_help_panel=_INPUT
        ),
        ref_format: str = typer.Option(
            "auto", "--ref-format", help="auto | tum | kitti | euroc: the ground truth's file format.", rich_help_panel=_INPUT
        ),
        est_topic: Optional[str] = typer.Option(
            None,
            "--est-topic",
            help="Read each estimate from this pose topic of a bag / MCAP, or a TF chain PARENT,CHILD "
            "(on /tf and /tf_static; TOPIC:PARENT,CHILD names the tf topic).",
            rich_help_panel=_INPUT,
        ),
        ref_topic: Optional[str] = typer.Option(
            None,
            "--ref-topic",
            help="Read the ground truth from this pose topic or TF chain PARENT,CHILD of a bag / MCAP.",
            rich_help_panel=_INPUT,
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
        ape: bool = typer.Option(
            True, "--ape/--no-ape", help="Compute the absolute pose error (--no-ape: RPE alone).", rich_help_panel=_RPE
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
            help="Write a plot (.png, .pdf or .svg): trajectory coloured by APE over the ground truth, errors over time "
            "(one colour scale and y-range for every estimate).",
            rich_help_panel=_OUT,
        ),
        save_results: Optional[Path] = typer.Option(
            None,
            "--save-results",
            help="Write evo's result zip (evo_res reads it); several estimates or metrics: FILE_<est>_<metric>.zip.",
            rich_help_panel=_OUT,
        ),
        output_format: str = typer.Option(
            "table",
            "--format",
            help="table | tsv (tab-separated, for scripts; a dataset reader name here still picks the reader).",
            rich_help_panel=_OUT,
        ),
        dataset_format: Optional[str] = typer.Option(
            None, "--dataset-format", help="Reader of a dataset given as GT (default: guessed).", rich_help_panel=_DATASET
        ),
        groundtruth_topic: Optional[str] = typer.Option(
            None, "--groundtruth-topic", help="Ground-truth topic of a bag given as GT.", rich_help_panel=_DATASET
        ),
        groundtruth_frame: Optional[str] = typer.Option(
            None, "--groundtruth-frame", help="Ground truth of a bag given as GT: the TF chain PARENT[,CHILD] (CHILD: the "
            "camera frame), as `slam --groundtruth-frame` reads it.", rich_help_panel=_DATASET
        ),
    ) -> None:
        """Score trajectories against ground truth: absolute (and relative) pose error, numerically as evo.

        The last path is the ground truth; several estimates give one comparison table.

        Examples:

          loss-slam eval runs/em/trajectory.tum sample_data/sim_room/groundtruth.txt -a

          loss-slam eval ml.tum mm.tum em.tum gt.txt -as --rpe -d 1 -u m --json eval.json --plot eval.png

          loss-slam eval est.txt data.csv -a --t_max_diff 0.02 --no-ape --rpe --format tsv

          loss-slam eval run.bag gt.txt -a --est-topic map,base_link --save-results ape.zip
        """
        from rich.console import Console

        from loss_slam_cli.config import override
        from loss_slam_cli.errors import InputError, UsageError
        from loss_slam_cli.evaluate.evaluation import EvalOptions, evaluate
        from loss_slam_cli.evaluate.metrics import PoseRelation, parse_delta_unit, parse_pose_relation
        from loss_slam_cli.evaluate.sources import check_formats, load_estimate, load_reference
        from loss_slam_cli.evaluate.table import metric_table, metric_tsv
        from loss_slam_cli.evaluate.topic_poses import parse_topic_spec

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
        output_format, dataset_format = _output_and_reader(output_format, dataset_format)
        relation = parse_pose_relation(cfg.pose_relation)
        rpe_only = relation is PoseRelation.POINT_DISTANCE_RATIO or not ape
        if not ape and rpe is None:
            cfg = override(cfg, rpe=True)  # --no-ape alone means RPE alone
        if rpe_only and not cfg.rpe:
            if not ape:
                raise UsageError("--no-ape with --no-rpe leaves nothing to compute")
            raise UsageError("--pose-relation point-distance-ratio is defined for the RPE only: add --rpe")
        if cfg.n_to_align != -1 and cfg.n_to_align < 3:
            raise UsageError(f"--n-to-align must be -1 (all) or at least 3, got {cfg.n_to_align}")
        if not cfg.t_max_diff >= 0:  # NaN too; inf is "any difference", as in evo
            raise UsageError(f"--t-max-diff must be >= 0, got {cfg.t_max_diff}")
        if plot_path is not None:
            from loss_slam_cli.evaluate.plot import PLOT_FORMATS, plot_format

            if plot_format(plot_path) is None and not plot_path.is_dir():  # a folder: named where it is written
                raise UsageError(f"--plot {plot_path}: name a .{', .'.join(PLOT_FORMATS)} file")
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
        from loss_slam_cli.commands.dataset_options import dataset_config

        dataset_cfg = dataset_config(ctx.obj.dataset, format=dataset_format, groundtruth_topic=groundtruth_topic,
                                     groundtruth_frame=groundtruth_frame)
        est_spec = parse_topic_spec(est_topic, "--est-topic") if est_topic else None
        ref_spec = parse_topic_spec(ref_topic, "--ref-topic") if ref_topic else None
        reference, ref_kind = load_reference(reference_path, dataset_cfg, ref_format, ref_spec)
        rows = []
        for path in estimate_paths:
            estimate, est_kind = load_estimate(path, est_format, est_spec)
            check_formats(est_kind, ref_kind, path, reference_path)
            if est_kind == "kitti" and len(estimate) != len(reference):
                raise InputError(path, f"{len(estimate)} KITTI poses, the reference has {len(reference)}: they must match one to one")
            try:
                result = evaluate(reference, estimate, options)
            except InputError as exc:
                if exc.path is not None:
                    raise
                raise InputError(path, f"{exc.problem} (against {reference_path})") from None
            rows.append((str(path), len(estimate), result))

        # with --format tsv, stdout holds the TSV only; the "wrote" lines go to stderr
        console = Console(stderr=output_format == "tsv")
        if output_format == "tsv":
            typer.echo(metric_tsv(rows), nl=False)
        else:
            console.print(f"reference: {reference_path} ({len(reference)} poses)")
            for which in ("ape", "rpe"):
                table = metric_table(rows, which, options)
                if table is not None:
                    console.print(table)
        if json_path is not None:
            from loss_slam_cli.evaluate.report import report_dict, write_report

            write_report(json_path, report_dict(str(reference_path), len(reference), rows, options))
            console.print(f"wrote {json_path}")
        if save_results is not None:
            from loss_slam_cli.evaluate.evo_results import write_results

            for written in write_results(save_results, str(reference_path), rows, options):
                console.print(f"wrote {written}")
        if plot_path is not None:
            from loss_slam_cli.evaluate.plot import write_plot

            write_plot(plot_path, reference, [(name, result) for name, _, result in rows])
            console.print(f"wrote {plot_path}")


OUTPUT_FORMATS = ("table", "tsv")


def _output_and_reader(output_format: str, dataset_format: str | None) -> tuple[str, str | None]:
    """`--format` is the output format; a dataset reader's name there (its old meaning) still picks the reader."""
    from loss_slam_cli.datasets import FORMATS
    from loss_slam_cli.errors import UsageError

    value = output_format.strip().lower()
    if value in OUTPUT_FORMATS:
        return value, dataset_format
    if value in FORMATS and dataset_format is None:
        return "table", value
    raise UsageError(f"--format {output_format}: choose table or tsv (a dataset reader: --dataset-format)")
