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


_state = {"debug": False}  # set by the root callback, read by main() when an error reaches it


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
    debug: bool = typer.Option(False, "--debug", help="Show the Python traceback of an error (for bug reports)."),
) -> None:
    from loss_slam_cli.config import load_config

    _state["debug"] = debug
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
    """Entry point: one line on stderr and an exit code for every failure; a traceback only with --debug.

    Usage errors (an unknown option, a value of the wrong type) are one line too, exit 2; LossSlamError has
    its own exit code; OSError (a file system refusing) is exit 1; anything else is a bug: "internal error",
    exit 1."""
    from typer._click import exceptions as click_exceptions

    from loss_slam_cli.errors import LossSlamError

    _show_notices()
    _state["debug"] = False
    try:
        code = app(args=argv, prog_name="loss-slam", standalone_mode=False)
        if code == 130:  # typer's answer to Ctrl-C
            typer.echo("loss-slam: interrupted", err=True)
        sys.exit(code if isinstance(code, int) else 0)
    except click_exceptions.NoArgsIsHelpError as exc:
        typer.echo(exc.format_message())
        sys.exit(exc.exit_code)
    except click_exceptions.UsageError as exc:
        typer.echo(f"loss-slam: error: {_usage_line(exc)}", err=True)
        sys.exit(exc.exit_code)
    except click_exceptions.ClickException as exc:
        typer.echo(f"loss-slam: error: {' '.join(exc.format_message().split())}", err=True)
        sys.exit(exc.exit_code)
    except (KeyboardInterrupt, typer.Abort):
        typer.echo("loss-slam: interrupted", err=True)
        sys.exit(130)
    except BrokenPipeError:
        sys.exit(0)
    except Exception as exc:  # noqa: BLE001 - the one place where every failure becomes one line
        if _state["debug"]:
            raise
        message, code = _one_line(exc, LossSlamError)
        typer.echo(f"loss-slam: error: {message}", err=True)
        sys.exit(code)


def _usage_line(exc: Exception) -> str:
    """A click usage error as one line, with where to read the options."""
    message = " ".join(exc.format_message().split())  # type: ignore[attr-defined]
    ctx = getattr(exc, "ctx", None)
    command = ctx.command_path if ctx is not None else "loss-slam"
    return f"{message} (see '{command} --help')"


def _one_line(exc: Exception, known: type[Exception]) -> tuple[str, int]:
    """What the user is told about `exc`, and the exit code."""
    if isinstance(exc, known):
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]  # one line, inner spacing kept
        return " ".join(lines) or type(exc).__name__, int(getattr(exc, "exit_code", 1))
    if isinstance(exc, OSError):
        return _os_error(exc), 1
    where = _where(exc)
    return (f"internal error: {type(exc).__name__}: {' '.join(str(exc).split())[:200]}{where} "
            "(a bug in loss-slam: rerun with --debug and report the traceback)"), 1


def _os_error(exc: OSError) -> str:
    import errno

    reason = {errno.ENOSPC: "no space left on the device", errno.EROFS: "read-only file system",
              errno.EACCES: "permission denied", errno.EPERM: "operation not permitted",
              errno.EISDIR: "is a folder, expected a file", errno.ENOTDIR: "a part of the path is a file, not a folder",
              errno.ENOENT: "no such file or folder", errno.EEXIST: "already exists"}.get(exc.errno or -1)
    if exc.errno == errno.EEXIST and exc.filename is not None and not Path(exc.filename).is_dir():
        reason = "is a file, expected a folder"
    reason = reason or exc.strerror or type(exc).__name__
    # a rename (an atomic write's temp file -> the output) is named by its destination: the temp name means nothing
    path = exc.filename2 if exc.filename2 is not None else exc.filename
    return f"{path}: {reason}" if path is not None else f"{reason} ({' '.join(str(exc).split())[:120]})"


def _where(exc: Exception) -> str:
    import traceback

    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if "loss_slam_cli" in f.filename]
    if not ours:
        return ""
    last = ours[-1]
    return f" at {Path(last.filename).name}:{last.lineno}"
