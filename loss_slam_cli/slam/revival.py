"""Dormant landmarks: an object seen once per pass is re-detected after its confirmation window has passed.

A robot that goes round a room sees some objects in one keyframe per lap (a narrow gap, a corner, an object
at the edge of the view): each sighting makes a tentative landmark that is never re-observed within
`confirm_window` and is discarded (landmark_map.py), so the object never reaches the map. A discarded
landmark therefore stays dormant for `revive_window` seconds (its factors are out of iSAM2 and no detection
is gated against it: it pulls nothing), and each landmark a keyframe makes is tested, after that keyframe's
iSAM2 update, against the dormant landmarks within the search radius:
1. latent gate: cos(latent_new, latent_dormant) > alpha, or > alpha_unambiguous where that is set and lower
   (the place must be free of live landmarks anyway, below: the lone-match rule's case); skipped with
   geometric_only;
2. position gate: with d = p_new - p_dormant and S = Sigma_new + Sigma_dormant (the new landmark's marginal
   now, the dormant one's when it was discarded; their correlation through the trajectory is unknown and
   left out, which can only widen S), D^2 = d^T S^-1 d < chi2.ppf(beta, 3).
Every dormant landmark that passes both is the same object: it is folded into the new landmark, whose
detection re-observed it (its detections' factors are re-added on the new landmark, latent sums and counts
add, and it is confirmed once they hold `confirm_observations` detections). Unless the new landmark is where
the map already holds a landmark (tentative or confirmed; the same chi-square test on their joint marginal
passes): there it is more likely another look of that landmark that the latent gate turned away (classic's
latents of one object vary with the viewpoint) than an object seen once per pass, and reviving would confirm
a duplicate; it confirms only the usual way.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Iterable

import numpy as np

from loss_slam_cli.slam.association import GateParams
from loss_slam_cli.slam.chi_square import chi2_quantile
from loss_slam_cli.slam.graph import IncrementalGraph, landmark_key
from loss_slam_cli.slam.landmark_map import LandmarkMap
from loss_slam_cli.slam.merging import pair_d2


@dataclass(frozen=True)
class RevivalParams:
    window: float = 0.0  # s after a landmark was discarded during which it can be revived; 0 = never
    beta: float = 0.99  # chi-square (3 dof) probability of the position gate
    radius: float = 1.5  # m, pre-filter (the search radius)

    @cached_property
    def d2_max(self) -> float:
        return chi2_quantile(self.beta, 3)


@dataclass(frozen=True)
class Revival:
    new: int
    dormant: int
    d2: float
    cosine: float


def revivals(graph: IncrementalGraph, lmap: LandmarkMap, new: Iterable[int], gates: GateParams, params: RevivalParams) -> list[Revival]:
    """(new landmark, dormant landmark) pairs passing both gates; each dormant one at most once, to the new
    landmark it fits best (smallest D^2, ties by ids: deterministic)."""
    threshold = gates.alpha if gates.alpha_unambiguous is None else min(gates.alpha, gates.alpha_unambiguous)
    found = []
    for j in sorted(new):
        p = graph.point(j)
        ids = lmap.dormant.query(p, params.radius)
        cos = lmap.latents(ids) @ lmap.latent(j) if ids else np.zeros(0)
        keep = np.ones(len(ids), dtype=bool) if gates.geometric_only else cos > threshold
        near = [(k, float(c)) for k, c, ok in zip(ids, cos, keep) if ok]
        if not near or _on_the_map(graph, lmap, j, p, params):
            continue
        P = graph.marginal_covariance(landmark_key(j))
        for k, c in near:
            d = p - lmap.dormant.position(k)
            d2 = float(d @ np.linalg.solve(P + lmap.dormant_covariance[k], d))
            if d2 < params.d2_max:
                found.append(Revival(j, k, d2, c))
    best: dict[int, Revival] = {}
    for r in sorted(found, key=lambda r: (r.d2, r.new, r.dormant)):
        best.setdefault(r.dormant, r)
    return sorted(best.values(), key=lambda r: (r.new, r.dormant))


def _on_the_map(graph: IncrementalGraph, lmap: LandmarkMap, j: int, p: np.ndarray, params: RevivalParams) -> bool:
    """Whether landmark j passes the position gate (joint marginal) with a live landmark near it made before it."""
    near = [k for k in lmap.grid.query(p, params.radius) if k < j and lmap.records[k].live]
    if not near:
        return False
    marginal = graph.joint_marginal([landmark_key(j), *(landmark_key(k) for k in near)])
    return any(pair_d2(graph, marginal, j, k) < params.d2_max for k in near)
