"""The incremental factor graph: iSAM2 with poses X(i) (Pose3) and landmarks L(j) (Point3).

Every `update` hands iSAM2 only the factors and values that are new since the last one (iSAM2 keeps
the rest), as gtsam's examples recommend and `Pose3ISAM2Example.py` forgets to do. Estimates and marginals
are read per key, never by building a batch `Marginals` object. A factor added with an `owner` (the back end
uses the observation's number) can later be removed by that owner: the removal goes to iSAM2 with the next
update (`removeFactorIndices`), so a merge or a discard swaps factors without a second solve; a variable
left without factors is dropped by iSAM2 itself. A failing solve becomes an
`OptimizationError` naming the variable, instead of gtsam's multi-line RuntimeError.
"""

from __future__ import annotations

import re
from typing import Callable, Sequence

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from loss_slam_cli.errors import OptimizationError

_SYMBOL = re.compile(r"Symbol:\s*([A-Za-z])(\d+)")


def pose_key(i: int) -> int:
    return X(i)


def landmark_key(j: int) -> int:
    return L(j)


class IncrementalGraph:
    """iSAM2 plus the new factors and values waiting for the next update."""

    def __init__(self, relinearize_threshold: float, relinearize_skip: int, describe: Callable[[str, int], str] | None = None):
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(relinearize_threshold)
        params.relinearizeSkip = relinearize_skip
        params.enablePartialRelinearizationCheck = True
        self.isam = gtsam.ISAM2(params)
        self.describe = describe or (lambda kind, index: f"{'pose' if kind == 'x' else 'landmark'} {index}")
        self._factors: list[tuple[gtsam.NonlinearFactor, int | None]] = []
        self._values = gtsam.Values()
        self._removals: list[int] = []
        self._slot: dict[int, int] = {}  # owner -> factor index in iSAM2
        self.n_factors = 0  # factors in iSAM2 (removed ones not counted)
        self.n_removed = 0

    @property
    def pending(self) -> bool:
        return bool(self._factors or self._removals)

    def add_factor(self, factor: gtsam.NonlinearFactor, owner: int | None = None) -> None:
        self._factors.append((factor, owner))

    def remove_factor(self, owner: int) -> None:
        """Remove the factor added with this owner (at the next update, or now if it is still pending)."""
        for k, (_, o) in enumerate(self._factors):
            if o == owner:
                del self._factors[k]
                return
        self._removals.append(self._slot.pop(owner))

    def add_value(self, key: int, value: gtsam.Pose3 | np.ndarray) -> None:
        self._values.insert(key, value)

    def update(self) -> None:
        """Hand the pending factors and values to iSAM2 (one incremental Gauss-Newton step)."""
        pending, values, removals = self._factors, self._values, self._removals
        self._factors, self._values, self._removals = [], gtsam.Values(), []
        factors = gtsam.NonlinearFactorGraph()
        for factor, _ in pending:
            factors.add(factor)
        try:
            self.last_result = self.isam.update(factors, values, removals)
        except RuntimeError as exc:
            raise self._translate(exc) from None
        for (_, owner), index in zip(pending, self.last_result.getNewFactorsIndices()):
            if owner is not None:
                self._slot[owner] = int(index)
        self.n_factors += factors.size() - len(removals)
        self.n_removed += len(removals)

    def _translate(self, exc: RuntimeError) -> Exception:
        text = " ".join(str(exc).split())
        if "ndeterminant" in text or "ndeterminate" in text:
            m = _SYMBOL.search(text)
            where = self.describe(m.group(1).lower(), int(m.group(2))) if m else "an unknown variable"
            return OptimizationError(
                f"iSAM2: indeterminant linear system near {where}: the variable is under-constrained "
                "(check the noise settings and the detections that observe it)"
            )
        return OptimizationError(f"iSAM2 failed: {text}")

    def pose(self, i: int) -> gtsam.Pose3:
        return self.isam.calculateEstimatePose3(X(i))

    def point(self, j: int) -> np.ndarray:
        return np.asarray(self.isam.calculateEstimatePoint3(L(j)), dtype=float)

    def estimate(self) -> gtsam.Values:
        return self.isam.calculateEstimate()

    def joint_marginal(self, keys: Sequence[int]) -> gtsam.JointMarginal:
        try:
            return self.isam.jointMarginalCovariance(list(keys))
        except RuntimeError as exc:
            raise self._translate(exc) from None

    def marginal_covariance(self, key: int) -> np.ndarray:
        try:
            return np.asarray(self.isam.marginalCovariance(key))
        except RuntimeError as exc:
            raise self._translate(exc) from None
