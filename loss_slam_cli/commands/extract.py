"""`loss-slam extract DATASET --run RUN/`: DINO ViT descriptors and saliency per keyframe, into RUN/features/."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from loss_slam_cli.commands.dataset_options import dataset_options
from loss_slam_cli.commands.ray_option import RayFlagCommand
from loss_slam_cli.commands.run_folder import RUN_PANEL, old_out_option, overwrite_option, run_option, settled_run
from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.pipeline.distributed.session import RAY_HELP

ENCODER_PANEL = "Encoder"


def _heads(text: str | None) -> list[int] | None:
    if text is None:
        return None
    from loss_slam_cli.errors import UsageError

    try:
        return [int(h) for h in text.replace(" ", "").split(",") if h]
    except ValueError:
        raise UsageError(f"--saliency-heads '{text}': expected head indices like 0,2,4,5") from None


def register(app: typer.Typer) -> None:
    @app.command("extract", cls=RayFlagCommand)
    @dataset_options
    def extract(
        ctx: typer.Context,
        dataset_path: Optional[Path] = typer.Argument(None, metavar="[DATASET]", help="TUM RGB-D folder, ROS1 .bag, ROS2 bag folder or .mcap file. \\[default: the one RUN records]"),
        run: Optional[Path] = run_option(),
        out: Optional[Path] = old_out_option(),
        encoder: Optional[str] = typer.Option(None, "--encoder", help="auto (default: dino_vits8, the paper's, where its weights are at hand, else the offline encoder), dino_vits8, dino_vits16, dino_vitb8, dino_vitb16, tiny_dino, classic, vit (any ViT checkpoint in the DINO key layout).", rich_help_panel=ENCODER_PANEL),
        weights: Optional[Path] = typer.Option(None, "--weights", help="Weights file (default: $TORCH_HOME/hub/checkpoints/<official name>).", rich_help_panel=ENCODER_PANEL),
        download: Optional[bool] = typer.Option(None, "--download", help="Fetch the official DINO weights if none are local (also implied by naming a dino_* --encoder).", rich_help_panel=ENCODER_PANEL),
        preset: Optional[str] = typer.Option(None, "--preset", help="paper (default: load size 350, stride 4, saliency at half size) | fast (one stride-8 pass at 224).", rich_help_panel=ENCODER_PANEL),
        load_size: Optional[int] = typer.Option(None, "--load-size", help="Smaller image side after resizing (paper: 350).", rich_help_panel=ENCODER_PANEL),
        stride: Optional[int] = typer.Option(None, "--stride", help="Descriptor stride in pixels (paper: 4).", rich_help_panel=ENCODER_PANEL),
        layer: Optional[int] = typer.Option(None, "--layer", help="Block of the descriptor facet, negative from the end (default: -1, i.e. 11).", rich_help_panel=ENCODER_PANEL),
        facet: Optional[str] = typer.Option(None, "--facet", help="key (default) | query | value | token.", rich_help_panel=ENCODER_PANEL),
        saliency_heads: Optional[str] = typer.Option(None, "--saliency-heads", help="CLS-attention heads averaged for saliency (paper: 0,2,4,5).", rich_help_panel=ENCODER_PANEL),
        saliency_scale: Optional[float] = typer.Option(None, "--saliency-scale", help="Saliency image size relative to the load size (paper: 0.5).", rich_help_panel=ENCODER_PANEL),
        saliency_stride: Optional[int] = typer.Option(None, "--saliency-stride", help="Stride of the saliency pass (paper: 8).", rich_help_panel=ENCODER_PANEL),
        every: Optional[int] = typer.Option(None, "--every", help="Every N-th frame is a keyframe (default: 0 = 5 Hz keyframes when the source is faster).", rich_help_panel=RUN_PANEL),
        device: Optional[str] = typer.Option(None, "--device", help="cpu (default) | cuda.", rich_help_panel=RUN_PANEL),
        batch_size: Optional[int] = typer.Option(None, "--batch-size", help="Frames per forward pass (default: 1).", rich_help_panel=RUN_PANEL),
        dtype: Optional[str] = typer.Option(None, "--dtype", help="auto (default: bfloat16 where the hardware has it) | float32 | bfloat16.", rich_help_panel=RUN_PANEL),
        overwrite: bool = overwrite_option(),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Show the progress bar.", rich_help_panel=RUN_PANEL),
        ray: Optional[str] = typer.Option(None, "--ray", metavar="[ADDRESS]", help=RAY_HELP + " Encoder actors (one per GPU with --device cuda, else one per torch-threads CPUs), frames in chunks; the same files.", rich_help_panel=RUN_PANEL),
        dataset: DatasetConfig = None,  # type: ignore[assignment]
    ) -> None:
        """Encode every keyframe with a DINO ViT: key-facet patch descriptors and CLS-attention saliency,
        one file per frame under RUN/features/ plus a manifest. An interrupted run resumes where it stopped.

        Examples:

          loss-slam extract sample_data/sim_room --run runs/room

          loss-slam extract recording.bag --run runs/bag --preset fast --every 3

          loss-slam extract rgbd_dataset_freiburg1_xyz --run runs/fr1 --weights dino_deitsmall8_pretrain.pth --dtype float32
        """
        from rich.console import Console

        from loss_slam_cli.pipeline.checked_sequence import open_checked
        from loss_slam_cli.pipeline.front_end import run_extract_stage
        from loss_slam_cli.pipeline.run_inputs import record_inputs

        asked_for_dino = encoder is not None and encoder.startswith("dino_")
        flags = {"extract": dict(
            encoder=encoder, weights=None if weights is None else str(weights),
            download=True if asked_for_dino and download is None else download, preset=preset, load_size=load_size,
            stride=stride, layer=layer, facet=facet, saliency_heads=_heads(saliency_heads), saliency_scale=saliency_scale,
            saliency_stride=saliency_stride, every=every, device=device, batch_size=batch_size, dtype=dtype,
        )}
        if ray is not None:
            from loss_slam_cli.pipeline.distributed.session import require_ray

            require_ray()
        with settled_run(ctx, dataset_path, run if run is not None else out, flags, overwrite) as (layout, path, cfg):
            with open_checked(path, cfg.dataset) as sequence:  # first: a bad path fails before weights are read
                result = run_extract_stage(
                    layout, sequence, cfg, overwrite=overwrite, progress=progress,
                    on_ready=lambda: record_inputs(layout, path, sequence.format, cfg, ["extract"]), ray_address=ray,
                )
        m = result.manifest
        enc = m["encoder"]
        speed = f", {result.seconds_per_frame:.2f} s/frame" if result.seconds_per_frame else ""
        Console().print(
            f"[bold]{len(m['frames'])} keyframes[/bold] of {m['dataset']['frames']} frames -> {layout.features} "
            f"({result.computed} encoded, {result.reused} kept{speed}); "
            f"{enc['name']} stride {enc.get('stride', '?')} at load size {enc.get('load_size', '?')}, {enc.get('dtype', '')}",
            highlight=False,
        )
