"""Noise models of the factor graph: landmark measurements, odometry steps and the first-pose prior.

Landmark measurement = bearing (unit ray, 2 dof on the sphere) + range (1 dof), camera optical frame:

    sigma_bearing = pixel_sigma / f                                   (rad, isotropic on the sphere)
    sigma_range(r) = range_sigma + range_sigma_quadratic * r ** 2     (m, r = measured range)

A centroid that is off by `pixel_sigma` pixels moves the ray by pixel_sigma / f radians; depth sensors
(structured light, ToF, stereo) lose precision roughly with the square of the distance, and the constant
term covers the spread of depth inside an object mask at short range.

"auto" (the default of pixel_sigma and range_sigma) takes the spread measured for the detections' encoder
through the whole front end (bench/latent_gate.py: detections about their object's mean detected point):
`bearing_sigma_rad`, `range_sigma_m` and `range_sigma_quadratic`; without a measurement (the oracle's
detections, an unmeasured encoder) the fallbacks FALLBACK_PIXEL_SIGMA px and FALLBACK_RANGE_SIGMA m
(+ range_sigma_quadratic * r^2) apply. A number always wins.

Odometry between consecutive keyframes: in gtsam's Pose3 tangent order (rx, ry, rz, tx, ty, tz), diagonal
from two sigmas, or a full 6x6 covariance where the source states how its axes' errors go together.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from loss_slam_cli.errors import UsageError

AUTO = "auto"
FALLBACK_PIXEL_SIGMA = 2.0  # px
FALLBACK_RANGE_SIGMA = 0.02  # m


def _positive(name: str, value: float) -> float:
    if not (np.isfinite(value) and value > 0):
        raise UsageError(f"{name} must be a positive finite number, got {value}")
    return float(value)


@dataclass(frozen=True)
class MeasurementNoise:
    """Bearing-range measurement noise; range noise grows with the measured range."""

    bearing_sigma: float  # rad
    range_sigma: float  # m
    range_sigma_quadratic: float  # 1/m

    def __post_init__(self) -> None:
        _positive("bearing sigma", self.bearing_sigma)
        _positive("range_sigma", self.range_sigma)
        if not (np.isfinite(self.range_sigma_quadratic) and self.range_sigma_quadratic >= 0):
            raise UsageError(f"range_sigma_quadratic must be >= 0, got {self.range_sigma_quadratic}")

    @classmethod
    def from_pixels(cls, pixel_sigma: float, focal_length: float, range_sigma: float, quadratic: float) -> "MeasurementNoise":
        return cls(_positive("pixel_sigma", pixel_sigma) / _positive("focal length", focal_length), range_sigma, quadratic)

    def sigmas(self, measured_range: float) -> np.ndarray:
        """(bearing, bearing, range) standard deviations for a measurement at this range."""
        return np.array([self.bearing_sigma, self.bearing_sigma, self.range_sigma + self.range_sigma_quadratic * measured_range**2])

    def model(self, measured_range: float) -> gtsam.noiseModel.Diagonal:
        return gtsam.noiseModel.Diagonal.Sigmas(self.sigmas(measured_range))


def _auto_or_number(name: str, value: float | str) -> float | None:
    if isinstance(value, str):
        if value != AUTO:
            raise UsageError(f"{name} must be a number or \"{AUTO}\", got {value!r}")
        return None
    return float(value)


def measurement_noise(
    pixel_sigma: float | str, range_sigma: float | str, range_sigma_quadratic: float, focal_length: float,
    measured: dict[str, float] | None,
) -> tuple[MeasurementNoise, str]:
    """The noise model for these settings ("auto": `measured`, else the fallbacks) and where it came from."""
    pixel = _auto_or_number("--pixel-sigma ([slam] pixel_sigma)", pixel_sigma)
    rng = _auto_or_number("--range-sigma ([slam] range_sigma)", range_sigma)
    f = _positive("focal length", focal_length)
    sources = []
    if pixel is not None:
        bearing = _positive("pixel_sigma", pixel) / f
        sources.append("bearing given")
    elif measured:
        bearing = float(measured["bearing_sigma_rad"])
        sources.append("bearing measured")
    else:
        bearing = FALLBACK_PIXEL_SIGMA / f
        sources.append(f"bearing fallback {FALLBACK_PIXEL_SIGMA} px")
    if rng is not None:
        r0, r2 = rng, range_sigma_quadratic
        sources.append("range given")
    elif measured:
        r0, r2 = float(measured["range_sigma_m"]), float(measured["range_sigma_quadratic"])
        sources.append("range measured")
    else:
        r0, r2 = FALLBACK_RANGE_SIGMA, range_sigma_quadratic
        sources.append(f"range fallback {FALLBACK_RANGE_SIGMA} m")
    return MeasurementNoise(bearing, r0, r2), ", ".join(sources)


def odometry_model(sigma_rotation: float, sigma_translation: float) -> gtsam.noiseModel.Diagonal:
    """Noise of one keyframe-to-keyframe odometry step (rad per rotation axis, m per translation axis)."""
    s_r = _positive("odometry rotation sigma", sigma_rotation)
    s_t = _positive("odometry translation sigma", sigma_translation)
    return gtsam.noiseModel.Diagonal.Sigmas(np.array([s_r, s_r, s_r, s_t, s_t, s_t]))


def checked_odometry_covariance(covariance: np.ndarray, source: str) -> np.ndarray:
    """The 6x6 covariance of one odometry step (tangent order above), checked once, where it enters the back end."""
    C = np.asarray(covariance, dtype=float)
    if C.shape != (6, 6) or not np.all(np.isfinite(C)) or not np.allclose(C, C.T) or np.linalg.eigvalsh(C).min() <= 0:
        raise UsageError(f"odometry covariance of {source}: must be a symmetric positive definite 6x6 matrix, got {C.tolist()}")
    return C


def odometry_covariance_model(covariance: np.ndarray) -> gtsam.noiseModel.Gaussian:
    """Noise of one odometry step with cross-axis terms, from a covariance checked by `checked_odometry_covariance`."""
    return gtsam.noiseModel.Gaussian.Covariance(np.asarray(covariance, dtype=float))


def prior_model(sigma: float) -> gtsam.noiseModel.Diagonal:
    """The first-pose prior: it fixes the map's frame to the odometry's first pose."""
    return gtsam.noiseModel.Isotropic.Sigma(6, _positive("prior_sigma", sigma))
