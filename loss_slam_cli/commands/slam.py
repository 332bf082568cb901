"""`loss-slam slam` (not built yet)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    @app.command("slam", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
    def slam(ctx: typer.Context) -> None:
        """Not built yet."""
        from loss_slam_cli.errors import NotBuiltError

        raise NotBuiltError("'slam' is not built yet in this version")
