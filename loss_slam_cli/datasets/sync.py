"""Matching streams in time: one-to-one RGB <-> depth association, poses at image stamps."""

from __future__ import annotations

import numpy as np

from loss_slam_cli.trajectory import Trajectory
from loss_slam_cli.transforms import pose_matrix


def associate_one_to_one(first: np.ndarray, second: np.ndarray, max_difference: float) -> np.ndarray:
    """(M, 2) index pairs (i into `first`, j into `second`), sorted by i.

    The semantics of the TUM benchmark's associate.py: every pair closer than `max_difference`
    (strictly) is a candidate; candidates are taken closest first, each stamp used at most once.
    """
    first = np.asarray(first, dtype=np.float64)
    second = np.asarray(second, dtype=np.float64)
    if len(first) == 0 or len(second) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    order = np.argsort(second, kind="stable")
    sorted_second = second[order]
    lo = np.searchsorted(sorted_second, first - max_difference, side="right")
    hi = np.searchsorted(sorted_second, first + max_difference, side="left")
    counts = np.maximum(hi - lo, 0)
    i = np.repeat(np.arange(len(first)), counts)
    offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    j = order[np.repeat(lo, counts) + offsets]
    diff = np.abs(first[i] - second[j])
    keep = diff < max_difference
    i, j, diff = i[keep], j[keep], diff[keep]
    used_first = np.zeros(len(first), dtype=bool)
    used_second = np.zeros(len(second), dtype=bool)
    pairs = []
    for k in np.lexsort((j, i, diff)):
        a, b = i[k], j[k]
        if not used_first[a] and not used_second[b]:
            used_first[a] = used_second[b] = True
            pairs.append((a, b))
    pairs.sort()
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def _slerp(q0: np.ndarray, q1: np.ndarray, alpha: float) -> np.ndarray:
    """Shortest-path spherical interpolation of unit quaternions (x, y, z, w)."""
    if float(np.dot(q0, q1)) < 0.0:
        q1 = -q1
    # angle between the 4-vectors, accurate for small angles (arccos of the dot product is not)
    theta = 2.0 * np.arctan2(np.linalg.norm(q1 - q0), np.linalg.norm(q1 + q0))
    if theta < 1e-12:
        return q0.copy()
    q = (np.sin((1.0 - alpha) * theta) * q0 + np.sin(alpha * theta) * q1) / np.sin(theta)
    return q / np.linalg.norm(q)


def poses_at(trajectory: Trajectory, stamps: np.ndarray, tolerance: float) -> list[np.ndarray | None]:
    """4x4 T_world_body of `trajectory` at each stamp, or None where it has no pose.

    Inside the trajectory's time span the pose is interpolated between the two neighbouring
    samples (position linearly, rotation by slerp); outside it the nearest end sample is used
    when it lies within `tolerance`, otherwise there is no pose.
    """
    ts = trajectory.timestamps
    out: list[np.ndarray | None] = []
    if len(ts) == 0:
        return [None] * len(stamps)
    for t in np.asarray(stamps, dtype=np.float64):
        k = int(np.searchsorted(ts, t, side="left"))
        if k < len(ts) and ts[k] == t:
            out.append(pose_matrix(trajectory.positions[k], trajectory.quaternions[k]))
        elif k == 0 or k == len(ts):
            end = 0 if k == 0 else len(ts) - 1
            near = abs(ts[end] - t) <= tolerance
            out.append(pose_matrix(trajectory.positions[end], trajectory.quaternions[end]) if near else None)
        else:
            alpha = (t - ts[k - 1]) / (ts[k] - ts[k - 1])
            p = (1.0 - alpha) * trajectory.positions[k - 1] + alpha * trajectory.positions[k]
            q = _slerp(trajectory.quaternions[k - 1], trajectory.quaternions[k], alpha)
            out.append(pose_matrix(p, q))
    return out
