"""`loss-slam segment`: open-set object instances from the feature store (the paper's Algorithm 1)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from loss_slam_cli.commands.dataset_options import dataset_options
from loss_slam_cli.commands.run_folder import overwrite_option, run_option, settled_run
from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.errors import InputError, UsageError

_ALGO = "Algorithm (defaults = paper)"
_CLOSED = "Closed-set baseline"
_OUT = "Outputs"


def register(app: typer.Typer) -> None:
    @app.command("segment")
    @dataset_options
    def segment(
        ctx: typer.Context,
        run_arg: Optional[Path] = typer.Argument(None, metavar="[RUN]", help="Run folder holding features/ (from `loss-slam extract`); or --run."),
        dataset_path: Optional[Path] = typer.Argument(
            None, metavar="[DATASET]", help="The RGB-D sequence (TUM folder, .bag, ROS2 bag dir, .mcap). \\[default: the one RUN records]"
        ),
        run: Optional[Path] = run_option(),
        overwrite: bool = overwrite_option(),
        preset: Optional[str] = typer.Option(
            None, "--preset", help="paper (region GrabCut) | fast (also smaller GrabCut regions, 4 k-means restarts) | authors (the authors' whole-image GrabCut); an option given explicitly wins over it. \\[default: paper]"
        ),
        k_max: Optional[int] = typer.Option(None, "--k-max", help="Largest k tried. \\[default: 14]", rich_help_panel=_ALGO),
        elbow_ratio: Optional[float] = typer.Option(
            None, "--elbow-ratio", help="Stop at the first k with SSD\\[k] > ratio * SSD\\[k-1]. \\[default: 0.975]",
            rich_help_panel=_ALGO,
        ),
        elbow_pick: Optional[str] = typer.Option(
            None, "--elbow-pick", help="stop: take that k (authors) | previous: take k - 1. \\[default: stop]",
            rich_help_panel=_ALGO,
        ),
        train_every: Optional[int] = typer.Option(
            None, "--train-every", help="Train k-means on every N-th descriptor. \\[default: 10]", rich_help_panel=_ALGO
        ),
        train_min: Optional[int] = typer.Option(
            None, "--train-min", help="Lower the --train-every stride until k-means trains on at least N descriptors (0 = off). \\[default: 0]",
            rich_help_panel=_ALGO,
        ),
        niter: Optional[int] = typer.Option(None, "--niter", help="k-means iterations. \\[default: 300]", rich_help_panel=_ALGO),
        nredo: Optional[int] = typer.Option(None, "--nredo", help="k-means restarts. \\[default: the preset's: paper, authors 10; fast 4]", rich_help_panel=_ALGO),
        seed: Optional[int] = typer.Option(None, "--seed", help="k-means and GrabCut seed. \\[default: 0]", rich_help_panel=_ALGO),
        threads: Optional[int] = typer.Option(None, "--threads", help="Threads running the k-means restarts and the GrabCuts of the candidates, and keyframes segmented at once (the results do not depend on it). \\[default: the preset's: paper, fast 2; authors 1]", rich_help_panel=_ALGO),
        saliency_threshold: Optional[float] = typer.Option(
            None, "--saliency-threshold", help="A cluster is salient when its mean saliency is above. \\[default: 0.11]",
            rich_help_panel=_ALGO,
        ),
        erosion_kernel: Optional[int] = typer.Option(
            None, "--erosion-kernel", help="Square erosion kernel, px at load size. \\[default: 7]", rich_help_panel=_ALGO
        ),
        grabcut_iterations: Optional[int] = typer.Option(
            None, "--grabcut-iterations", help="GrabCut iterations (0 = no GrabCut). \\[default: the preset's: paper, fast 3; authors 5]", rich_help_panel=_ALGO
        ),
        grabcut_roi_margin: Optional[int] = typer.Option(
            None, "--grabcut-roi-margin", help="0 = GrabCut on the whole image; N = on the mask's box grown by N px. \\[default: the preset's: paper, fast 24; authors 0]",
            rich_help_panel=_ALGO,
        ),
        min_area: Optional[int] = typer.Option(
            None, "--min-area", help="Drop instances smaller than this, px at load size. \\[default: 1000]",
            rich_help_panel=_ALGO,
        ),
        drop_border: Optional[bool] = typer.Option(
            None, "--drop-border/--keep-border", help="Drop instances touching the image border. \\[default: drop]",
            rich_help_panel=_ALGO,
        ),
        detections: Optional[Path] = typer.Option(
            None, "--detections", help="An external detector's JSON/JSONL file (docs/segment.md): closed-set mode.",
            rich_help_panel=_CLOSED,
        ),
        num_classes: Optional[int] = typer.Option(
            None, "--num-classes", help="One-hot latent size. \\[default: from the file]", rich_help_panel=_CLOSED
        ),
        min_score: Optional[float] = typer.Option(
            None, "--min-score", help="Ignore external detections scored below. \\[default: 0]", rich_help_panel=_CLOSED
        ),
        max_time_diff: Optional[float] = typer.Option(
            None, "--max-time-diff", help="s, matching the file's timestamps to frames. \\[default: 0.02]",
            rich_help_panel=_CLOSED,
        ),
        overlays: Optional[Path] = typer.Option(
            None, "--overlays", help="Write one PNG per frame here: clusters, salient mask, instances.",
            rich_help_panel=_OUT,
        ),
        save_masks: Optional[bool] = typer.Option(
            None, "--masks/--no-masks", help="Also write RUN/masks/frame_*.png (uint16 instance ids).",
            rich_help_panel=_OUT,
        ),
        out: Optional[Path] = typer.Option(
            None, "--out", help="Detections file. \\[default: RUN/detections.jsonl, closed-set: RUN/detections_closed_set.jsonl]",
            rich_help_panel=_OUT,
        ),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar.", rich_help_panel=_OUT),
        dataset: DatasetConfig = None,  # type: ignore[assignment]
    ) -> None:
        """Turn each frame's dense features into objects: FAISS k-means (elbow rule), saliency vote, erosion +
        GrabCut, connected components; each object = one latent vector (its cluster's centroid) + one 3-D point
        (bearing + range from the median depth). Resumable: finished frames are cached in RUN/segments/.

        Examples:

          loss-slam segment runs/fr1 data/rgbd_dataset_freiburg1_room --overlays runs/fr1/overlays

          loss-slam segment runs/fr1 --preset fast

          loss-slam segment runs/fr1 data/fr1_room --detections yolo.jsonl --num-classes 80
        """
        from rich.console import Console
        from rich.table import Table

        from loss_slam_cli.config import override
        from loss_slam_cli.pipeline.checked_sequence import open_checked
        from loss_slam_cli.pipeline import preflight
        from loss_slam_cli.pipeline.front_end import run_segment_stage
        from loss_slam_cli.pipeline.run_inputs import record_inputs
        from loss_slam_cli.segment.presets import apply_preset

        if run is None:
            run, dataset_path = run_arg, dataset_path
        elif run_arg is not None:
            if dataset_path is not None:
                raise UsageError("segment takes the run folder once: RUN or --run RUN, then the DATASET")
            dataset_path = run_arg  # `segment DATASET --run RUN`
        if run is None:
            raise UsageError("Missing argument RUN: give the run folder: segment RUN (or --run RUN)")
        flags = {"segment": dict(
            preset=preset, k_max=k_max, elbow_ratio=elbow_ratio, elbow_pick=elbow_pick,
            train_every=train_every, train_min=train_min, niter=niter, nredo=nredo, seed=seed, threads=threads,
            saliency_threshold=saliency_threshold, erosion_kernel=erosion_kernel,
            grabcut_iterations=grabcut_iterations, grabcut_roi_margin=grabcut_roi_margin, min_area=min_area,
            drop_border=drop_border, save_masks=save_masks,
            external_detections=None if detections is None else str(detections),
            num_classes=num_classes, min_score=min_score, max_time_diff=max_time_diff,
        )}
        apply_preset(override(ctx.obj.segment, **flags["segment"]))  # bad options fail before the run folder is read
        if detections is not None and not detections.is_file():
            raise InputError(detections, "no such detections file (--detections)")
        with settled_run(ctx, dataset_path, run, flags, overwrite) as (layout, path, run_cfg):
            cfg = apply_preset(run_cfg.segment)
            with open_checked(path, run_cfg.dataset) as sequence:
                preflight.check_intrinsics(sequence, str(path))
                record_inputs(layout, path, sequence.format, run_cfg, ["segment"])
                report = run_segment_stage(layout, sequence, run_cfg, progress=progress, overlays=overlays, out=out)

        table = Table(title=f"segment ({report.mode}, preset {cfg.preset})", show_header=False)
        table.add_column(style="bold")
        table.add_column(overflow="fold")
        table.add_row("frames", f"{report.frames} ({report.computed} computed, {report.reused} from the cache)")
        table.add_row("objects", f"{report.objects} ({report.objects / max(report.frames, 1):.2f} per frame)")
        dropped = f"{report.dropped_no_depth} without valid depth"
        if report.mode == "open-set":
            dropped += f", {report.dropped_small} below {cfg.min_area} px, {report.dropped_border} on the border"
            dropped += f", {report.dropped_surface} floor or wall"
        table.add_row("dropped", dropped)
        if report.split_masks:
            table.add_row("split", f"{report.split_masks} masks over several objects -> {report.split_parts} instances")
        if report.seconds:
            table.add_row("time", f"{report.median_seconds:.3f} s/frame (median of the computed frames)")
        table.add_row("detections", str(report.path))
        if overlays is not None:
            table.add_row("overlays", str(overlays))
        Console().print(table)
