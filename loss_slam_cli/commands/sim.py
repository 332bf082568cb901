"""`loss-slam sim` (not built yet)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    @app.command("sim", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
    def sim(ctx: typer.Context) -> None:
        """Not built yet."""
        from loss_slam_cli.errors import NotBuiltError

        raise NotBuiltError("'sim' is not built yet in this version")
