"""`loss-slam experiment` (not built yet)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    @app.command("experiment", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
    def experiment(ctx: typer.Context) -> None:
        """Not built yet."""
        from loss_slam_cli.errors import NotBuiltError

        raise NotBuiltError("'experiment' is not built yet in this version")
