"""`loss-slam eval` (not built yet)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    @app.command("eval", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
    def eval(ctx: typer.Context) -> None:
        """Not built yet."""
        from loss_slam_cli.errors import NotBuiltError

        raise NotBuiltError("'eval' is not built yet in this version")
