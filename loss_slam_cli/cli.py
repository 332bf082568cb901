"""The `loss-slam` command line.

Each command lives in `loss_slam_cli/commands/<name>.py` and registers itself on `app`; commands are
thin (options -> config -> core call -> rich report) and import heavy modules inside their bodies
so that `loss-slam --help` stays instant.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from loss_slam_cli import __version__

app = typer.Typer(
    add_completion=False,
    rich_markup_mode="rich",
    no_args_is_help=True,
    help=(
        "Lightweight open-set object-level semantic SLAM for RGB-D robots.\n\n"
        "Examples:\n\n"
        "  loss-slam info sample_data/sim_room\n\n"
        "  loss-slam slam sample_data/sim_room --backend em --run runs/em\n\n"
        "  loss-slam eval runs/em/trajectory.tum sample_data/sim_room/groundtruth.txt -a"
    ),
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"loss-slam {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    ctx: typer.Context,
    config: Optional[Path] = typer.Option(
        None, "--config", "-c", help="TOML file with \\[dataset], \\[extract], \\[segment], \\[slam], \\[eval] sections (CLI flags win)."
    ),
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    from loss_slam_cli.config import load_config

    ctx.obj = load_config(config)


def _register_commands() -> None:
    from loss_slam_cli.commands import COMMAND_MODULES

    import importlib

    for name in COMMAND_MODULES:
        importlib.import_module(f"loss_slam_cli.commands.{name}").register(app)


_register_commands()


def _show_notices() -> None:
    """Library notices (logging warnings of loss_slam_cli.*) become one `loss-slam: note:` line on stderr."""
    import logging

    class NoticeHandler(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            typer.echo(f"loss-slam: note: {record.getMessage()}", err=True)  # the current stderr, not a stale one

    logger = logging.getLogger("loss_slam_cli")
    if not logger.handlers:
        logger.addHandler(NoticeHandler())
        logger.setLevel(logging.WARNING)
        logger.propagate = False


def main(argv: list[str] | None = None) -> None:
    """Entry point: one-line errors and exit codes instead of tracebacks.

    Typer (standalone mode) handles usage errors, --help and exits itself; what reaches here is ours."""
    from loss_slam_cli.errors import LossSlamError

    _show_notices()
    try:
        app(args=argv, prog_name="loss-slam")
    except LossSlamError as exc:
        typer.echo(f"loss-slam: error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        typer.echo("loss-slam: interrupted", err=True)
        sys.exit(130)
    except BrokenPipeError:
        sys.exit(0)
