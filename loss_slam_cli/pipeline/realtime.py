"""Real-time replay (`slam --realtime`): a recording played at its own pace, keyframes skipped when the pipeline
falls behind.

Keyframe i becomes available at t0 + (stamp_i - first stamp) / rate on the wall clock (rate 2 = twice real
speed). The player reads each keyframe ahead of its moment (decoding is the sensor's work; one whose successor is
already due is passed over unread), waits for the moment and offers it to a slot of `depth` keyframes; a keyframe that finds the slot full replaces the oldest one
waiting there, which is skipped: it is simply not a keyframe of this run (the odometry between the kept ones
composes). Nothing queues without bound, so the lag (availability -> the back end's estimate) stays near the
time of the slowest stage however long the recording is.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Generic, TypeVar

import numpy as np

from loss_slam_cli.errors import UsageError

T = TypeVar("T")


@dataclass(frozen=True)
class RealtimeOptions:
    rate: float = 1.0  # replay speed: 1 = the recording's own pace, 2 = twice as fast
    depth: int = 1  # keyframes that may wait for the pipeline; a newer one replaces the oldest

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise UsageError(f"--realtime-rate must be > 0, got {self.rate}")
        if self.depth < 1:
            raise UsageError(f"[slam] realtime_queue must be >= 1, got {self.depth}")


class NewestSlot(Generic[T]):
    """A queue of at most `depth` items; `offer` never blocks: a full slot drops its oldest item (`on_drop(it)`)."""

    def __init__(self, depth: int, on_drop: Callable[[T], None]):
        self._items: deque[T] = deque()
        self._depth, self._on_drop = depth, on_drop
        self._cv = threading.Condition()
        self._closed = False

    def offer(self, item: T) -> None:
        with self._cv:
            if len(self._items) >= self._depth:
                self._on_drop(self._items.popleft())
            self._items.append(item)
            self._cv.notify_all()

    def take(self) -> T | None:
        """The oldest item waiting, once there is one; None once the slot is closed and empty."""
        with self._cv:
            while not self._items and not self._closed:
                self._cv.wait()
            return self._items.popleft() if self._items else None

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()


class Replay:
    """The player's schedule, and what became of every keyframe: when it was available, skipped or estimated."""

    def __init__(self, stamps: dict[int, float], options: RealtimeOptions, clock: Callable[[], float] = time.perf_counter):
        self.options, self._clock = options, clock
        self._stamps = stamps
        self._first = min(stamps.values()) if stamps else 0.0
        self._t0: float | None = None
        self.available: dict[int, float] = {}
        self.estimated: dict[int, float] = {}
        self.skipped: list[int] = []
        self.stopped = threading.Event()
        self._lock = threading.Lock()

    def due(self, index: int) -> float:
        """The wall-clock moment keyframe `index` becomes available."""
        assert self._t0 is not None
        return self._t0 + (self._stamps[index] - self._first) / self.options.rate

    def play(self, frames: list[int], read: Callable[[int], Any], slot: NewestSlot, skip: Callable[[int], None]) -> None:
        """Offer every keyframe, as (index, frame), to `slot` at its moment (the player thread). One whose
        successor is already due when its turn to be read comes is skipped unread (`skip(index)`): reading slower
        than the recording's pace must not make the player itself fall ever further behind."""
        self._t0 = self._clock()
        try:
            for index, after in zip(frames, frames[1:] + [None]):
                if after is not None and self._clock() >= self.due(after):
                    self.dropped(index, skip)
                    continue
                frame = read(index)
                wait = self.due(index) - self._clock()
                if wait > 0 and self.stopped.wait(wait):
                    return
                if self.stopped.is_set():
                    return
                with self._lock:
                    self.available[index] = self.due(index)
                slot.offer((index, frame))
        finally:
            slot.close()

    def dropped(self, index: int, skip: Callable[[int], None]) -> None:
        """A keyframe the slot let go: counted, and `skip(index)` told."""
        with self._lock:
            self.skipped.append(index)
        skip(index)

    def estimate_made(self, index: int) -> None:
        with self._lock:
            self.estimated[index] = self._clock()

    def lags(self) -> np.ndarray:
        """Seconds from availability to the back end's estimate, per estimated keyframe, in order."""
        return np.array([self.estimated[i] - self.available[i] for i in sorted(self.estimated)], dtype=float)

    def summary(self) -> dict[str, Any]:
        """What report.json records under `realtime`."""
        lag = self.lags()
        return {
            "rate": self.options.rate,
            "queue_depth": self.options.depth,
            "keyframes": len(self._stamps),
            "skipped": len(self.skipped),
            "skipped_frames": sorted(self.skipped),
            "lag_s": {"median": round(float(np.median(lag)), 4) if len(lag) else None,
                      "max": round(float(lag.max()), 4) if len(lag) else None},
        }


def notice(summary: dict[str, Any]) -> str:
    """The one line a real-time run says about itself."""
    lag = summary["lag_s"]
    lag_text = f"lag median {lag['median']:.2f} s, max {lag['max']:.2f} s" if lag["median"] is not None else "no estimate"
    behind = " (the pipeline fell behind)" if summary["skipped"] else ""
    return (f"real-time replay at {summary['rate']:g}x: {summary['skipped']} of {summary['keyframes']} keyframes "
            f"skipped{behind}, {lag_text}")
