"""Summary statistics of an error vector (the set evo reports; std is the population std)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class ErrorStatistics:
    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    sse: float
    count: int

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


STATISTIC_NAMES = ("rmse", "mean", "median", "std", "min", "max", "sse")


def error_statistics(errors: np.ndarray) -> ErrorStatistics:
    """rmse, mean, median, std (ddof 0), min, max and the sum of squares of a non-empty error vector."""
    errors = np.asarray(errors, dtype=np.float64).reshape(-1)
    if len(errors) == 0:
        raise ValueError("no errors to summarise")
    squared = errors**2
    return ErrorStatistics(
        rmse=float(np.sqrt(np.mean(squared))),
        mean=float(np.mean(errors)),
        median=float(np.median(errors)),
        std=float(np.std(errors)),
        min=float(np.min(errors)),
        max=float(np.max(errors)),
        sse=float(np.sum(squared)),
        count=len(errors),
    )
