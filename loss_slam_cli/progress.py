"""Progress of a long stage, on stderr: a bar on a terminal, a plain line every few seconds otherwise.

    with StageProgress("extract", total=84, unit="keyframes") as progress:
        for ...:
            progress.advance(1, note="3 objects")

Results go to stdout; progress never does, so `loss-slam slam ... > out.txt` keeps the table and a log file
(stderr redirected) still shows that a long run is moving.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

LINE_EVERY_SECONDS = 5.0


class StageProgress:
    def __init__(
        self,
        label: str,
        total: int,
        unit: str = "frames",
        enabled: bool = True,
        done: int = 0,
        stream: TextIO | None = None,
        line_every: float = LINE_EVERY_SECONDS,
        line_first: bool = False,
    ):
        self.label, self.total, self.unit, self.enabled = label, int(total), unit, enabled
        self.done, self.note = int(done), ""
        self._stream = stream
        self._line_every = line_every
        self._line_first = line_first  # a line at the first step too (a stream's first result)
        self._bar = None
        self._task = None
        self._started = self._last_line = 0.0
        self._counted = 0  # advanced in this run (for the rate; resumed work is not counted)

    @property
    def stream(self) -> TextIO:
        return self._stream if self._stream is not None else sys.stderr

    def __enter__(self) -> "StageProgress":
        self._started = self._last_line = time.perf_counter()
        if self.enabled and self.stream.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

            self._bar = Progress(
                TextColumn(f"[bold]{self.label}[/]"), BarColumn(), MofNCompleteColumn(), TextColumn(self.unit),
                TextColumn("{task.fields[note]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                console=Console(file=self.stream),
            )
            self._bar.__enter__()
            self._task = self._bar.add_task(self.label, total=self.total, completed=self.done, note="")
        return self

    def advance(self, n: int = 1, note: str = "") -> None:
        self.done += n
        self._counted += n
        self.note = note
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.update(self._task, completed=self.done, note=note)
            return
        now = time.perf_counter()
        first, self._line_first = self._line_first, False
        if first or now - self._last_line >= self._line_every:
            self._last_line = now
            self._write_line(now)

    def _write_line(self, now: float) -> None:
        elapsed = now - self._started
        rate = self._counted / elapsed if elapsed > 0 else 0.0
        left = self.total - self.done
        eta = f", {left / rate:.0f} s left" if rate > 0 and left > 0 else ""
        note = f", {self.note}" if self.note else ""
        print(f"loss-slam: {self.label}: {self.done}/{self.total} {self.unit} ({rate:.2f} {self.unit}/s{eta}{note})", file=self.stream, flush=True)

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)
        elif self.enabled and exc[0] is None and self._counted:
            self._write_line(time.perf_counter())
