"""The keyframe loop: odometry -> pose, detections -> association -> landmark factors -> iSAM2.

Per keyframe with odometry (keyframes without any are skipped, see odometry_source.py):
1. X(i) with a prior (first keyframe) or a between-factor from the last kept keyframe, initialised at
   the last estimate composed with the odometry step (the predicted pose);
2. gate every detection against the map (association.py) from the predicted pose and the joint marginal
   of the last pose and the candidates, propagated through the odometry step;
3. no hypothesis -> a new landmark L(j) at the detection's world point and a plain bearing-range factor;
   one hypothesis, or the ML back end -> a plain factor to the best one; several hypotheses with MM or EM
   -> one max-mixture or EM factor over them (factors.py);
4. one iSAM2 update with this keyframe's new factors and values only, then the new pose estimate.
The detection's latent is folded into its best landmark's running mean. At the end, mixture observations
are re-assigned to their best component at the final estimate (for the map's bookkeeping and DA quality).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import gtsam
import numpy as np

from loss_slam_cli.detections import FrameDetections
from loss_slam_cli.errors import UsageError
from loss_slam_cli.slam.association import GateCounts, GateParams, exclusive_assignment, gate_frame
from loss_slam_cli.slam.factors import MixtureComponents, bearing_range_factor, em_factor, max_mixture_factor
from loss_slam_cli.slam.graph import IncrementalGraph, landmark_key, pose_key
from loss_slam_cli.slam.landmark_map import LandmarkMap
from loss_slam_cli.slam.noise_model import MeasurementNoise, odometry_model, prior_model
from loss_slam_cli.keyframe_odometry import KeyframeOdometry
from loss_slam_cli.trajectory import Trajectory

BACKENDS = ("ml", "mm", "em")
STAGES = ("odometry", "association", "isam2_update", "map_refresh")


@dataclass(frozen=True)
class SlamParams:
    backend: str
    gates: GateParams
    noise: MeasurementNoise
    prior_sigma: float = 1e-4
    relinearize_threshold: float = 0.01
    relinearize_skip: int = 1
    grid_refresh_every: int = 20

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise UsageError(f"--backend {self.backend!r}: choose one of {', '.join(BACKENDS)}")
        if not 0.0 < self.gates.beta < 1.0:
            raise UsageError(f"beta must be in (0, 1), got {self.gates.beta}")
        if not -1.0 <= self.gates.alpha < 1.0:
            raise UsageError(f"alpha must be in [-1, 1), got {self.gates.alpha}")
        if not self.gates.search_radius > 0:
            raise UsageError(f"search_radius must be positive, got {self.gates.search_radius}")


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
    trajectory: Trajectory  # kept keyframes, estimated
    odometry: Trajectory  # kept keyframes, the odometry used
    keyframe_frames: list[int]  # detections-frame position of each kept keyframe
    skipped_keyframes: list[int]  # detections-frame positions without odometry
    landmarks: list[LandmarkEstimate]
    observations: list[Observation]
    gate_counts: GateCounts
    stage_seconds: dict[str, float]
    keyframe_seconds: np.ndarray  # wall time of each kept keyframe
    keyframe_cpu_seconds: np.ndarray  # CPU time of this process for each kept keyframe (robust on a busy machine)
    n_factors: int

    def association_counts(self) -> dict[str, int]:
        kinds = [o.kind for o in self.observations]
        return {
            "detections": len(kinds),
            "new_landmark": kinds.count("new"),
            "single_hypothesis": kinds.count("single"),
            "mixture": kinds.count("mixture"),
            **self.gate_counts.as_dict(),
        }


def run_keyframe_loop(
    frames: Sequence[FrameDetections],
    odometry: KeyframeOdometry,
    params: SlamParams,
    latent_dim: int,
    progress: Callable[[int, int], None] | None = None,
) -> SlamResult:
    """Run the back end over the keyframes; `progress(frames_done, landmarks)` is called after each one."""
    if len(frames) != len(odometry.timestamps):
        raise ValueError("one odometry entry per detections frame is expected")
    lmap = LandmarkMap(latent_dim, params.gates.search_radius)
    kept: list[int] = []
    skipped: list[int] = []

    def describe(kind: str, index: int) -> str:
        if kind == "x" and index < len(kept):
            return f"pose {index} (keyframe t={frames[kept[index]].timestamp:.3f})"
        if kind == "l" and index < len(lmap):
            rec = lmap.records[index]
            return f"landmark {index} (first seen at keyframe {rec.first_seen}, t={frames[kept[rec.first_seen]].timestamp:.3f})"
        return f"{'pose' if kind == 'x' else 'landmark'} {index}"

    graph = IncrementalGraph(params.relinearize_threshold, params.relinearize_skip, describe)
    counts = GateCounts()
    observations: list[Observation] = []
    stage = dict.fromkeys(STAGES, 0.0)
    keyframe_seconds: list[float] = []
    keyframe_cpu_seconds: list[float] = []
    valid_stamps = odometry.timestamps[odometry.valid]
    nominal_dt = float(np.median(np.diff(valid_stamps))) if len(valid_stamps) > 1 else 1.0
    prior = prior_model(params.prior_sigma)
    mixture = {"mm": max_mixture_factor, "em": em_factor}.get(params.backend)

    pose_estimate: gtsam.Pose3 | None = None  # of the last kept keyframe
    for f, frame in enumerate(frames):
        if not odometry.valid[f]:
            skipped.append(f)
            if progress:
                progress(f + 1, len(lmap))
            continue
        t_start, c_start = time.perf_counter(), time.process_time()
        i = len(kept)
        T = odometry.poses[f]
        xk = pose_key(i)
        if i == 0:
            pose = gtsam.Pose3(T)
            graph.add_factor(gtsam.PriorFactorPose3(xk, pose, prior))
        else:
            f_prev = kept[-1]
            delta = gtsam.Pose3(np.linalg.solve(odometry.poses[f_prev], T))
            steps = max(1, round((odometry.timestamps[f] - odometry.timestamps[f_prev]) / nominal_dt))
            sigmas = np.repeat([odometry.sigma_rotation, odometry.sigma_translation], 3) * math.sqrt(steps)
            graph.add_factor(gtsam.BetweenFactorPose3(pose_key(i - 1), xk, delta, odometry_model(sigmas[0], sigmas[3])))
            pose = pose_estimate.compose(delta)  # type: ignore[union-attr]
        graph.add_value(xk, pose)
        kept.append(f)
        t_odo = time.perf_counter()
        stage["odometry"] += t_odo - t_start

        dets = frame.objects
        if dets:
            if i > 0 and len(lmap):
                hyps = gate_frame(graph, i - 1, delta, np.diag(sigmas**2), pose, dets, lmap, params.gates, params.noise, counts)
            else:
                hyps = [[] for _ in dets]
            primary, remaining = exclusive_assignment(hyps, counts)
            for d, det in enumerate(dets):
                best = primary[d]
                if best is None:
                    position = np.asarray(pose.transformFrom(np.asarray(det.point, dtype=float)))
                    j = lmap.create(det.latent, position, i)
                    graph.add_value(landmark_key(j), position)
                    graph.add_factor(bearing_range_factor(xk, landmark_key(j), det.bearing, det.range, params.noise))
                    observations.append(Observation(i, frame.frame_index, d, det.gt_object_id, j, "new"))
                    continue
                lmap.observe(best, det.latent)
                hyp = remaining[d]
                if mixture is None or len(hyp) == 1:
                    graph.add_factor(bearing_range_factor(xk, landmark_key(best), det.bearing, det.range, params.noise))
                    observations.append(Observation(i, frame.frame_index, d, det.gt_object_id, best, "single"))
                else:
                    ids = [h.landmark for h in hyp]
                    comps = MixtureComponents(
                        xk, [landmark_key(j) for j in ids], det.bearing, det.range, params.noise, [h.weight for h in hyp]
                    )
                    graph.add_factor(mixture(comps))
                    observations.append(Observation(i, frame.frame_index, d, det.gt_object_id, best, "mixture", ids, comps))
        t_assoc = time.perf_counter()
        stage["association"] += t_assoc - t_odo
        graph.update()
        pose_estimate = graph.pose(i)
        t_upd = time.perf_counter()
        stage["isam2_update"] += t_upd - t_assoc
        if params.grid_refresh_every > 0 and (i + 1) % params.grid_refresh_every == 0:
            for j in range(len(lmap)):
                lmap.grid.set(j, graph.point(j))
        t_end = time.perf_counter()
        stage["map_refresh"] += t_end - t_upd
        keyframe_seconds.append(t_end - t_start)
        keyframe_cpu_seconds.append(time.process_time() - c_start)
        if progress:
            progress(f + 1, len(lmap))

    if not kept:
        raise UsageError("no keyframe has odometry: nothing to optimise")
    return _finish(graph, lmap, frames, odometry, kept, skipped, observations, counts, stage,
                   (keyframe_seconds, keyframe_cpu_seconds), params.backend)


def _finish(
    graph: IncrementalGraph,
    lmap: LandmarkMap,
    frames: Sequence[FrameDetections],
    odometry: KeyframeOdometry,
    kept: list[int],
    skipped: list[int],
    observations: list[Observation],
    counts: GateCounts,
    stage: dict[str, float],
    keyframe_times: tuple[list[float], list[float]],
    backend: str,
) -> SlamResult:
    t0 = time.perf_counter()
    estimate = graph.estimate()
    stamps = np.array([frames[f].timestamp for f in kept])
    poses = np.stack([estimate.atPose3(pose_key(i)).matrix() for i in range(len(kept))])
    for obs in observations:
        if obs.components is not None:
            obs.landmark = obs.hypotheses[int(np.argmin(obs.components.costs_at(estimate)))]
    frames_of: list[list[int]] = [[] for _ in range(len(lmap))]
    for obs in observations:
        if not frames_of[obs.landmark] or frames_of[obs.landmark][-1] != obs.keyframe:
            frames_of[obs.landmark].append(obs.keyframe)
    n_obs = np.bincount([o.landmark for o in observations], minlength=len(lmap))
    landmarks = [
        LandmarkEstimate(
            id=rec.id,
            position=np.asarray(estimate.atPoint3(landmark_key(rec.id)), dtype=float),
            covariance=graph.marginal_covariance(landmark_key(rec.id)),
            latent=lmap.latent(rec.id),
            observations=int(n_obs[rec.id]),
            frames=frames_of[rec.id],
            created_at=rec.first_seen,
        )
        for rec in lmap.records
    ]
    stage["final_estimate"] = time.perf_counter() - t0
    return SlamResult(
        backend=backend,
        trajectory=Trajectory.from_poses(stamps, poses),
        odometry=Trajectory.from_poses(stamps, odometry.poses[kept]),
        keyframe_frames=kept,
        skipped_keyframes=skipped,
        landmarks=landmarks,
        observations=observations,
        gate_counts=counts,
        stage_seconds=stage,
        keyframe_seconds=np.asarray(keyframe_times[0]),
        keyframe_cpu_seconds=np.asarray(keyframe_times[1]),
        n_factors=graph.n_factors,
    )
