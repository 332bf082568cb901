"""Data association gates: which landmarks may have produced a detection, and how likely each is.

For one keyframe (its pose predicted from the last estimate and the odometry step) and each detection:
1. candidates: landmarks within `search_radius` of the detection's predicted world point, from the
   map's spatial index (spatial_index.py: a query reads 27 grid cells, never all landmarks);
2. latent gate: cosine(detection latent, landmark latent) > alpha (skipped with geometric_only);
3. Mahalanobis gate: D^2 = r^T C^-1 r < chi2.ppf(beta, 3), with r the bearing-range residual and
   C = J Sigma J^T + Gamma, Sigma the joint marginal covariance of (pose, landmark) (one iSAM2 joint
   query per keyframe for the previous pose and every surviving candidate, propagated through the
   odometry step), J the measurement Jacobian and Gamma the measurement noise. Computed in whitened
   form: C_w = A Sigma A^T + I, D^2 = e^T C_w^-1 e.
4. a lone match (GateParams.alpha_unambiguous): when no candidate passes both gates, the ones under alpha but
   over alpha_unambiguous go through the Mahalanobis gate; exactly one inside it is accepted (the latent
   breaks ties between landmarks the geometry cannot tell apart, it does not veto the only one that fits).
Hypothesis weights are the measurement likelihoods N(r; 0, C), normalised over the detection's hypotheses.
Within one keyframe a landmark explains at most one detection: landmarks are given greedily to the
detection they fit best (smallest D^2 first) and removed from the other detections' hypotheses.
With a `trace`, gate_frame also says what each gate did to each candidate (for associations.jsonl).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import gtsam
import numpy as np

from loss_slam_cli.detections import Detection
from loss_slam_cli.slam.chi_square import chi2_quantile
from loss_slam_cli.slam.factors import bearing_range_factor
from loss_slam_cli.slam.graph import IncrementalGraph, landmark_key, pose_key
from loss_slam_cli.slam.landmark_map import LandmarkMap
from loss_slam_cli.slam.noise_model import MeasurementNoise


@dataclass
class Hypothesis:
    landmark: int
    d2: float
    log_likelihood: float
    weight: float = 1.0


@dataclass
class Candidate:
    """One landmark within the search radius of a detection, and the gate that stopped it (if any)."""

    landmark: int
    outcome: str  # accepted | latent | mahalanobis (| same_frame, set by the back end after exclusive_assignment)
    cosine: float | None = None  # None with geometric_only
    d2: float | None = None  # None when the latent gate stopped it (and the lone-match rule did not look at it)


@dataclass(frozen=True)
class GateParams:
    alpha: float
    beta: float
    search_radius: float
    geometric_only: bool = False
    # a candidate under alpha but over this cosine is accepted where the geometry is unambiguous: no candidate
    # passes both gates and it is the only one of the radius inside the Mahalanobis gate; None: alpha vetoes
    alpha_unambiguous: float | None = None

    @cached_property
    def d2_max(self) -> float:
        return chi2_quantile(self.beta, 3)


@dataclass
class GateCounts:
    """How many (detection, landmark) pairs each gate saw and rejected."""

    in_radius: int = 0
    rejected_latent: int = 0
    rejected_mahalanobis: int = 0
    accepted: int = 0
    excluded_same_frame: int = 0
    accepted_unambiguous: int = 0  # of rejected_latent: accepted after all by the unambiguous-geometry rule

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


def _normalise_weights(hyps: list[Hypothesis]) -> list[Hypothesis]:
    if hyps:
        ll = np.array([h.log_likelihood for h in hyps])
        w = np.exp(ll - ll.max())
        w /= w.sum()
        for h, wi in zip(hyps, w):
            h.weight = float(wi)
    return sorted(hyps, key=lambda h: (-h.weight, h.landmark))


def predicted_joint_covariance(
    graph: IncrementalGraph, previous: int, delta: gtsam.Pose3, step_covariance: np.ndarray, landmark_ids: Sequence[int]
) -> tuple[np.ndarray, dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Joint marginal of the new pose X(previous + 1) = X(previous) * delta and the landmarks, before it is in iSAM2.

    One iSAM2 joint query for (X(previous), L...), pushed through the odometry step: with gtsam's right
    perturbations, xi_new = Ad(delta^-1) xi_prev + n, so Sigma_new = Ad Sigma_prev Ad^T + Q and
    Sigma_new,L = Ad Sigma_prev,L. This is the joint marginal iSAM2 would report after adding the
    between-factor, without paying for a second update per keyframe.
    Returns Sigma_xx (6x6) and, per landmark, Sigma_xl (6x3) and Sigma_ll (3x3).
    """
    xk = pose_key(previous)
    marginal = graph.joint_marginal([xk, *(landmark_key(j) for j in landmark_ids)])
    Ad = delta.inverse().AdjointMap()
    S_xx = Ad @ marginal.at(xk, xk) @ Ad.T + step_covariance
    S_xl = {j: Ad @ marginal.at(xk, landmark_key(j)) for j in landmark_ids}
    S_ll = {j: marginal.at(landmark_key(j), landmark_key(j)) for j in landmark_ids}
    return S_xx, S_xl, S_ll


def gate_frame(
    graph: IncrementalGraph,
    previous: int,
    delta: gtsam.Pose3,
    step_covariance: np.ndarray,
    pose: gtsam.Pose3,
    detections: Sequence[Detection],
    landmarks: LandmarkMap,
    params: GateParams,
    noise: MeasurementNoise,
    counts: GateCounts,
    trace: list[list[Candidate]] | None = None,
) -> list[list[Hypothesis]]:
    """Hypotheses (best first, weights normalised) for each detection seen from the predicted `pose`.

    `pose` = estimate of X(previous) * delta; `step_covariance` is the odometry step's 6x6 covariance.
    `trace`, when given, receives one list per detection: every candidate in the radius and its outcome.
    """
    candidates: list[list[int]] = []
    vetoed: list[list[int]] = []  # under alpha, over alpha_unambiguous: a fallback where the geometry is unambiguous
    traced: list[dict[int, Candidate]] = []
    floor = None if params.geometric_only else params.alpha_unambiguous
    for det in detections:
        world = np.asarray(pose.transformFrom(np.asarray(det.point, dtype=float)))
        ids = landmarks.grid.query(world, params.search_radius)
        counts.in_radius += len(ids)
        seen = {j: Candidate(j, "accepted") for j in ids}
        low: list[int] = []
        if ids and not params.geometric_only:
            cos = landmarks.latents(ids) @ np.asarray(det.latent, dtype=float)
            keep = cos > params.alpha
            counts.rejected_latent += int(len(ids) - keep.sum())
            for j, c, k in zip(ids, cos, keep):
                seen[j].cosine, seen[j].outcome = float(c), ("accepted" if k else "latent")
            if floor is not None:
                low = [j for j, c, k in zip(ids, cos, keep) if not k and c > floor]
            ids = [j for j, k in zip(ids, keep) if k]
        candidates.append(ids)
        vetoed.append(low)
        traced.append(seen)
    if trace is not None:
        trace.extend(list(seen.values()) for seen in traced)
    union = sorted({j for ids in (*candidates, *vetoed) for j in ids})
    if not union:
        return [[] for _ in detections]
    S_xx, S_xl, S_ll = predicted_joint_covariance(graph, previous, delta, step_covariance, union)
    # the new pose is not in iSAM2 yet: any key works for linearising the measurement at `pose`
    xk = pose_key(previous + 1)
    values = gtsam.Values()
    values.insert(xk, pose)
    for j in union:
        position = graph.point(j)
        landmarks.grid.set(j, position)
        values.insert(landmark_key(j), position)
    d2_max = params.d2_max
    out = []
    for det, ids, low, seen in zip(detections, candidates, vetoed, traced):
        hyps = []
        for j in ids:
            h = _hypothesis(xk, j, det, values, noise, S_xx, S_xl, S_ll)
            seen[j].d2 = h.d2
            if h.d2 >= d2_max:
                seen[j].outcome = "mahalanobis"
                counts.rejected_mahalanobis += 1
                continue
            hyps.append(h)
        if not hyps and low:
            hyps = _unambiguous(xk, det, low, seen, values, noise, S_xx, S_xl, S_ll, d2_max, counts)
        counts.accepted += len(hyps)
        out.append(_normalise_weights(hyps))
    return out


def _hypothesis(xk: int, j: int, det: Detection, values: gtsam.Values, noise: MeasurementNoise,
                S_xx: np.ndarray, S_xl: dict[int, np.ndarray], S_ll: dict[int, np.ndarray]) -> Hypothesis:
    """D^2 and log-likelihood of landmark j for this detection (C = J Sigma J^T + I, whitened)."""
    A, b = bearing_range_factor(xk, landmark_key(j), det.bearing, det.range, noise).linearize(values).jacobian()
    Ax, Al = A[:, :6], A[:, 6:]
    AxS = Ax @ S_xl[j] @ Al.T
    C = Ax @ S_xx @ Ax.T + AxS + AxS.T + Al @ S_ll[j] @ Al.T + np.eye(3)
    d2 = float(b @ np.linalg.solve(C, b))
    _, logdet = np.linalg.slogdet(C)
    return Hypothesis(j, d2, -0.5 * d2 - 0.5 * logdet - 1.5 * math.log(2 * math.pi))


def _unambiguous(xk: int, det: Detection, low: list[int], seen: dict[int, Candidate], values: gtsam.Values,
                 noise: MeasurementNoise, S_xx: np.ndarray, S_xl: dict[int, np.ndarray], S_ll: dict[int, np.ndarray],
                 d2_max: float, counts: GateCounts) -> list[Hypothesis]:
    """The one latent-vetoed candidate inside the Mahalanobis gate, when it is the only one of the radius
    there (every candidate that passed alpha failed the gate; vetoed ones under alpha_unambiguous are not
    looked at, so they cannot make it ambiguous): the latent breaks ties, it does not veto a lone match."""
    inside = []
    for j in low:
        h = _hypothesis(xk, j, det, values, noise, S_xx, S_xl, S_ll)
        seen[j].d2 = h.d2
        if h.d2 < d2_max:
            inside.append(h)
    if len(inside) != 1:
        return []
    seen[inside[0].landmark].outcome = "accepted"
    counts.accepted_unambiguous += 1
    return inside


def exclusive_assignment(hypotheses: list[list[Hypothesis]], counts: GateCounts) -> tuple[list[int | None], list[list[Hypothesis]]]:
    """Give each landmark to at most one detection of the frame (best fit first).

    Returns each detection's primary landmark (None = new landmark) and its hypotheses without the
    landmarks that are another detection's primary (weights renormalised).
    """
    order = sorted(
        (h.d2, d, h.landmark) for d, hyps in enumerate(hypotheses) for h in hyps
    )
    primary: list[int | None] = [None] * len(hypotheses)
    taken: dict[int, int] = {}
    for _, d, j in order:
        if primary[d] is None and j not in taken:
            primary[d] = j
            taken[j] = d
    remaining = []
    for d, hyps in enumerate(hypotheses):
        kept = [h for h in hyps if taken.get(h.landmark, d) == d]
        counts.excluded_same_frame += len(hyps) - len(kept)
        if kept:
            ll = np.array([h.log_likelihood for h in kept])
            w = np.exp(ll - ll.max())
            for h, wi in zip(kept, w / w.sum()):
                h.weight = float(wi)
        remaining.append(kept)
    return primary, remaining

