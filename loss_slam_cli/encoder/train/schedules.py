"""Step-indexed schedules: linear warm-up then a cosine from `base` to `final` (DINO's `cosine_scheduler`).

Evaluated per step as a pure function, so a resumed run sees exactly the values an uninterrupted one does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class CosineSchedule:
    base: float
    final: float
    total_steps: int
    warmup_steps: int = 0
    warmup_start: float = 0.0

    def __call__(self, step: int) -> float:
        if step < self.warmup_steps:
            return self.warmup_start + (self.base - self.warmup_start) * step / self.warmup_steps
        span = max(self.total_steps - self.warmup_steps, 1)
        progress = min(max(step - self.warmup_steps, 0), span) / span
        return self.final + 0.5 * (self.base - self.final) * (1.0 + math.cos(math.pi * progress))


@dataclass(frozen=True)
class LinearWarmup:
    """Linear from `start` to `end` over `warmup_steps`, then constant (DINO's teacher temperature)."""

    start: float
    end: float
    warmup_steps: int

    def __call__(self, step: int) -> float:
        if step >= self.warmup_steps or self.warmup_steps <= 0:
            return self.end
        return self.start + (self.end - self.start) * step / self.warmup_steps
