"""The incremental factor graph: iSAM2 with poses X(i) (Pose3) and landmarks L(j) (Point3).

Every `update` hands iSAM2 only the factors and values that are new since the last one (iSAM2 keeps
the rest), as gtsam's examples recommend and `Pose3ISAM2Example.py` forgets to do. Estimates and marginals
are read per key, never by building a batch `Marginals` object. A failing solve becomes an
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
        self._factors = gtsam.NonlinearFactorGraph()
        self._values = gtsam.Values()
        self.n_factors = 0

    def add_factor(self, factor: gtsam.NonlinearFactor) -> None:
        self._factors.add(factor)

    def add_value(self, key: int, value: gtsam.Pose3 | np.ndarray) -> None:
        self._values.insert(key, value)

    def update(self) -> None:
        """Hand the pending factors and values to iSAM2 (one incremental Gauss-Newton step)."""
        factors, values = self._factors, self._values
        self._factors, self._values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        try:
            self.last_result = self.isam.update(factors, values)
        except RuntimeError as exc:
            raise self._translate(exc) from None
        self.n_factors += factors.size()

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
