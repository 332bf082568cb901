"""Timestamp association of an estimate with its reference (evo's `nearest_time` semantics).

The shorter of the two trajectories is the query: each of its poses takes the nearest pose of the
longer one, if that lies within `max_diff`. With equal lengths the estimate is the query. The offset is
added to the estimate's stamps (so it is subtracted from the reference's when the reference is searched).
Several query poses may take the same target pose; a query stamp exactly half-way between two target
stamps takes the earlier one. `t_start` / `t_end` crop the reference (inclusive) before matching.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loss_slam_cli.errors import InputError
from loss_slam_cli.trajectory import Trajectory

# Upper bound on the (queries x targets) distance matrix of the unsorted fallback, in elements.
_LINEAR_SEARCH_BLOCK = 4_000_000


@dataclass(frozen=True)
class Association:
    """Matched pose pairs: `reference[k]` belongs to `estimate[k]`.

    The index arrays point into the trajectories given to `associate_trajectories` (the reference before
    cropping to t_start/t_end).
    """

    reference: Trajectory
    estimate: Trajectory
    reference_indices: np.ndarray
    estimate_indices: np.ndarray

    def __len__(self) -> int:
        return len(self.reference_indices)


def nearest_time_matches(
    query: np.ndarray, target: np.ndarray, max_diff: float = 0.01, target_offset: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """For each query stamp, the index of the nearest target stamp (+ offset) within `max_diff`.

    Returns (query_indices, target_indices) of the matched pairs, in query order. Sorted targets are
    searched by bisection; unsorted ones by brute force (first minimum wins).
    """
    query = np.asarray(query, dtype=np.float64).reshape(-1)
    target = np.asarray(target, dtype=np.float64).reshape(-1) + target_offset
    empty = np.zeros(0, dtype=np.int64)
    if len(query) == 0 or len(target) == 0:
        return empty, empty.copy()
    if np.all(np.diff(target) >= 0):
        return _sorted_matches(query, target, max_diff)
    return _unsorted_matches(query, target, max_diff)


def _sorted_matches(query: np.ndarray, target: np.ndarray, max_diff: float) -> tuple[np.ndarray, np.ndarray]:
    in_span = (query >= target[0] - max_diff) & (query <= target[-1] + max_diff)
    upper = np.minimum(np.searchsorted(target, query, side="right"), len(target) - 1)
    to_upper = target[upper] - query
    to_lower = np.full_like(query, np.inf)
    has_lower = upper > 0
    to_lower[has_lower] = query[has_lower] - target[upper[has_lower] - 1]
    take_upper = (to_upper <= max_diff) & (to_upper < to_lower)
    take_lower = ~take_upper & (to_lower <= max_diff) & (to_lower <= to_upper)
    matched = in_span & (take_upper | take_lower)
    chosen = np.where(take_upper, upper, upper - 1)
    return np.nonzero(matched)[0].astype(np.int64), chosen[matched].astype(np.int64)


def _unsorted_matches(query: np.ndarray, target: np.ndarray, max_diff: float) -> tuple[np.ndarray, np.ndarray]:
    block = max(1, _LINEAR_SEARCH_BLOCK // len(target))
    nearest = np.empty(len(query), dtype=np.int64)
    gap = np.empty(len(query))
    for start in range(0, len(query), block):
        diffs = np.abs(target[None, :] - query[start : start + block, None])
        nearest[start : start + block] = np.argmin(diffs, axis=1)
        gap[start : start + block] = diffs[np.arange(len(diffs)), nearest[start : start + block]]
    matched = gap <= max_diff
    return np.nonzero(matched)[0].astype(np.int64), nearest[matched]


def crop_to_time_range(trajectory: Trajectory, t_start: float | None, t_end: float | None) -> np.ndarray:
    """Indices of the poses with t_start <= t <= t_end (None: unbounded)."""
    if t_start is not None and t_end is not None and t_start > t_end:
        raise InputError(None, f"t_start {t_start} is after t_end {t_end}")
    keep = np.ones(len(trajectory), dtype=bool)
    if t_start is not None:
        keep &= trajectory.timestamps >= t_start
    if t_end is not None:
        keep &= trajectory.timestamps <= t_end
    return np.nonzero(keep)[0]


def associate_trajectories(
    reference: Trajectory,
    estimate: Trajectory,
    max_diff: float = 0.01,
    offset: float = 0.0,
    t_start: float | None = None,
    t_end: float | None = None,
) -> Association:
    """Pair estimate poses with reference poses by nearest timestamp (see the module docstring).

    Raises InputError when the time range leaves no reference pose or no pair is found.
    """
    if max_diff < 0:
        raise InputError(None, f"t_max_diff must be >= 0, got {max_diff}")
    kept = crop_to_time_range(reference, t_start, t_end)
    if len(kept) == 0:
        raise InputError(None, f"no reference poses between t_start={t_start} and t_end={t_end}")
    ref_stamps = reference.timestamps[kept]
    if len(estimate) > len(kept):
        ref_idx, est_idx = nearest_time_matches(ref_stamps, estimate.timestamps, max_diff, offset)
    else:
        est_idx, ref_idx = nearest_time_matches(estimate.timestamps, ref_stamps, max_diff, -offset)
    if len(ref_idx) == 0:
        raise InputError(None, _no_overlap_message(ref_stamps, estimate.timestamps, max_diff, offset))
    ref_idx = kept[ref_idx]
    return Association(reference.subset(ref_idx), estimate.subset(est_idx), ref_idx, est_idx)


def _span(stamps: np.ndarray) -> str:
    return f"{stamps[0]:.6f}..{stamps[-1]:.6f} s" if len(stamps) else "empty"


def _no_overlap_message(ref_stamps: np.ndarray, est_stamps: np.ndarray, max_diff: float, offset: float) -> str:
    return (
        f"no overlap in time: no estimate stamp (+ t_offset {offset:g} s) within t_max_diff {max_diff:g} s "
        f"of a reference stamp (estimate {_span(est_stamps)}, reference {_span(ref_stamps)})"
    )
