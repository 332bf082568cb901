"""`loss-slam train-encoder`: DINO self-distillation of a ViT on the user's own images."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer


def register(app: typer.Typer) -> None:
    @app.command("train-encoder")
    def train_encoder(
        ctx: typer.Context,
        data: List[str] = typer.Argument(
            ..., help="Image folders, datasets `info` reads, sim:FIRST-LAST[:FRAMES] (sim worlds) or skimage."
        ),
        out: Path = typer.Option(..., "--out", "-o", help="Backbone weights to write (official DINO key layout); "
                                 "the manifest goes beside it as .json."),
        steps: Optional[int] = typer.Option(None, help="Optimisation steps."),
        batch_size: Optional[int] = typer.Option(None, "--batch-size", help="Images per step."),
        lr: Optional[float] = typer.Option(None, help="Peak learning rate (after warm-up)."),
        seed: Optional[int] = typer.Option(None, help="Seed of every random choice."),
        init: Optional[Path] = typer.Option(None, "--init", help="Start from these weights (e.g. official DINO) "
                                            "instead of random ones; the architecture is read from the file."),
        checkpoint: Optional[Path] = typer.Option(None, help="Training checkpoint (default: OUT.ckpt); an existing "
                                                  "one is resumed."),
        restart: bool = typer.Option(False, "--restart", help="Ignore an existing checkpoint and start over."),
        threads: int = typer.Option(0, help="torch CPU threads (0 = torch's default)."),
        out_dim: Optional[int] = typer.Option(None, "--out-dim", help="K, the number of prototypes of the head.",
                                              rich_help_panel="Recipe"),
        teacher_temp: Optional[float] = typer.Option(None, "--teacher-temp", rich_help_panel="Recipe"),
        n_local: Optional[int] = typer.Option(None, "--local-crops", help="Local views per image.",
                                              rich_help_panel="Recipe"),
        global_size: Optional[int] = typer.Option(None, "--global-size", rich_help_panel="Recipe"),
        local_size: Optional[int] = typer.Option(None, "--local-size", rich_help_panel="Recipe"),
        embed_dim: Optional[int] = typer.Option(None, "--embed-dim", rich_help_panel="Architecture"),
        depth: Optional[int] = typer.Option(None, rich_help_panel="Architecture"),
        num_heads: Optional[int] = typer.Option(None, "--heads", rich_help_panel="Architecture"),
        patch_size: Optional[int] = typer.Option(None, "--patch", rich_help_panel="Architecture"),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    ) -> None:
        """Train a ViT encoder with DINO self-distillation (student / teacher, multi-crop, centring).

        Examples:

          loss-slam train-encoder skimage sim:1000-1299:4 --out my_vit.pth

          loss-slam train-encoder my_photos/ --init dino_deitsmall8_pretrain.pth --steps 500 --out adapted.pth

          loss-slam extract sample_data/sim_room --encoder vit --weights my_vit.pth --out runs/x
        """
        from contextlib import ExitStack

        from loss_slam_cli.config import override
        from loss_slam_cli.encoder.train.run import default_checkpoint, train_and_save
        from loss_slam_cli.pipeline.training_images import collect
        from loss_slam_cli.run_lock import RunLock

        cfg = override(
            ctx.obj.train, steps=steps, batch_size=batch_size, lr=lr, seed=seed, out_dim=out_dim,
            teacher_temp=teacher_temp, n_local=n_local, global_size=global_size, local_size=local_size,
            embed_dim=embed_dim, depth=depth, num_heads=num_heads, patch_size=patch_size,
        )
        with ExitStack() as held:  # one writer of OUT and of its checkpoint (OUT.lock covers OUT.ckpt)
            held.enter_context(RunLock.beside(out))
            if checkpoint is not None and checkpoint.resolve() != default_checkpoint(out).resolve():
                held.enter_context(RunLock.beside(checkpoint))
            images = collect(list(data), cfg.image_side, cfg.max_frames_per_source)
            train_and_save(cfg, images, out, init=init, checkpoint=checkpoint, restart=restart, threads=threads,
                           progress=not quiet)
