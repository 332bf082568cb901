"""`loss-slam train-encoder` (not built yet)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    @app.command("train-encoder", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
    def train_encoder(ctx: typer.Context) -> None:
        """Not built yet."""
        from loss_slam_cli.errors import NotBuiltError

        raise NotBuiltError("'train-encoder' is not built yet in this version")
