"""`loss-slam info` (not built yet)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    @app.command("info", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
    def info(ctx: typer.Context) -> None:
        """Not built yet."""
        from loss_slam_cli.errors import NotBuiltError

        raise NotBuiltError("'info' is not built yet in this version")
