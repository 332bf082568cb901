"""Independent units of work - `fn(shared, unit) -> result` - run in this process or as Ray tasks.

Both paths have the same contract: each unit is tried at most twice (a unit that raises is retried once, on
Ray by Ray itself: `max_retries=1, retry_exceptions=True`, which also covers a worker that died), every
result is handed to `on_result` as it arrives (so a killed run keeps what it finished), and the units that
failed twice come back as `UnitFailure`s while the others are kept. `shared` goes into Ray's object store once,
not once per task."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence, TypeVar

from loss_slam_cli.errors import LossSlamError
from loss_slam_cli.progress import StageProgress

U = TypeVar("U")
R = TypeVar("R")
RETRIES = 1


@dataclass(frozen=True)
class UnitFailure:
    name: str
    error: str

    def line(self) -> str:
        return f"{self.name}: failed {RETRIES + 1} times: {self.error}"


class UnitsFailed(LossSlamError):
    """Units that failed twice: one `loss-slam: error:` line each, then where the finished ones are (exit 1)."""

    def __init__(self, what: str, failures: Sequence[UnitFailure], total: int, kept_in: object):
        lines = [f.line() for f in failures]
        lines.append(f"{len(failures)} of {total} {what} failed; the others are kept in {kept_in} (run again to retry)")
        super().__init__("\nloss-slam: error: ".join(lines))
        self.failures = list(failures)


def run_serial(
    fn: Callable[[Any, U], R], shared: Any, units: Sequence[U], name: Callable[[U], str],
    on_result: Callable[[U, R], None], progress: StageProgress,
) -> list[UnitFailure]:
    failures: list[UnitFailure] = []
    for unit in units:
        for attempt in range(RETRIES + 1):
            try:
                result = fn(shared, unit)
            except Exception as exc:  # noqa: BLE001 - any failure of a unit is reported, the others go on
                if attempt == RETRIES:
                    failures.append(UnitFailure(name(unit), _describe(exc)))
                continue
            on_result(unit, result)
            break
        progress.advance(1, note=name(unit))
    return failures


def run_on_ray(
    ray: Any, fn: Callable[[Any, U], R], shared: Any, units: Sequence[U], name: Callable[[U], str],
    on_result: Callable[[U, R], None], progress: StageProgress, num_cpus: float = 1,
) -> list[UnitFailure]:
    """One task per unit; results handled in the order they finish (callers sort by unit when it matters)."""
    if not units:
        return []
    task = ray.remote(fn).options(num_cpus=num_cpus, max_retries=RETRIES, retry_exceptions=True, name="loss-slam unit")
    shared_ref = ray.put(shared)
    pending = {task.remote(shared_ref, unit): unit for unit in units}
    failures: list[UnitFailure] = []
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                unit = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    failures.append(UnitFailure(name(unit), _describe(getattr(exc, "cause", None) or exc)))
                else:
                    on_result(unit, result)
                progress.advance(1, note=name(unit))
    finally:
        for ref in pending:  # interrupted: stop the rest (finished units are already kept)
            ray.cancel(ref, force=True)
    return failures


def _describe(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__
