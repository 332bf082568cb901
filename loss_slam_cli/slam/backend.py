"""The incremental back end: one keyframe in, that keyframe's estimate and association decisions out.

    backend = Backend(params, latent_dim=384)
    for stamp, T_odom_cam, detections in my_keyframes():      # e.g. from a ROS node, at ~5 Hz
        estimate = backend.add_keyframe(stamp, T_odom_cam, detections)
        publish(estimate.pose, estimate.decisions)
    result = backend.finish()                                  # trajectory, landmarks, observations

Per keyframe:
1. X(i) with a prior (first keyframe) or a between-factor from the previous keyframe's odometry pose,
   initialised at the last estimate composed with the odometry step (the predicted pose). The step's
   noise is the per-keyframe odometry covariance (diagonal from the sigmas, or the source's full 6x6)
   times steps, steps = the gap in nominal keyframe periods;
2. gate every detection against the map (association.py) from the predicted pose and the joint marginal
   of the last pose and the candidates, propagated through the odometry step;
3. no hypothesis -> a new landmark L(j) at the detection's world point and a plain bearing-range factor;
   one hypothesis, or the ML back end -> a plain factor to the best one; several hypotheses with MM or EM
   -> one max-mixture or EM factor over them (factors.py);
4. one iSAM2 update with this keyframe's new factors and values only, then the new pose estimate;
5. lifecycle (landmark_map.py): before the gates, tentative landmarks that were not re-observed within
   their window are discarded; every `merge.every` keyframes, after the update, and once more in finish(),
   duplicate pairs (merging.py) are merged into one landmark. Both change factors already in iSAM2: each
   observation's factor is removed (`removeFactorIndices`) and re-added on the surviving landmarks (a mixture loses the
   discarded component, or has the merged one's weight added to the survivor's), all in the next update.
   A discarded landmark stays dormant for `revival.window` s: after the update, a landmark this keyframe
   made that matches a dormant one (slam/revival.py; its latent threshold is alpha, or alpha_unambiguous
   where that is set) gets the dormant one's detections back (their factors are re-added on it in the next
   update) and is confirmed once it holds enough of them.
The detection's latent is folded into its best landmark's running mean. `finish()` re-assigns mixture
observations to their best component at the final estimate (for the map's bookkeeping and DA quality);
its landmarks are the confirmed ones (the map); the others are counted in `SlamResult.lifecycle`.
Every decision is also kept by an AssociationLog (association_log.py): `SlamResult.associations`.

The back end knows nothing of files, datasets or progress: `pipeline/` runs it over a recording.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import gtsam
import numpy as np

from loss_slam_cli.detections import Detection
from loss_slam_cli.errors import UsageError
from loss_slam_cli.slam.association import Candidate, GateCounts, GateParams, exclusive_assignment, gate_frame
from loss_slam_cli.slam.association_log import AssociationLog, AssociationRecord
from loss_slam_cli.slam.factors import MixtureComponents, bearing_range_factor, em_factor, max_mixture_factor
from loss_slam_cli.slam.graph import IncrementalGraph, landmark_key, pose_key
from loss_slam_cli.slam.landmark_map import CONFIRMED, DISCARDED, MERGED, TENTATIVE, LandmarkMap, detection_width
from loss_slam_cli.slam.merging import MergeCounts, MergeParams, merge_candidates, survivor
from loss_slam_cli.slam.noise_model import (
    MeasurementNoise, checked_odometry_covariance, odometry_covariance_model, odometry_model, prior_model,
)
from loss_slam_cli.slam.revival import RevivalParams, revivals
from loss_slam_cli.trajectory import Trajectory

BACKENDS = ("ml", "mm", "em")
STAGES = ("odometry", "lifecycle", "association", "isam2_update", "map_refresh", "merge")


@dataclass(frozen=True)
class SlamParams:
    backend: str
    gates: GateParams
    noise: MeasurementNoise
    prior_sigma: float = 1e-4
    relinearize_threshold: float = 0.01
    relinearize_skip: int = 1
    grid_refresh_every: int = 20
    confirm_observations: int = 1  # detections (the first included) that make a landmark confirmed; 1 = at once
    confirm_window: float = 0.0  # s after the first detection
    merge: MergeParams = MergeParams(enabled=False)  # radius: set to the search radius by the caller
    revival: RevivalParams = RevivalParams()  # window 0: a discarded landmark is gone for good

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise UsageError(f"--backend ([slam] backend) {self.backend!r}: choose one of {', '.join(BACKENDS)}")
        if not 0.0 < self.gates.beta < 1.0:
            raise UsageError(f"--beta ([slam] beta) must be in (0, 1), got {self.gates.beta}")
        if not -1.0 <= self.gates.alpha < 1.0:
            raise UsageError(f"--alpha ([slam] alpha) must be in [-1, 1), got {self.gates.alpha}")
        if not self.gates.search_radius > 0:
            raise UsageError(f"--search-radius ([slam] search_radius) must be positive, got {self.gates.search_radius}")
        if self.confirm_observations < 1 or not self.confirm_window >= 0:
            raise UsageError("[slam] confirm_observations must be >= 1 and confirm_window >= 0 s, "
                             f"got {self.confirm_observations} and {self.confirm_window}")
        m = self.merge
        if (not 0.0 < m.beta < 1.0 or m.every < 1 or not 0.0 <= m.max_co_observed <= 1.0 or not m.part_extent >= 0
                or not m.coincident_extent >= 0 or not m.coincident_share >= 0):
            raise UsageError("[slam] merge_beta must be in (0, 1), merge_every >= 1, merge_max_co_observed in [0, 1], "
                             "merge_part_extent, merge_coincident_extent >= 0 m and merge_coincident_share >= 0, "
                             f"got {m.beta}, {m.every}, {m.max_co_observed}, {m.part_extent}, {m.coincident_extent}, "
                             f"{m.coincident_share}")
        if not self.revival.window >= 0:
            raise UsageError(f"[slam] revive_window must be >= 0 s, got {self.revival.window}")


@dataclass(frozen=True)
class OdometryNoise:
    """Odometry noise of one nominal keyframe step; a gap of n periods gets n times its covariance.

    Diagonal from the two sigmas, unless `covariance` (6x6, gtsam's Pose3 tangent order rx, ry, rz, tx, ty,
    tz) states the cross-axis terms a source knows of (the built-in VO's, docs/odometry.md). The covariance is
    checked once, here (a bad one is a one-line error naming `source`); each gap's model is made once."""

    sigma_rotation: float  # rad
    sigma_translation: float  # m
    keyframe_period: float = 0.2  # s, the nominal time between keyframes (5 Hz)
    covariance: np.ndarray | None = None
    source: str = "the odometry"  # how errors name where the covariance came from
    _models: dict[int, tuple[gtsam.noiseModel.Base, np.ndarray]] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.covariance is not None:
            object.__setattr__(self, "covariance", checked_odometry_covariance(self.covariance, self.source))

    def step_model(self, dt: float) -> tuple[gtsam.noiseModel.Base, np.ndarray]:
        """The noise model of a step of dt seconds and its 6x6 covariance."""
        steps = max(1, round(dt / self.keyframe_period)) if self.keyframe_period > 0 else 1
        if steps not in self._models:
            self._models[steps] = self._model(steps)
        return self._models[steps]

    def _model(self, steps: int) -> tuple[gtsam.noiseModel.Base, np.ndarray]:
        if self.covariance is not None:
            covariance = self.covariance * steps
            return odometry_covariance_model(covariance), covariance
        sigmas = np.repeat([self.sigma_rotation, self.sigma_translation], 3) * math.sqrt(steps)
        return odometry_model(sigmas[0], sigmas[3]), np.diag(sigmas**2)


@dataclass
class Observation:
    """One detection and where it went."""

    keyframe: int  # pose index
    frame_index: int  # the detections file's frame_index
    detection: int  # index within the frame
    gt_object_id: int | None
    landmark: int  # assigned landmark (final)
    kind: str  # new | single | mixture
    hypotheses: list[int] = field(default_factory=list)  # landmark ids of the mixture components
    components: MixtureComponents | None = None


@dataclass(frozen=True)
class KeyframeEstimate:
    """What `add_keyframe` returns: this keyframe's pose after the iSAM2 update and its decisions."""

    keyframe: int  # pose index
    pose: np.ndarray  # 4x4 T_world_cam
    decisions: list[Observation]  # one per detection, in order (mixture landmarks: the best so far)
    landmarks: int  # map size after this keyframe


@dataclass
class LandmarkEstimate:
    id: int
    position: np.ndarray
    covariance: np.ndarray
    latent: np.ndarray
    observations: int
    frames: list[int]  # keyframe (pose) indices that observed it, by the final assignment
    created_at: int  # keyframe index


@dataclass
class SlamResult:
    backend: str
    trajectory: Trajectory  # keyframes, estimated
    odometry: Trajectory  # keyframes, the odometry used
    keyframe_frame_indices: list[int]  # the detections file's frame_index of each keyframe
    landmarks: list[LandmarkEstimate]  # the map: confirmed landmarks only
    observations: list[Observation]  # every detection; `landmark` may name a discarded or tentative one
    gate_counts: GateCounts
    stage_seconds: dict[str, float]
    keyframe_seconds: np.ndarray  # wall time of each keyframe
    keyframe_cpu_seconds: np.ndarray  # CPU time of this process for each keyframe (robust on a busy machine)
    n_factors: int
    lifecycle: dict[str, int] = field(default_factory=dict)  # created, confirmed, tentative_at_end, discarded, merged
    merges: list[dict[str, float | int | None]] = field(default_factory=list)  # keyframe, kept, merged, d2, cosine, gt ids
    revivals: list[dict[str, float | int | None]] = field(default_factory=list)  # keyframe, revived, into, d2, cosine, gt ids
    merge_counts: dict[str, int] = field(default_factory=dict)  # pairs tested and rejected by each test
    landmark_status: list[str] = field(default_factory=list)  # per landmark id: confirmed | tentative | discarded | merged
    skipped_keyframes: list[int] = field(default_factory=list)  # set by the caller: frames it did not add
    associations: list[AssociationRecord] = field(default_factory=list)  # one per observation, final landmark ids

    @property
    def map_ids(self) -> set[int]:
        return {lm.id for lm in self.landmarks}

    def association_counts(self) -> dict[str, int]:
        kinds = [o.kind for o in self.observations]
        return {
            "detections": len(kinds),
            "new_landmark": kinds.count("new"),
            "single_hypothesis": kinds.count("single"),
            "mixture": kinds.count("mixture"),
            **self.gate_counts.as_dict(),
        }


class Backend:
    """iSAM2 over keyframes with unknown data association (ML | MM | EM); see the module docstring."""

    def __init__(self, params: SlamParams, latent_dim: int, odometry_noise: OdometryNoise):
        self.params = params
        self.odometry_noise = odometry_noise
        self._map = LandmarkMap(latent_dim, params.gates.search_radius, params.confirm_observations, params.confirm_window,
                                params.revival.window)
        self._graph = IncrementalGraph(params.relinearize_threshold, params.relinearize_skip, self._describe)
        self._counts = GateCounts()
        self._observations: list[Observation] = []
        self._measurements: list[tuple[np.ndarray, float]] = []  # bearing, range of each observation
        self._obs_of: dict[int, list[int]] = {}  # landmark -> observations whose factor involves it
        self._touched: set[int] = set()  # landmarks observed since the last merge check
        self._merges: list[dict[str, float | int | None]] = []
        self._revivals: list[dict[str, float | int | None]] = []
        self._dormant_obs: dict[int, list[int]] = {}  # dormant landmark -> observations that lost their factor with it
        self._merge_counts = MergeCounts()
        self._stamps: list[float] = []
        self._frame_indices: list[int] = []
        self._odometry: list[np.ndarray] = []
        self._stage = dict.fromkeys(STAGES, 0.0)
        self._wall: list[float] = []
        self._cpu: list[float] = []
        self._pose: gtsam.Pose3 | None = None  # estimate of the last keyframe
        self._prior = prior_model(params.prior_sigma)
        self._mixture = {"mm": max_mixture_factor, "em": em_factor}.get(params.backend)
        self._log = AssociationLog(params.backend if self._mixture is not None else None)

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def landmark_count(self) -> int:
        """Landmarks on the map now (tentative and confirmed)."""
        return len(self._map.grid)

    def _describe(self, kind: str, index: int) -> str:
        if kind == "x" and index < len(self._stamps):
            return f"pose {index} (keyframe t={self._stamps[index]:.3f})"
        if kind == "l" and index < len(self._map):
            rec = self._map.records[index]
            return f"landmark {index} (first seen at keyframe {rec.first_seen}, t={self._stamps[rec.first_seen]:.3f})"
        return f"{'pose' if kind == 'x' else 'landmark'} {index}"

    def add_keyframe(
        self, stamp: float, odometry_pose: np.ndarray, detections: Sequence[Detection], frame_index: int | None = None
    ) -> KeyframeEstimate:
        """Add one keyframe: its stamp (s), its odometry pose T_odom_cam (4x4; only steps between keyframes
        are used), its detections; `frame_index` labels it in outputs (default: the keyframe's number)."""
        if self._stamps and not stamp > self._stamps[-1]:
            raise UsageError(f"keyframe stamps must increase: {stamp!r} after {self._stamps[-1]!r}")
        t_start, c_start = time.perf_counter(), time.process_time()
        i = len(self._stamps)
        T = np.asarray(odometry_pose, dtype=float)
        xk = pose_key(i)
        delta = covariance = None
        if i == 0:
            pose = gtsam.Pose3(T)
            self._graph.add_factor(gtsam.PriorFactorPose3(xk, pose, self._prior))
        else:
            delta = gtsam.Pose3(np.linalg.solve(self._odometry[-1], T))
            model, covariance = self.odometry_noise.step_model(stamp - self._stamps[-1])
            self._graph.add_factor(gtsam.BetweenFactorPose3(pose_key(i - 1), xk, delta, model))
            pose = self._pose.compose(delta)  # type: ignore[union-attr]
        self._graph.add_value(xk, pose)
        self._stamps.append(float(stamp))
        self._frame_indices.append(i if frame_index is None else int(frame_index))
        self._odometry.append(T)
        t_life = time.perf_counter()
        self._stage["odometry"] += t_life - t_start
        for j in self._map.expired(float(stamp)):
            self._discard(j, i)
        for j in self._map.forget_dormant(float(stamp)):
            del self._dormant_obs[j]
        t_odo = time.perf_counter()
        self._stage["lifecycle"] += t_odo - t_life

        n_before = len(self._map)
        decisions = self._associate(i, pose, delta, covariance, list(detections))
        t_assoc = time.perf_counter()
        self._stage["association"] += t_assoc - t_odo
        self._graph.update()
        self._pose = self._graph.pose(i)
        t_upd = time.perf_counter()
        self._stage["isam2_update"] += t_upd - t_assoc
        if len(self._map.dormant) and len(self._map) > n_before:
            self._revive(i, range(n_before, len(self._map)))
            self._stage["lifecycle"] += time.perf_counter() - t_upd
            t_upd = time.perf_counter()
        every = self.params.grid_refresh_every
        if every > 0 and (i + 1) % every == 0:
            for j in self._map.live_ids():
                self._map.grid.set(j, self._graph.point(j))
        t_ref = time.perf_counter()
        self._stage["map_refresh"] += t_ref - t_upd
        if self.params.merge.enabled and (i + 1) % self.params.merge.every == 0:
            self._merge_duplicates(i)
        t_end = time.perf_counter()
        self._stage["merge"] += t_end - t_ref
        self._wall.append(t_end - t_start)
        self._cpu.append(time.process_time() - c_start)
        return KeyframeEstimate(i, self._pose.matrix(), decisions, self.landmark_count)

    def _associate(
        self, i: int, pose: gtsam.Pose3, delta: gtsam.Pose3 | None, covariance: np.ndarray | None, dets: list[Detection]
    ) -> list[Observation]:
        if not dets:
            return []
        params, graph, lmap = self.params, self._graph, self._map
        trace: list[list[Candidate]] = []
        if i > 0 and len(lmap.grid):
            hyps = gate_frame(graph, i - 1, delta, covariance, pose, dets, lmap, params.gates, params.noise, self._counts, trace)
        else:
            hyps = [[] for _ in dets]
        primary, remaining = exclusive_assignment(hyps, self._counts)
        decisions = []
        for d, det in enumerate(dets):
            best, hyp = primary[d], remaining[d]
            width = detection_width(det.bbox, det.point[2], params.merge.focal_length)
            if best is None:
                position = np.asarray(pose.transformFrom(np.asarray(det.point, dtype=float)))
                best = lmap.create(det.latent, position, i, self._stamps[i], width)
                graph.add_value(landmark_key(best), position)
                obs = self._observe(i, d, det, best, "new", {best: 1.0})
            else:
                lmap.observe(best, det.latent, i, self._stamps[i], width)
                if self._mixture is None or len(hyp) == 1:
                    obs = self._observe(i, d, det, best, "single", {best: 1.0})
                else:
                    obs = self._observe(i, d, det, best, "mixture", {h.landmark: h.weight for h in hyp})
            self._log.decided(obs, trace[d] if trace else [], hyp)
            self._touched.add(best)
            decisions.append(obs)
        return decisions

    def _observe(self, i: int, d: int, det: Detection, best: int, kind: str, weights: dict[int, float]) -> Observation:
        """Record one detection's decision and add its factor (plain for one landmark, else a mixture)."""
        o = len(self._observations)
        obs = Observation(i, self._frame_indices[i], d, det.gt_object_id, best, kind)
        self._observations.append(obs)
        self._measurements.append((np.asarray(det.bearing, dtype=float), float(det.range)))
        self._add_factor(o, weights)
        return obs

    def _add_factor(self, o: int, weights: dict[int, float]) -> None:
        """The factor of observation `o` over the landmarks in `weights` (prior weights, any scale)."""
        obs, (bearing, rng) = self._observations[o], self._measurements[o]
        xk, noise = pose_key(obs.keyframe), self.params.noise
        if len(weights) == 1:
            (j,) = weights
            self._graph.add_factor(bearing_range_factor(xk, landmark_key(j), bearing, rng, noise), owner=o)
            obs.hypotheses, obs.components = ([j] if obs.kind == "mixture" else []), None
        else:
            ids = list(weights)
            comps = MixtureComponents(xk, [landmark_key(j) for j in ids], bearing, rng, noise, [weights[j] for j in ids])
            self._graph.add_factor(self._mixture(comps), owner=o)  # type: ignore[misc]
            obs.hypotheses, obs.components = ids, comps
        for j in weights:
            self._obs_of.setdefault(j, []).append(o)

    def _rewire(self, o: int, mapping: dict[int, int | None]) -> None:
        """Re-add observation `o`'s factor with landmarks renamed by `mapping` (None: the component goes).
        A renamed component's weight adds to the survivor's; an observation left with no landmark loses its factor."""
        obs = self._observations[o]
        if obs.components is not None:
            old = dict(zip(obs.hypotheses, np.exp(-obs.components.neg_log_weights)))
        else:
            old = {obs.landmark: 1.0}
        for j in old:
            refs = self._obs_of.get(j, [])
            if o in refs:
                refs.remove(o)
        weights: dict[int, float] = {}
        for j, w in old.items():
            target = mapping.get(j, j)
            if target is not None:
                weights[target] = weights.get(target, 0.0) + float(w)
        self._graph.remove_factor(o)
        if not weights:
            return
        if obs.landmark in mapping:
            renamed = mapping[obs.landmark]
            obs.landmark = renamed if renamed is not None else max(weights, key=lambda j: (weights[j], -j))
        self._add_factor(o, weights)

    def _discard(self, j: int, i: int) -> None:
        dormant = self.params.revival.window > 0
        position = self._graph.point(j) if dormant else np.zeros(3)
        covariance = self._graph.marginal_covariance(landmark_key(j)) if dormant else np.zeros((3, 3))
        refs = list(self._obs_of.pop(j, []))
        for o in refs:
            self._rewire(o, {j: None})
        if dormant:  # the observations left without a factor: a revival gives them back
            self._dormant_obs[j] = [o for o in refs if self._observations[o].landmark == j]
        self._map.discard(j, i, self._stamps[i], position, covariance)
        self._touched.discard(j)

    def _revive(self, i: int, new: range) -> None:
        lmap = self._map
        for r in revivals(self._graph, lmap, new, self.params.gates, self.params.revival):
            gt = {r.new: self._majority_object(r.new), r.dormant: self._majority_object(r.dormant, self._dormant_obs[r.dormant])}
            for o in self._dormant_obs.pop(r.dormant):
                self._observations[o].landmark = r.new
                self._add_factor(o, {r.new: 1.0})
            lmap.revive(r.new, r.dormant)
            self._touched.add(r.new)
            self._revivals.append({"keyframe": i, "revived": r.dormant, "into": r.new, "d2": round(r.d2, 6), "cosine": round(r.cosine, 6),
                                   "gt_object_revived": gt[r.dormant], "gt_object_into": gt[r.new]})

    def _merge_duplicates(self, i: int) -> None:
        gates, lmap = self.params.gates, self._map
        touched = [j for j in self._touched if lmap.records[j].live]
        self._touched.clear()
        done: set[int] = set()
        found = merge_candidates(self._graph, lmap, touched, gates.alpha, gates.geometric_only, self.params.merge, self._merge_counts)
        for c in found:
            if c.a in done or c.b in done:
                continue
            self._merge_counts.merged += 1
            keep, gone = survivor(lmap, c.a, c.b)
            gt = {j: self._majority_object(j) for j in (keep, gone)}
            for o in list(self._obs_of.pop(gone, [])):
                self._rewire(o, {gone: keep})
            lmap.merge(keep, gone, i)
            done.update((c.a, c.b))
            self._merges.append({"keyframe": i, "kept": keep, "merged": gone, "d2": round(c.d2, 6), "cosine": round(c.cosine, 6),
                                 "gt_object_kept": gt[keep], "gt_object_merged": gt[gone]})

    def _majority_object(self, j: int, refs: list[int] | None = None) -> int | None:
        """The ground-truth object most of landmark j's detections came from (sim bookkeeping; None without)."""
        refs = self._obs_of.get(j, []) if refs is None else refs
        ids = [self._observations[o].gt_object_id for o in refs if self._observations[o].landmark == j]
        ids = [g for g in ids if g is not None]
        return max(sorted(set(ids)), key=ids.count) if ids else None

    def current_trajectory(self) -> Trajectory:
        """The keyframe poses as estimated now (cheap: no marginals), for snapshots while the run goes on."""
        estimate = self._graph.estimate()
        poses = np.stack([estimate.atPose3(pose_key(i)).matrix() for i in range(len(self._stamps))])
        return Trajectory.from_poses(np.array(self._stamps), poses)

    def finish(self) -> SlamResult:
        """The final estimate of every keyframe and landmark (the back end may be fed further afterwards)."""
        if not self._stamps:
            raise UsageError("no keyframe was added: nothing to optimise")
        t0 = time.perf_counter()
        graph, lmap, observations = self._graph, self._map, self._observations
        if self.params.merge.enabled and self._touched:  # the keyframes since the last check: checked now
            self._merge_duplicates(len(self._stamps) - 1)
        if graph.pending:
            graph.update()  # the last keyframe's merges
        estimate = graph.estimate()
        poses = np.stack([estimate.atPose3(pose_key(i)).matrix() for i in range(len(self._stamps))])
        for obs in observations:
            if obs.components is not None:
                obs.landmark = obs.hypotheses[int(np.argmin(obs.components.costs_at(estimate)))]
        frames_of: dict[int, list[int]] = {}
        n_obs: dict[int, int] = {}
        for obs in observations:
            seen = frames_of.setdefault(obs.landmark, [])
            if not seen or seen[-1] != obs.keyframe:
                seen.append(obs.keyframe)
            n_obs[obs.landmark] = n_obs.get(obs.landmark, 0) + 1
        landmarks = [
            LandmarkEstimate(
                id=rec.id,
                position=np.asarray(estimate.atPoint3(landmark_key(rec.id)), dtype=float),
                covariance=graph.marginal_covariance(landmark_key(rec.id)),
                latent=lmap.latent(rec.id),
                observations=n_obs.get(rec.id, 0),
                frames=frames_of.get(rec.id, []),
                created_at=rec.first_seen,
            )
            for rec in lmap.records
            if rec.status == CONFIRMED
        ]
        statuses = [rec.status for rec in lmap.records]
        lifecycle = {
            "created": len(statuses),
            "confirmed": statuses.count(CONFIRMED),
            "tentative_at_end": statuses.count(TENTATIVE),
            "discarded_unconfirmed": statuses.count(DISCARDED),
            "merged": statuses.count(MERGED),
            "revived": len(self._revivals),
        }
        stage = dict(self._stage, final_estimate=time.perf_counter() - t0)
        stamps = np.array(self._stamps)
        return SlamResult(
            backend=self.params.backend,
            trajectory=Trajectory.from_poses(stamps, poses),
            odometry=Trajectory.from_poses(stamps, np.stack(self._odometry)),
            keyframe_frame_indices=list(self._frame_indices),
            landmarks=landmarks,
            observations=list(observations),
            gate_counts=self._counts,
            stage_seconds=stage,
            keyframe_seconds=np.asarray(self._wall),
            keyframe_cpu_seconds=np.asarray(self._cpu),
            n_factors=graph.n_factors,
            lifecycle=lifecycle,
            merges=list(self._merges),
            revivals=list(self._revivals),
            merge_counts=self._merge_counts.as_dict(),
            landmark_status=statuses,
            associations=self._log.records(lmap.records, self._stamps, estimate),
        )
