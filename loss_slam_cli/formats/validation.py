"""One mechanism for every file the program reads: a pydantic model per format, one-line errors.

`parse(Model, data, path, where)` returns the validated model or raises an `InputError` whose message names
the file, the line or key, and the problem, e.g.

    run/detections.jsonl: line 3: objects[0].bearing: should have 3 items, not 2
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any, TypeVar

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError

from loss_slam_cli.errors import InputError

M = TypeVar("M", bound=BaseModel)


def _finite(x: float) -> float:
    if not math.isfinite(x):
        raise ValueError(f"must be a finite number, not {x}")
    return x


Finite = Annotated[float, AfterValidator(_finite)]
NonNegative = Annotated[float, Field(ge=0), AfterValidator(_finite)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]


class Strict(BaseModel):
    """A closed record: unknown keys and loosely typed values ("12" for 12, 1 for true) are errors."""

    model_config = ConfigDict(strict=True, extra="forbid")


class Open(BaseModel):
    """An open record: the named keys are checked, other keys are kept as they are."""

    model_config = ConfigDict(strict=True, extra="allow")


_TYPE_TAGS = {"str", "int", "float", "bool", "list", "dict", "none", "tuple"}


def _is_tag(part: Any) -> bool:
    """pydantic's names of union members and validators in an error location (`str`, `RleMask`, ...)."""
    text = str(part)
    return text in _TYPE_TAGS or text[:1].isupper() or "[" in text or text.startswith(("function-", "constrained-"))


def _location(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif not _is_tag(part):
            out += f".{part}" if out else str(part)
    return out


def _shown(value: Any) -> str:
    text = json.dumps(value) if isinstance(value, (str, int, float, bool)) or value is None else type(value).__name__
    return text if len(text) <= 40 else text[:37] + "..."


def describe(exc: ValidationError, where: str = "") -> str:
    """The first problem of a validation error as one line: `where: key: problem (got VALUE)`."""
    errors = exc.errors(include_url=False)
    # of a union's failed members, the deepest error says most (`mask.counts: missing`, not `mask: not a str`)
    first = max(errors, key=lambda e: len([p for p in e["loc"] if not _is_tag(p)]))
    message = str(first["msg"]).removeprefix("Value error, ")
    message = message[:1].lower() + message[1:]
    kind = first["type"]
    if kind == "missing":
        message = "required key is missing"
    elif kind == "extra_forbidden":
        message = "unknown key"
    elif kind in ("too_short", "too_long"):
        message = message.removeprefix("list ").replace(" after validation,", ",")
    elif "input" in first and kind != "value_error":  # a value error's message names the value itself
        message += f" (got {_shown(first['input'])})"
    more = f" (+{len(errors) - 1} more problems)" if len(errors) > 1 else ""
    key = _location(tuple(first["loc"]))
    return ": ".join(p for p in (where, key, message + more) if p)


def parse(model: type[M], data: Any, path: str | Path | None, where: str = "") -> M:
    """`data` validated as `model`, or an InputError naming `path`, `where` (e.g. "line 3") and the key."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise InputError(path, describe(exc, where)) from None


def parse_json(text: str, path: str | Path | None, where: str = "") -> Any:
    """JSON text -> Python, or an InputError naming where it stops being JSON."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        prefix = f"{where}: " if where else ""
        raise InputError(path, f"{prefix}not JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
