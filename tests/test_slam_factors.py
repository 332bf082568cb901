"""Max-mixture and EM factors: errors by their definitions, Jacobians against central finite differences.

gtsam's bearing Jacobian treats the derivative of Unit3's local coordinates as the identity, which is exact
only at zero residual; with the residuals of real hypotheses the native factor itself differs from finite
differences by 1e-4 to 1e-3 relative. So Jacobians are compared with RTOL relative to their norm.
"""

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X

from loss_slam_cli.slam.factors import MixtureComponents, bearing_range_factor, em_factor, max_mixture_factor, softmin_weights
from loss_slam_cli.slam.noise_model import MeasurementNoise

RTOL = 5e-3  # the hypotheses here sit up to ~7 sigma off; the approximation grows with the residual
NOISE = MeasurementNoise.from_pixels(2.0, 400.0, 0.02, 0.01)
POSE = gtsam.Pose3(gtsam.Rot3.Ypr(0.3, -0.1, 0.05), gtsam.Point3(1.0, 2.0, 0.5))
LANDMARKS = [np.array([4.0, 3.0, 1.0]), np.array([4.05, 3.1, 0.95]), np.array([3.9, 2.9, 1.1])]


def measurement(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    p = np.asarray(POSE.transformTo(LANDMARKS[0])) + rng.normal(0, 0.02, 3)
    return p / np.linalg.norm(p), float(np.linalg.norm(p))


def values_at(pose: gtsam.Pose3, landmarks) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(X(0), pose)
    for j, p in enumerate(landmarks, start=1):
        v.insert(L(j), np.asarray(p, dtype=float))
    return v


def components(weights, n=3, seed=0) -> MixtureComponents:
    bearing, rng_ = measurement(np.random.default_rng(seed))
    return MixtureComponents(X(0), [L(j) for j in range(1, n + 1)], bearing, rng_, NOISE, weights[:n])


def perturbed(values: gtsam.Values, key_index: int, dim: int, h: float) -> gtsam.Values:
    """values with one tangent coordinate of one variable moved by h (gtsam's retract)."""
    pose = values.atPose3(X(0))
    lms = [values.atPoint3(L(j)) for j in range(1, len(LANDMARKS) + 1) if values.exists(L(j))]
    if key_index == 0:
        d = np.zeros(6)
        d[dim] = h
        pose = pose.retract(d)
    else:
        lms[key_index - 1] = lms[key_index - 1] + h * np.eye(3)[dim]
    return values_at(pose, lms)


def numeric_jacobian(fun, values: gtsam.Values, n_landmarks: int, h: float = 1e-6) -> np.ndarray:
    cols = []
    for key_index, dims in [(0, 6)] + [(j, 3) for j in range(1, n_landmarks + 1)]:
        for d in range(dims):
            cols.append((fun(perturbed(values, key_index, d, h)) - fun(perturbed(values, key_index, d, -h))) / (2 * h))
    return np.stack(cols, axis=-1)


def close(A: np.ndarray, B: np.ndarray) -> bool:
    return float(np.linalg.norm(A - B)) <= RTOL * float(np.linalg.norm(B))


def test_native_component_jacobian_is_within_tolerance_of_finite_differences():
    comps = components([1.0, 1.0, 1.0])
    values = values_at(POSE, LANDMARKS)
    for j, c in enumerate(comps.components):
        A, _ = c.linearize(values).jacobian()
        num = numeric_jacobian(lambda v: c.whitenedError(v), values, 3)
        cols = list(range(6)) + list(range(6 + 3 * j, 9 + 3 * j))
        assert close(A, num[:, cols])


def test_max_mixture_error_is_min_of_component_costs_and_jacobian_matches_finite_differences():
    comps = components([0.5, 0.3, 0.2])
    factor = max_mixture_factor(comps)
    values = values_at(POSE, LANDMARKS)
    costs = comps.costs_at(values)
    assert factor.error(values) == pytest.approx(costs.min(), rel=1e-12)
    A, b = factor.linearize(values).jacobian()
    e = factor.unwhitenedError(values)
    assert np.allclose(-b, e)
    num = numeric_jacobian(lambda v: factor.unwhitenedError(v), values, 3)
    assert close(A, num)
    # only the argmin component (landmark 1) has a non-zero Jacobian block
    assert np.count_nonzero(A[:, 9:]) == 0 and np.count_nonzero(A[:, 6:9]) > 0
    # gradient of the scalar error (a min, smooth away from switching points) is J^T e
    grad = numeric_jacobian(lambda v: np.array(factor.error(v)), values, 3)
    assert close(A.T @ e, grad)


def test_max_mixture_switches_to_the_component_that_fits():
    comps = components([0.5, 0.3, 0.2])
    factor = max_mixture_factor(comps)
    moved = values_at(POSE, [LANDMARKS[0] + np.array([0.5, 0.0, 0.0]), LANDMARKS[0], LANDMARKS[2]])
    costs = comps.costs_at(moved)
    assert int(np.argmin(costs)) == 1
    A, _ = factor.linearize(moved).jacobian()
    assert np.count_nonzero(A[:, 6:9]) == 0 and np.count_nonzero(A[:, 9:12]) > 0


def test_em_error_is_responsibility_weighted_cost_and_jacobian_matches_finite_differences():
    comps = components([0.4, 0.35, 0.25])
    factor = em_factor(comps)
    values = values_at(POSE, LANDMARKS)
    costs = comps.costs_at(values)
    r = softmin_weights(costs)
    assert r.sum() == pytest.approx(1.0) and np.all(r > 0)
    assert factor.error(values) == pytest.approx(float(r @ costs), rel=1e-12)
    A, b = factor.linearize(values).jacobian()
    assert A.shape == (3 * 3 + 1, 6 + 3 * 3)

    # the M-step linearisation holds the responsibilities fixed: compare with the frozen-r residual
    def frozen(v: gtsam.Values) -> np.ndarray:
        rows = [np.sqrt(ri) * c.whitenedError(v) for ri, c in zip(r, comps.components)]
        return np.concatenate([*rows, [np.sqrt(2 * float(r @ comps.neg_log_weights))]])

    assert np.allclose(-b, frozen(values))
    num = numeric_jacobian(frozen, values, 3)
    assert close(A, num)
    # block structure: component i's rows are sqrt(r_i) times its own native Jacobian, nothing else
    for i, c in enumerate(comps.components):
        Ai, _ = c.linearize(values).jacobian()
        rows = slice(3 * i, 3 * i + 3)
        assert np.allclose(A[rows, :6], np.sqrt(r[i]) * Ai[:, :6])
        assert np.allclose(A[rows, 6 + 3 * i : 9 + 3 * i], np.sqrt(r[i]) * Ai[:, 6:])
        others = [k for k in range(3) if k != i]
        assert all(np.count_nonzero(A[rows, 6 + 3 * k : 9 + 3 * k]) == 0 for k in others)

    # and J^T e is the gradient of the mixture's negative log-likelihood -log sum_i w_i exp(-|e_i|^2 / 2)
    w = np.exp(-comps.neg_log_weights)

    def nll(v: gtsam.Values) -> np.ndarray:
        sq = np.array([0.5 * np.sum(c.whitenedError(v) ** 2) for c in comps.components])
        return np.array(-np.log(np.sum(w * np.exp(-sq))))

    grad = numeric_jacobian(nll, values, 3)
    assert close(A.T @ (-b), grad)


def test_em_recomputes_responsibilities_at_each_linearisation():
    comps = components([0.5, 0.5], n=2)
    factor = em_factor(comps)
    near_first = values_at(POSE, [LANDMARKS[0], LANDMARKS[0] + np.array([0.3, 0.0, 0.0])])
    near_second = values_at(POSE, [LANDMARKS[0] + np.array([0.3, 0.0, 0.0]), LANDMARKS[0]])
    A1, _ = factor.linearize(near_first).jacobian()
    A2, _ = factor.linearize(near_second).jacobian()
    # the landmark that fits gets (almost) all the weight, whichever it is
    assert np.abs(A1[0:3, 6:9]).sum() > 100 * np.abs(A1[3:6, 9:12]).sum()
    assert np.abs(A2[3:6, 9:12]).sum() > 100 * np.abs(A2[0:3, 6:9]).sum()


@pytest.mark.parametrize("make", [max_mixture_factor, em_factor])
def test_one_component_mixture_is_the_plain_bearing_range_factor(make):
    comps = components([1.0], n=1)
    values = values_at(POSE, LANDMARKS[:1])
    plain = bearing_range_factor(X(0), L(1), comps.components[0].measured().bearing().point3(),
                                 comps.components[0].measured().range(), NOISE)
    A, b = make(comps).linearize(values).jacobian()
    Ap, bp = plain.linearize(values).jacobian()
    assert np.allclose(A[:3], Ap) and np.allclose(b[:3], bp)
    assert np.allclose(A[3], 0.0) and b[3] == pytest.approx(0.0)
    assert make(comps).error(values) == pytest.approx(plain.error(values))


def test_mixture_rejects_bad_weights():
    with pytest.raises(ValueError):
        components([0.5, 0.0, 0.5])
    with pytest.raises(ValueError):
        MixtureComponents(X(0), [L(1)], np.array([0, 0, 1.0]), 2.0, NOISE, [0.5, 0.5])
