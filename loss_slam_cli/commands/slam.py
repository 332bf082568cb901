"""`loss-slam slam`: the iSAM2 back end (ML | MM | EM data association) over a dataset's detections."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from loss_slam_cli.commands.dataset_options import dataset_options
from loss_slam_cli.commands.run_folder import overwrite_option, run_option, settled_run
from loss_slam_cli.config import DatasetConfig

_DA = "Data association"
_NOISE = "Noise models"
_RUN = "Run"  # the same panel as run_folder.RUN_PANEL
_FRONT = "Front end (extract + segment, when RUN has no detections)"


def register(app: typer.Typer) -> None:
    @app.command("slam")
    @dataset_options
    def slam(
        ctx: typer.Context,
        dataset_path: Optional[Path] = typer.Argument(None, metavar="[DATASET]", help="TUM RGB-D folder, ROS1 .bag, ROS2 bag folder or .mcap file. \\[default: the one RUN records]"),
        run: Optional[Path] = run_option(),
        backend: Optional[str] = typer.Option(None, "--backend", "-b", help="ml | mm | em (max-likelihood, max-mixtures, expectation-maximisation). \\[default: em]"),
        odometry: Optional[str] = typer.Option(None, "--odometry", help="dataset | noisy-gt:M[:SEED] (the paper's protocol) | a TUM file. \\[default: dataset]"),
        detections: Optional[str] = typer.Option(None, "--detections", help="oracle (DATASET/detections_oracle.jsonl) | a detections file. \\[default: RUN/detections.jsonl, made by extract + segment when missing]"),
        geometric_only: Optional[bool] = typer.Option(None, "--geometric-only/--open-set", help="Drop the latent gate (the paper's ablation). \\[default: open-set]", rich_help_panel=_DA),
        alpha: Optional[float] = typer.Option(None, "--alpha", help="Cosine-similarity gate on latents. \\[default: auto = from the encoder's measured latent statistics, 0.8 for oracle latents]", rich_help_panel=_DA),
        beta: Optional[float] = typer.Option(None, "--beta", help="Chi-square probability of the Mahalanobis gate (3 dof). \\[default: 0.99]", rich_help_panel=_DA),
        search_radius: Optional[float] = typer.Option(None, "--search-radius", help="Candidate landmarks within this many metres. \\[default: 1.5]", rich_help_panel=_DA),
        pixel_sigma: Optional[float] = typer.Option(None, "--pixel-sigma", help="Detection centroid noise in pixels (bearing sigma = this / f). \\[default: auto = measured for the encoder, else 2]", rich_help_panel=_NOISE),
        range_sigma: Optional[float] = typer.Option(None, "--range-sigma", help="Range noise at 0 m. \\[default: auto = measured for the encoder, else 0.02]", rich_help_panel=_NOISE),
        range_sigma_quadratic: Optional[float] = typer.Option(None, "--range-sigma-quadratic", help="Range noise growth: sigma = range_sigma + this * r^2. \\[default: 0.01]", rich_help_panel=_NOISE),
        focal_length: Optional[float] = typer.Option(None, "--focal-length", help="Pixels. \\[default: detections header, else the dataset's K]", rich_help_panel=_NOISE),
        encoder: Optional[str] = typer.Option(None, "--encoder", help="Front-end encoder when RUN has no features (see `extract --help`). \\[default: auto: dino_vits8 where its weights are at hand, else the offline encoder]", rich_help_panel=_FRONT),
        weights: Optional[Path] = typer.Option(None, "--weights", help="Encoder weights file.", rich_help_panel=_FRONT),
        download: Optional[bool] = typer.Option(None, "--download", help="Fetch the official DINO weights if none are local.", rich_help_panel=_FRONT),
        preset: Optional[str] = typer.Option(None, "--preset", help="Front-end preset of extract and segment: paper | fast. \\[default: paper]", rich_help_panel=_FRONT),
        every: Optional[int] = typer.Option(None, "--every", help="Every N-th frame is a keyframe. \\[default: 0 = 5 Hz keyframes]", rich_help_panel=_FRONT),
        device: Optional[str] = typer.Option(None, "--device", help="Where the encoder runs: cpu | cuda | cuda:N (an error where CUDA is absent, never a silent CPU run). \\[default: cpu]", rich_help_panel=_FRONT),
        batch_size: Optional[int] = typer.Option(None, "--batch-size", help="Keyframes per encoder forward pass (a GPU wants 8-32; --realtime encodes one at a time). \\[default: 1]", rich_help_panel=_FRONT),
        stream: bool = typer.Option(True, "--stream/--batch", help="Overlap the front end's stages and the back end, keyframe by keyframe (the same outputs; --batch runs them one after another).", rich_help_panel=_FRONT),
        realtime: Optional[bool] = typer.Option(None, "--realtime/--no-realtime", help="Replay the recording at its own pace; keyframes the pipeline cannot keep up with are skipped (report.json counts them and the lag). \\[default: no: every keyframe, as fast as the machine goes]", rich_help_panel=_FRONT),
        realtime_rate: Optional[float] = typer.Option(None, "--realtime-rate", help="Replay speed of --realtime (implies it), 2 = twice the recording's pace. \\[default: 1]", rich_help_panel=_FRONT),
        overwrite: bool = overwrite_option(),
        seed: Optional[int] = typer.Option(None, "--seed", help="Seed of noisy-gt odometry when the spec has none. \\[default: 0]", rich_help_panel=_RUN),
        map_png: Optional[bool] = typer.Option(None, "--map-png/--no-map-png", help="Write RUN/map.png. \\[default: yes]", rich_help_panel=_RUN),
        rerun: Optional[Path] = typer.Option(None, "--rerun", help="Also write the run as a rerun recording FILE.rrd (see `loss-slam view`; needs the rerun extra).", rich_help_panel=_RUN),
        mcap: bool = typer.Option(False, "--mcap", help="Also write RUN/map.mcap for Foxglove (needs the foxglove extra).", rich_help_panel=_RUN),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Show the progress bar.", rich_help_panel=_RUN),
        dataset: DatasetConfig = None,  # type: ignore[assignment]
    ) -> None:
        """Estimate the trajectory and the object map with GTSAM iSAM2. Each detection is associated by latent
        cosine similarity (alpha) and a chi-square Mahalanobis gate (beta) against the landmarks nearby; the
        back end keeps the best hypothesis (ml), a max-mixture (mm) or an EM mixture (em) of them.

        Writes RUN/trajectory.tum, odometry.tum, landmarks.json, report.json and map.png.

        Examples:

          loss-slam slam sample_data/sim_room --detections oracle --odometry noisy-gt:3 --backend em

          loss-slam slam rgbd_dataset_freiburg2_pioneer_360 --run runs/pioneer --backend ml

          loss-slam slam sim/ --detections oracle --odometry noisy-gt:5:1 --geometric-only --run runs/geo

          loss-slam slam recording.bag --run runs/live --realtime --preset fast   (at the recording's pace)

          loss-slam slam --run runs/bag   (after `loss-slam extract recording.bag --run runs/bag ...`: no option repeated)
        """
        from rich.console import Console

        from loss_slam_cli.pipeline.run_inputs import record_inputs
        from loss_slam_cli.pipeline.slam_run import run_slam
        from loss_slam_cli.pipeline.summary import summary_table

        flags = {
            "slam": dict(
                backend=backend, odometry=odometry, detections=detections, geometric_only=geometric_only, alpha=alpha,
                beta=beta, search_radius=search_radius, pixel_sigma=pixel_sigma, range_sigma=range_sigma,
                range_sigma_quadratic=range_sigma_quadratic, focal_length=focal_length, seed=seed, map_png=map_png,
                realtime=True if realtime is None and realtime_rate is not None else realtime, realtime_rate=realtime_rate,
            ),
            "extract": dict(encoder=encoder, weights=None if weights is None else str(weights), download=download, preset=preset, every=every,
                            device=device, batch_size=batch_size),
            "segment": dict(preset=preset, device=device),
        }
        with settled_run(ctx, dataset_path, run, flags, overwrite) as (layout, path, cfg):
            stages = ["slam"] if cfg.slam.detections else ["extract", "segment", "slam"]
            outcome = run_slam(
                path, layout.root, cfg, progress=progress, overwrite=overwrite, stream=stream,
                on_ready=lambda fmt: record_inputs(layout, path, fmt, cfg, stages),
            )
            if rerun is not None:
                from loss_slam_cli.views import write_rrd

                outcome.paths["rerun"] = write_rrd(layout.root, rerun)
            if mcap:
                from loss_slam_cli.views import write_map_mcap

                outcome.paths["mcap"] = write_map_mcap(layout.root)
        Console().print(summary_table(outcome.report, outcome.paths))
