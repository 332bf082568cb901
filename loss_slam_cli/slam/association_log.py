"""What happened to each detection the back end got: the record behind RUN/associations.jsonl.

The Backend feeds the log one entry per observation, as it decides it: the candidates the gates looked at
(each with the gate that stopped it, or accepted), the landmark chosen then, and the gates' weights of the
hypotheses it kept. `records()` reads the observations' final state after `finish()`:
- landmark ids are the final ones: a landmark merged into another one is named by its survivor (following
  merges in a chain), so every id is one of landmarks.json's unless its status says otherwise
  (`tentative`: never confirmed by the end; `discarded`: its confirmation window passed);
- a mixture observation (MM / EM) lists its components at the final estimate with their weights
  softmax(-c_i), c_i = 0.5 |e_i|^2 - log w_i: for EM these are the E-step responsibilities, for MM the
  normalised component likelihoods, the winner being the argmin component (the one MM linearises).
The log only reads the back end's state: recording changes no estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import gtsam
import numpy as np

from loss_slam_cli.slam.association import Candidate, Hypothesis
from loss_slam_cli.slam.factors import softmin_weights
from loss_slam_cli.slam.landmark_map import LandmarkRecord

NEW, ASSOCIATED = "new_landmark", "associated"


@dataclass
class Component:
    landmark: int  # final id
    status: str  # the landmark's lifecycle state at the end
    prior_weight: float  # the gates' weight w_i (after merges: the merged components' weights added)
    weight: float  # softmax(-c_i) at the final estimate


@dataclass
class CandidateOutcome:
    landmark: int  # final id
    decided_landmark: int  # its id when the gates looked at it
    status: str
    outcome: str  # accepted | latent | mahalanobis | same_frame
    cosine: float | None
    d2: float | None
    gate_weight: float | None  # among the hypotheses kept (accepted ones only)


@dataclass
class AssociationRecord:
    keyframe: int  # pose index
    frame_index: int  # the detections file's frame_index
    timestamp: float  # s
    detection: int  # index among the detections the back end got for this keyframe
    decision: str  # new_landmark | associated
    landmark: int  # final id
    status: str  # confirmed | tentative | discarded (the landmark's state at the end)
    decided_landmark: int  # the landmark chosen when the detection arrived (before merges and re-assignment)
    factor: str  # plain | max_mixture | em
    gt_object_id: int | None
    candidates: list[CandidateOutcome] = field(default_factory=list)  # every landmark in the search radius
    components: list[Component] = field(default_factory=list)  # mixtures only
    winner: int | None = None  # mixtures: the argmin component's landmark


@dataclass
class _Entry:
    observation: Any  # backend.Observation (mutated by the back end until finish)
    decided: int
    candidates: list[Candidate]
    gate_weights: dict[int, float]


def final_id(records: Sequence[LandmarkRecord], j: int) -> int:
    """The landmark that holds j now: j itself, or the survivor of the merges it went into."""
    while records[j].merged_into is not None:
        j = records[j].merged_into  # type: ignore[assignment]
    return j


class AssociationLog:
    def __init__(self, mixture: str | None):
        self.factor = {None: "plain", "mm": "max_mixture", "em": "em"}[mixture]
        self._entries: list[_Entry] = []

    def decided(self, observation: Any, candidates: list[Candidate], kept: list[Hypothesis]) -> None:
        """One observation as just decided: the gates' candidates and the hypotheses left after exclusivity."""
        left = {h.landmark for h in kept}
        for c in candidates:
            if c.outcome == "accepted" and c.landmark not in left:
                c.outcome = "same_frame"  # the landmark went to another detection of the keyframe
        weights = {h.landmark: h.weight for h in kept}
        self._entries.append(_Entry(observation, observation.landmark, candidates, weights))

    def records(self, landmarks: Sequence[LandmarkRecord], stamps: Sequence[float], estimate: gtsam.Values) -> list[AssociationRecord]:
        out = []
        for e in self._entries:
            obs = e.observation
            landmark = final_id(landmarks, obs.landmark)
            record = AssociationRecord(
                obs.keyframe, obs.frame_index, float(stamps[obs.keyframe]), obs.detection, NEW if obs.kind == "new" else ASSOCIATED,
                landmark, landmarks[landmark].status, e.decided, self.factor if obs.kind == "mixture" else "plain",
                obs.gt_object_id, [self._candidate(c, e.gate_weights, landmarks) for c in e.candidates],
            )
            if obs.kind == "mixture":
                record.components, record.winner = self._components(obs, landmarks, estimate)
            out.append(record)
        return out

    @staticmethod
    def _candidate(c: Candidate, weights: dict[int, float], landmarks: Sequence[LandmarkRecord]) -> CandidateOutcome:
        j = final_id(landmarks, c.landmark)
        return CandidateOutcome(j, c.landmark, landmarks[j].status, c.outcome, c.cosine, c.d2, weights.get(c.landmark))

    @staticmethod
    def _components(obs: Any, landmarks: Sequence[LandmarkRecord], estimate: gtsam.Values) -> tuple[list[Component], int]:
        if obs.components is None:  # the lifecycle left one component: a plain factor now
            j = final_id(landmarks, obs.landmark)
            return [Component(j, landmarks[j].status, 1.0, 1.0)], j
        costs = obs.components.costs_at(estimate)
        weights = softmin_weights(costs)
        prior = np.exp(-obs.components.neg_log_weights)
        ids = [final_id(landmarks, j) for j in obs.hypotheses]
        comps = [Component(j, landmarks[j].status, float(p), float(w)) for j, p, w in zip(ids, prior, weights)]
        return comps, ids[int(np.argmin(costs))]
