"""Duplicate landmarks: pairs that are one object by both position and appearance.

Two confirmed landmarks a, b are one object when (a tentative one has too little evidence to be tested:
it is confirmed or discarded first)
0. they were seen side by side (by two detections of one keyframe) in at most `max_co_observed` of the
   keyframes of the one seen less: the association model has one detection per object per frame (exclusive
   assignment), so two landmarks seen side by side every time are two objects; a real front end
   sometimes cuts one object in two, so an occasional joint sighting does not rule a merge out;
1. they are within `radius` (the association's search radius) of each other (spatial index; a pre-filter),
2. their latents pass the latent gate: cosine(latent_a, latent_b) > alpha (skipped with geometric_only),
3. their positions agree within a chi-square gate on the joint marginal: with d = p_a - p_b and
   S = Sigma_aa + Sigma_bb - Sigma_ab - Sigma_ba (the covariance of d from one iSAM2 joint query),
   D^2 = d^T S^-1 d < chi2.ppf(beta, 3).
Parts of one object (off by default: `part_extent` 0): two landmarks within `part_extent` of each other,
never seen side by side, that pass test 2 need not pass test 3. A detection is the centroid of the object's
visible surface, which moves with the viewpoint by up to the object's radius: a copy made from another side
fails test 3 (its marginal knows nothing of that bias) though it agrees in latent. Test 2 is waived only for
a coincident pair: within `coincident_extent` of each other, or within `coincident_share` of the smaller one's size (LandmarkMap.size:
the median width of its detections' boxes, so a large object's other look, several cm off, counts and a
small object's neighbour does not), never seen side by side (test 0 with a share of 0) and passing test 3: two
objects cannot stand in one place without ever being seen together, so it is one object whose latent differs
with the view (the classic encoder's latents of one object vary with the viewpoint). Otherwise two close
objects that look different stay two (what the open-set map has over a geometric one), and test 0 still keeps
apart two objects seen side by side, however close.
Landmarks seen from the same poses are strongly correlated, so S is small and the gate is strict for
them; two copies of one object made far apart in time (drift between them) have a large S.
Only pairs with at least one landmark observed since the last check are tested, so the cost of a check
follows what the last keyframes saw, not the size of the map; the back end checks once more when it finishes
(the keyframes after the last periodic check).
Waiving the position gate (the part rule) merged neighbours of a close pair and pulled the trajectory on the
dev worlds (a merge of two landmarks that disagree by D^2 20-50 forces a biased constraint, often a loop
closure), hence its default 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Iterable

import gtsam
import numpy as np

from loss_slam_cli.slam.chi_square import chi2_quantile
from loss_slam_cli.slam.graph import IncrementalGraph, landmark_key
from loss_slam_cli.slam.landmark_map import CONFIRMED, LandmarkMap


@dataclass(frozen=True)
class MergeParams:
    enabled: bool = True
    beta: float = 0.99  # chi-square (3 dof) probability of the position gate
    radius: float = 1.5  # m, pre-filter (the search radius)
    every: int = 5  # keyframes between checks
    max_co_observed: float = 0.5  # share of keyframes with both landmarks seen, above which they are two objects
    part_extent: float = 0.0  # m: closer pairs never seen side by side passing the latent test skip the position test
    coincident_extent: float = 0.05  # m: closer landmarks never seen side by side need not pass the latent test
    coincident_share: float = 0.0  # ... nor closer than this share of the smaller one's size (LandmarkMap.size)
    focal_length: float = 0.0  # px: turns a detection's box width into metres (0: sizes unknown)

    def coincident(self, lmap: LandmarkMap, a: int, b: int) -> float:
        """The distance (m) within which a and b, never seen side by side, are one place."""
        return max(self.coincident_extent, self.coincident_share * min(lmap.size(a), lmap.size(b)))

    @cached_property
    def d2_max(self) -> float:
        return chi2_quantile(self.beta, 3)


@dataclass
class MergeCounts:
    """Landmark pairs each test saw and rejected."""

    pairs: int = 0
    rejected_co_observed: int = 0
    rejected_latent: int = 0
    rejected_position: int = 0
    merged: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class MergeCandidate:
    d2: float
    a: int  # a < b
    b: int
    cosine: float


def merge_candidates(
    graph: IncrementalGraph, lmap: LandmarkMap, touched: Iterable[int], alpha: float, geometric_only: bool,
    params: MergeParams, counts: MergeCounts,
) -> list[MergeCandidate]:
    """Pairs passing all three tests, smallest D^2 first (ties by ids: deterministic)."""
    pairs = set()
    confirmed = [a for a in sorted(touched) if lmap.records[a].status == CONFIRMED]
    for a in confirmed:
        p = graph.point(a)
        lmap.grid.set(a, p)
        near = lmap.grid.query(p, params.radius)
        pairs.update((min(a, b), max(a, b)) for b in near if b != a and lmap.records[b].status == CONFIRMED)
    counts.pairs += len(pairs)
    kept = []
    for a, b in sorted(pairs):
        ka, kb = lmap.records[a].keyframes, lmap.records[b].keyframes
        shared = len(ka & kb)
        if shared > params.max_co_observed * min(len(ka), len(kb)):
            counts.rejected_co_observed += 1
            continue
        cos = float(lmap.latent(a) @ lmap.latent(b))
        distance = float(np.linalg.norm(graph.point(a) - graph.point(b)))
        latent_ok = geometric_only or cos > alpha
        coincident = shared == 0 and distance <= params.coincident(lmap, a, b)
        if latent_ok or coincident:
            kept.append((a, b, cos, latent_ok and shared == 0 and distance <= params.part_extent))
        else:
            counts.rejected_latent += 1
    if not kept:
        return []
    ids = sorted({j for a, b, *_ in kept for j in (a, b)})
    marginal = graph.joint_marginal([landmark_key(j) for j in ids])
    out = []
    for a, b, cos, part in kept:
        d2 = pair_d2(graph, marginal, a, b)
        if d2 < params.d2_max or part:
            out.append(MergeCandidate(d2, a, b, cos))
        else:
            counts.rejected_position += 1
    return sorted(out, key=lambda c: (c.d2, c.a, c.b))


def pair_d2(graph: IncrementalGraph, marginal: gtsam.JointMarginal, a: int, b: int) -> float:
    """D^2 of p_a - p_b under its covariance S = Sigma_aa + Sigma_bb - Sigma_ab - Sigma_ba, from a joint
    marginal that holds both landmarks."""
    ka, kb = landmark_key(a), landmark_key(b)
    S = marginal.at(ka, ka) + marginal.at(kb, kb) - marginal.at(ka, kb) - marginal.at(kb, ka)
    d = graph.point(a) - graph.point(b)
    return float(d @ np.linalg.solve(S, d))


def survivor(lmap: LandmarkMap, a: int, b: int) -> tuple[int, int]:
    """(keep, gone): the one with more detections, else the older one."""
    rank_a = (lmap.records[a].assigned, -a)
    rank_b = (lmap.records[b].assigned, -b)
    return (a, b) if rank_a >= rank_b else (b, a)
