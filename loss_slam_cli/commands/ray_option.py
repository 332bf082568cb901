"""`--ray [ADDRESS]`: the flag alone is a local Ray instance, as the flag with `local`.

Typer options always take a value, so the command's arguments are rewritten before parsing: `--ray` followed
by nothing, by another option or by something that is not an address (a dataset path) becomes `--ray local`.
An address is `local`, `auto`, `ray://...` or HOST:PORT; a path that exists is never taken for one."""

from __future__ import annotations

import re
from pathlib import Path

from typer.core import TyperCommand

FLAG = "--ray"
_ADDRESS = re.compile(r"^(local|auto|ray://\S+|[A-Za-z0-9_.\-\[\]]+:\d+)$")


def is_address(token: str) -> bool:
    return bool(_ADDRESS.match(token)) and not Path(token).exists()


def with_ray_address(args: list[str], default: str = "local") -> list[str]:
    out: list[str] = []
    for i, arg in enumerate(args):
        if arg == "--":
            return out + args[i:]
        out.append(arg)
        if arg == FLAG and not (i + 1 < len(args) and is_address(args[i + 1])):
            out.append(default)
    return out


class RayFlagCommand(TyperCommand):
    def parse_args(self, ctx, args):  # type: ignore[no-untyped-def]
        return super().parse_args(ctx, with_ray_address(list(args)))
