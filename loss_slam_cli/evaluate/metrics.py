"""Absolute and relative pose errors of matched (N,4,4) pose stacks, the definitions evo uses.

APE of pair i: E_i = inv(P_i) Q_i (P estimate, Q reference). RPE of an index pair (i, j):
E = inv(inv(Q_i) Q_j) inv(P_i) P_j (TUM RGB-D benchmark). A pose relation turns each E into one number.
"""

from __future__ import annotations

from enum import Enum

import numpy as np

from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.transforms import invert


class PoseRelation(str, Enum):
    """What of the error pose is measured (values are evo's PoseRelation member names)."""

    TRANSLATION = "translation_part"
    ROTATION_PART = "rotation_part"  # Frobenius norm of R_E - I
    ROTATION_ANGLE_DEG = "rotation_angle_deg"
    ROTATION_ANGLE_RAD = "rotation_angle_rad"
    FULL = "full_transformation"  # Frobenius norm of E - I
    POINT_DISTANCE = "point_distance"  # APE: as translation; RPE: | |dq| - |dp| |
    POINT_DISTANCE_RATIO = "point_distance_error_ratio"  # RPE only, percent of |dq|


UNITS = {
    PoseRelation.TRANSLATION: "m",
    PoseRelation.POINT_DISTANCE: "m",
    PoseRelation.ROTATION_ANGLE_DEG: "deg",
    PoseRelation.ROTATION_ANGLE_RAD: "rad",
    PoseRelation.ROTATION_PART: "",
    PoseRelation.FULL: "",
    PoseRelation.POINT_DISTANCE_RATIO: "%",
}


# Command-line / config names; evo's `-r` spellings are accepted too.
RELATION_NAMES = {
    "trans": PoseRelation.TRANSLATION,
    "rot": PoseRelation.ROTATION_ANGLE_DEG,
    "rot-rad": PoseRelation.ROTATION_ANGLE_RAD,
    "rot-part": PoseRelation.ROTATION_PART,
    "full": PoseRelation.FULL,
    "point-distance": PoseRelation.POINT_DISTANCE,
    "point-distance-ratio": PoseRelation.POINT_DISTANCE_RATIO,
}
_EVO_RELATION_NAMES = {
    "trans_part": PoseRelation.TRANSLATION,
    "angle_deg": PoseRelation.ROTATION_ANGLE_DEG,
    "angle_rad": PoseRelation.ROTATION_ANGLE_RAD,
    "rot_part": PoseRelation.ROTATION_PART,
    "point_distance": PoseRelation.POINT_DISTANCE,
    "point_distance_error_ratio": PoseRelation.POINT_DISTANCE_RATIO,
}


def parse_pose_relation(name: str) -> PoseRelation:
    """A pose relation from its short name (`trans`, `rot`, ...), evo's `-r` name or its enum value."""
    key = name.strip().lower()
    for table in (RELATION_NAMES, _EVO_RELATION_NAMES):
        if key in table:
            return table[key]
    try:
        return PoseRelation(key)
    except ValueError:
        raise UsageError(f"unknown pose relation '{name}' (choose from {', '.join(RELATION_NAMES)})") from None


class DeltaUnit(str, Enum):
    """Unit of the RPE pair spacing (evo's -u letters)."""

    FRAMES = "f"
    METRES = "m"
    DEGREES = "d"
    RADIANS = "r"


_DELTA_UNIT_NAMES = {
    "frames": DeltaUnit.FRAMES,
    "metres": DeltaUnit.METRES,
    "meters": DeltaUnit.METRES,
    "degrees": DeltaUnit.DEGREES,
    "radians": DeltaUnit.RADIANS,
}


def parse_delta_unit(name: str) -> DeltaUnit:
    """f | m | d | r, or frames, metres (meters), degrees, radians."""
    key = name.strip().lower()
    if key in _DELTA_UNIT_NAMES:
        return _DELTA_UNIT_NAMES[key]
    try:
        return DeltaUnit(key)
    except ValueError:
        raise UsageError(f"unknown delta unit '{name}' (choose from f, m, d, r)") from None


def rotation_angles(rotations: np.ndarray) -> np.ndarray:
    """Angles in [0, pi] of a stack of rotation matrices, accurate near 0 and pi (atan2 of sin and cos)."""
    R = np.asarray(rotations, dtype=np.float64)
    cos = (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0) / 2.0
    skew = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    sin = np.linalg.norm(skew, axis=-1) / 2.0
    return np.arctan2(sin, cos)


def _relation_of_error_poses(errors: np.ndarray, relation: PoseRelation) -> np.ndarray:
    if relation in (PoseRelation.TRANSLATION, PoseRelation.POINT_DISTANCE):
        return np.linalg.norm(errors[:, :3, 3], axis=1)
    if relation is PoseRelation.ROTATION_PART:
        return np.linalg.norm(errors[:, :3, :3] - np.eye(3), axis=(1, 2))
    if relation is PoseRelation.FULL:
        return np.linalg.norm(errors - np.eye(4), axis=(1, 2))
    if relation is PoseRelation.ROTATION_ANGLE_RAD:
        return rotation_angles(errors[:, :3, :3])
    if relation is PoseRelation.ROTATION_ANGLE_DEG:
        return np.rad2deg(rotation_angles(errors[:, :3, :3]))
    raise UsageError(f"pose relation {relation.value} is not defined here")


def ape_errors(reference: np.ndarray, estimate: np.ndarray, relation: PoseRelation) -> np.ndarray:
    """Absolute pose error of each matched pair of (N,4,4) poses."""
    reference, estimate = _checked_pair(reference, estimate)
    if relation is PoseRelation.POINT_DISTANCE_RATIO:
        raise UsageError("the point distance error ratio is an RPE relation; it is not defined for APE")
    if relation in (PoseRelation.TRANSLATION, PoseRelation.POINT_DISTANCE):
        return np.linalg.norm(estimate[:, :3, 3] - reference[:, :3, 3], axis=1)
    return _relation_of_error_poses(invert(estimate) @ reference, relation)


def rpe_pairs(
    poses: np.ndarray,
    delta: float,
    unit: DeltaUnit = DeltaUnit.FRAMES,
    all_pairs: bool = False,
    rel_tol: float = 0.1,
) -> np.ndarray:
    """(K,2) index pairs (i, j), i < j, spaced by `delta` along the (N,4,4) poses.

    Consecutive mode: frames - every delta-th pose; metres / angle - the next pose at which the path
    length (or the summed rotation angle) since the last chosen pose reaches delta.
    All-pairs mode: frames - (i, i + delta) for every i; metres - for every i the j whose path length from
    i is nearest to delta, kept if within delta * rel_tol; angle - every j whose direct rotation angle
    from i is within delta +- delta * rel_tol.
    """
    poses = np.asarray(poses, dtype=np.float64)
    unit = DeltaUnit(unit)
    if delta < 0:
        raise UsageError(f"delta must be positive, got {delta}")
    if unit is DeltaUnit.FRAMES:
        if float(delta) != int(delta) or int(delta) < 1:
            raise UsageError(f"delta in frames must be a whole number >= 1, got {delta}")
        pairs = _pairs_by_index(len(poses), int(delta), all_pairs)
    elif unit is DeltaUnit.METRES:
        pairs = _pairs_by_path(poses[:, :3, 3], float(delta), float(delta) * rel_tol, all_pairs)
    else:
        bound = 180.0 if unit is DeltaUnit.DEGREES else np.pi
        if delta > bound:
            raise UsageError(f"delta angle must be within [0, {bound:g}] {unit.name.lower()}")
        to_rad = np.deg2rad if unit is DeltaUnit.DEGREES else float
        pairs = _pairs_by_angle(poses[:, :3, :3], to_rad(delta), to_rad(delta * rel_tol), all_pairs)
    if len(pairs) == 0:
        raise InputError(None, f"RPE delta {delta:g} ({unit.name.lower()}) gives no pose pairs: try a smaller delta")
    return pairs


def _pairs_by_index(n: int, delta: int, all_pairs: bool) -> np.ndarray:
    if all_pairs:
        first = np.arange(max(n - delta, 0))
        return np.stack([first, first + delta], axis=1)
    chosen = np.arange(0, n, delta)
    return np.stack([chosen[:-1], chosen[1:]], axis=1)


def _pairs_by_path(positions: np.ndarray, delta: float, tol: float, all_pairs: bool) -> np.ndarray:
    steps = np.linalg.norm(positions[1:] - positions[:-1], axis=1)
    if not all_pairs:
        chosen = [0]
        travelled = 0.0
        for j, step in enumerate(steps.tolist(), start=1):
            travelled += step
            if travelled >= delta:
                chosen.append(j)
                travelled = 0.0
        chosen_arr = np.array(chosen)
        return np.stack([chosen_arr[:-1], chosen_arr[1:]], axis=1)
    path = np.concatenate([[0.0], np.cumsum(steps)])
    n = len(path)
    first = np.arange(n - 1)
    # path is non-decreasing, so |path[j] - path[i] - delta| over j > i is minimal next to where path
    # crosses path[i] + delta: look at a few neighbours of that crossing, then take the first index of a
    # run of equal path lengths (a standing robot), as a first-minimum search would.
    crossing = np.searchsorted(path, path[first] + delta, side="left")
    window = crossing[:, None] + np.arange(-2, 3)[None, :]
    window = np.clip(window, first[:, None] + 1, n - 1)
    miss = np.abs((path[window] - path[first, None]) - delta)
    best = window[first, np.argmin(miss, axis=1)]
    best = np.maximum(np.searchsorted(path, path[best], side="left"), first + 1)
    keep = np.abs((path[best] - path[first]) - delta) <= tol
    return np.stack([first[keep], best[keep]], axis=1)


def _pairs_by_angle(rotations: np.ndarray, delta: float, tol: float, all_pairs: bool) -> np.ndarray:
    if not all_pairs:
        steps = rotation_angles(np.swapaxes(rotations[:-1], 1, 2) @ rotations[1:])
        pairs = []
        start, turned = 0, 0.0
        for j, step in enumerate(steps.tolist(), start=1):
            turned += step
            if turned >= delta:
                pairs.append((start, j))
                start, turned = j, 0.0
        return np.array(pairs, dtype=np.int64).reshape(-1, 2)
    return _all_pairs_within_angle(rotations, delta - tol, delta + tol)


# (R_i^T R_j)[a, b] = sum_k R_i[k, a] R_j[k, b] is a dot product of R_j's 9 entries (row-major, index 3k + b)
# with coefficients taken from R_i. Rows: the trace and the three skew differences M21-M12, M02-M20, M10-M01.
_TERMS = [
    [(k, a, 3 * k + a, 1.0) for k in range(3) for a in range(3)],
    [(k, 2, 3 * k + 1, 1.0) for k in range(3)] + [(k, 1, 3 * k + 2, -1.0) for k in range(3)],
    [(k, 0, 3 * k + 2, 1.0) for k in range(3)] + [(k, 2, 3 * k + 0, -1.0) for k in range(3)],
    [(k, 1, 3 * k + 0, 1.0) for k in range(3)] + [(k, 0, 3 * k + 1, -1.0) for k in range(3)],
]
_PAIR_BLOCK_ELEMENTS = 2_000_000


def _all_pairs_within_angle(rotations: np.ndarray, low: float, high: float) -> np.ndarray:
    """Every (i, j), i < j, whose relative rotation angle lies in [low, high]; blocks of i against all j > i."""
    n = len(rotations)
    flat = rotations.reshape(n, 9)
    found = []
    block = max(1, _PAIR_BLOCK_ELEMENTS // max(n, 1))
    for start in range(0, n - 1, block):
        rows = np.arange(start, min(start + block, n - 1))
        coefficients = np.zeros((len(rows), 4, 9))
        for term, entries in enumerate(_TERMS):
            for k, a, index, sign in entries:
                coefficients[:, term, index] += sign * rotations[rows, k, a]
        products = (coefficients.reshape(-1, 9) @ flat[start + 1 :].T).reshape(len(rows), 4, -1)
        cos = (products[:, 0] - 1.0) / 2.0
        sin = np.sqrt(products[:, 1] ** 2 + products[:, 2] ** 2 + products[:, 3] ** 2) / 2.0
        angles = np.arctan2(sin, cos)
        later = (start + 1 + np.arange(n - start - 1))[None, :] > rows[:, None]
        r, c = np.nonzero(later & (low <= angles) & (angles <= high))
        found.append(np.stack([rows[r], start + 1 + c], axis=1))
    return np.concatenate(found).astype(np.int64) if found else np.zeros((0, 2), dtype=np.int64)


def rpe_errors(
    reference: np.ndarray, estimate: np.ndarray, relation: PoseRelation, pairs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Relative pose error of each index pair; returns (errors, the pairs they belong to).

    The pairs shrink only for the point distance ratio, which skips pairs whose reference distance is 0.
    """
    reference, estimate = _checked_pair(reference, estimate)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    i, j = pairs[:, 0], pairs[:, 1]
    if relation in (PoseRelation.POINT_DISTANCE, PoseRelation.POINT_DISTANCE_RATIO):
        ref_dist = np.linalg.norm(reference[i, :3, 3] - reference[j, :3, 3], axis=1)
        est_dist = np.linalg.norm(estimate[i, :3, 3] - estimate[j, :3, 3], axis=1)
        errors = np.abs(ref_dist - est_dist)
        if relation is PoseRelation.POINT_DISTANCE:
            return errors, pairs
        moved = ref_dist != 0
        if not moved.any():
            raise InputError(None, "the reference does not move between any RPE pair: no distance ratio")
        return errors[moved] / ref_dist[moved] * 100, pairs[moved]
    ref_rel = invert(reference[i]) @ reference[j]
    est_rel = invert(estimate[i]) @ estimate[j]
    return _relation_of_error_poses(invert(ref_rel) @ est_rel, relation), pairs


def _checked_pair(reference: np.ndarray, estimate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    reference = np.asarray(reference, dtype=np.float64).reshape(-1, 4, 4)
    estimate = np.asarray(estimate, dtype=np.float64).reshape(-1, 4, 4)
    if len(reference) != len(estimate):
        raise ValueError(f"{len(reference)} reference poses but {len(estimate)} estimated poses")
    return reference, estimate
