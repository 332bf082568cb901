"""`loss-slam dump-config`: print the resolved configuration as TOML."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    @app.command("dump-config")
    def dump_config(ctx: typer.Context) -> None:
        """Print the configuration (defaults, or the --config file merged over them) as TOML.

        Example: loss-slam dump-config > my.toml ; loss-slam --config my.toml slam DATASET
        """
        from loss_slam_cli.config import to_toml

        typer.echo(to_toml(ctx.obj), nl=False)
