"""Landmark factors: the plain bearing-range factor and the two mixture factors over association hypotheses.

One observation z (bearing + range from pose X) has hypotheses L_1..L_n with prior weights w_i (normalised).
Component i has the whitened residual e_i = Sigma^-1/2 (h(X, L_i) - z) and cost c_i = 0.5 |e_i|^2 - log w_i.

- Max-mixture (Olson & Agarwal; the authors' ContinuousMaxMixtureFactor): error = min_i c_i, linearised
  as the argmin component alone.
- EM (Bowman et al. 2017; the authors' ContinuousEMFactor): responsibilities r_i = softmax(-c_i),
  error = sum_i r_i c_i, linearised as the stacked sqrt(r_i)-scaled whitened components. The
  responsibilities are recomputed from the values every time the factor is linearised (each iSAM2
  relinearisation), and held fixed within that linear step, which is the M-step. Its gradient
  J^T e = sum_i r_i grad(0.5 |e_i|^2) is exactly the gradient of the mixture's negative log-likelihood
  -log sum_i w_i exp(-0.5 |e_i|^2).

Both are `gtsam.CustomFactor`s with a unit noise model: the components are native BearingRangeFactor3D
objects whose `linearize` gives the whitened Jacobians and residuals. One extra row with a zero Jacobian
carries the -log w constant, so that 0.5 |error|^2 equals the costs above exactly.
"""

from __future__ import annotations

from typing import Sequence

import gtsam
import numpy as np

from loss_slam_cli.slam.noise_model import MeasurementNoise

POSE_DIM = 6
POINT_DIM = 3
MEAS_DIM = 3


def bearing_range_factor(
    pose_key: int, landmark_key: int, bearing: np.ndarray, measured_range: float, noise: MeasurementNoise
) -> gtsam.BearingRangeFactor3D:
    """A bearing (unit ray in the camera frame) + range measurement of a landmark from a pose."""
    b = np.asarray(bearing, dtype=float)
    return gtsam.BearingRangeFactor3D(
        pose_key, landmark_key, gtsam.Unit3(b / np.linalg.norm(b)), float(measured_range), noise.model(measured_range)
    )


def softmin_weights(costs: np.ndarray) -> np.ndarray:
    """softmax(-costs), computed stably."""
    c = np.asarray(costs, dtype=float)
    z = np.exp(-(c - c.min()))
    return z / z.sum()


class MixtureComponents:
    """The n bearing-range components of one observation, evaluated together."""

    def __init__(
        self,
        pose_key: int,
        landmark_keys: Sequence[int],
        bearing: np.ndarray,
        measured_range: float,
        noise: MeasurementNoise,
        weights: Sequence[float],
    ):
        w = np.asarray(weights, dtype=float)
        if len(landmark_keys) < 1 or len(w) != len(landmark_keys):
            raise ValueError("one weight per hypothesis, at least one hypothesis")
        if np.any(w <= 0):
            raise ValueError("hypothesis weights must be positive")
        self.pose_key = pose_key
        self.landmark_keys = list(landmark_keys)
        self.neg_log_weights = -np.log(w / w.sum())
        self.components = [bearing_range_factor(pose_key, k, bearing, measured_range, noise) for k in self.landmark_keys]

    @property
    def keys(self) -> list[int]:
        return [self.pose_key, *self.landmark_keys]

    def linearize(self, values: gtsam.Values) -> tuple[list[np.ndarray], np.ndarray]:
        """Whitened Jacobians (3x9: pose then landmark) and whitened residuals (n x 3) of every component."""
        jacobians, residuals = [], np.empty((len(self.components), MEAS_DIM))
        for i, c in enumerate(self.components):
            A, b = c.linearize(values).jacobian()
            jacobians.append(A)
            residuals[i] = -b
        return jacobians, residuals

    def costs(self, residuals: np.ndarray) -> np.ndarray:
        """c_i = 0.5 |e_i|^2 - log w_i."""
        return 0.5 * np.einsum("ij,ij->i", residuals, residuals) + self.neg_log_weights

    def costs_at(self, values: gtsam.Values) -> np.ndarray:
        return self.costs(np.array([c.whitenedError(values) for c in self.components]))


def max_mixture_factor(components: MixtureComponents) -> gtsam.CustomFactor:
    """error = min_i c_i; the linearisation is the argmin component's (rows: 3 whitened + 1 constant)."""
    n = len(components.landmark_keys)

    def error(_: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        jacobians, residuals = components.linearize(values)
        k = int(np.argmin(components.costs(residuals)))
        if H is not None:
            A = jacobians[k]
            H[0] = np.vstack([A[:, :POSE_DIM], np.zeros((1, POSE_DIM))])
            for i in range(n):
                Hi = np.zeros((MEAS_DIM + 1, POINT_DIM))
                if i == k:
                    Hi[:MEAS_DIM] = A[:, POSE_DIM:]
                H[1 + i] = Hi
        return np.append(residuals[k], np.sqrt(2.0 * components.neg_log_weights[k]))

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(MEAS_DIM + 1), components.keys, error)


def em_factor(components: MixtureComponents) -> gtsam.CustomFactor:
    """error = sum_i r_i c_i; linearised as the stacked sqrt(r_i)-scaled components (3n + 1 rows)."""
    n = len(components.landmark_keys)

    def error(_: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        jacobians, residuals = components.linearize(values)
        r = softmin_weights(components.costs(residuals))
        s = np.sqrt(r)
        if H is not None:
            H[0] = np.vstack([*(s[i] * jacobians[i][:, :POSE_DIM] for i in range(n)), np.zeros((1, POSE_DIM))])
            for i in range(n):
                Hi = np.zeros((MEAS_DIM * n + 1, POINT_DIM))
                Hi[MEAS_DIM * i : MEAS_DIM * (i + 1)] = s[i] * jacobians[i][:, POSE_DIM:]
                H[1 + i] = Hi
        constant = np.sqrt(2.0 * float(r @ components.neg_log_weights))
        return np.append((s[:, None] * residuals).reshape(-1), constant)

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(MEAS_DIM * n + 1), components.keys, error)
