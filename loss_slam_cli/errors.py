"""The project's exception hierarchy.

Every error a user can cause (bad input, bad options, a failing optimisation) is a `LossSlamError`.
The CLI turns it into one line on stderr and a non-zero exit code; nothing else should print
tracebacks to users.
"""

from __future__ import annotations

from pathlib import Path


class LossSlamError(Exception):
    """Base class: the message is shown to the user as one line."""

    exit_code = 1


class InputError(LossSlamError):
    """A file or folder the user gave cannot be read or is malformed."""

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}" if path is not None else problem)


class UsageError(LossSlamError):
    """Options that contradict each other or need a choice (e.g. an ambiguous topic)."""

    exit_code = 2


class ConfigError(LossSlamError):
    """A configuration file or value is invalid."""

    exit_code = 2


class NotBuiltError(LossSlamError):
    """A stage that exists in the CLI but is not implemented yet."""

    exit_code = 2


class OptimizationError(LossSlamError):
    """The back end could not solve (e.g. an indeterminant linear system)."""
