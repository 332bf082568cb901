"""One estimate against one reference: associate -> align -> APE (and RPE) -> statistics.

The same steps, in the same order, as `evo_ape tum REF EST` / `evo_rpe tum REF EST`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loss_slam_cli.errors import UsageError
from loss_slam_cli.evaluate.align import Alignment, align_poses
from loss_slam_cli.evaluate.associate import Association, associate_trajectories
from loss_slam_cli.evaluate.metrics import UNITS, DeltaUnit, PoseRelation, ape_errors, rpe_errors, rpe_pairs
from loss_slam_cli.evaluate.statistics import ErrorStatistics, error_statistics
from loss_slam_cli.trajectory import Trajectory


@dataclass(frozen=True)
class EvalOptions:
    """What to compute. Defaults are evo's (evo_ape / evo_rpe without flags)."""

    t_max_diff: float = 0.01
    t_offset: float = 0.0
    t_start: float | None = None
    t_end: float | None = None
    align: bool = False
    correct_scale: bool = False
    align_origin: bool = False
    n_to_align: int | None = None  # None: all matched poses
    pose_relation: PoseRelation = PoseRelation.TRANSLATION
    ape: bool = True
    rpe: bool = False
    delta: float = 1.0
    delta_unit: DeltaUnit = DeltaUnit.FRAMES
    delta_tol: float = 0.1  # relative, for all-pairs in metres / angles
    all_pairs: bool = False
    pairs_from_reference: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "pose_relation", PoseRelation(self.pose_relation))
        object.__setattr__(self, "delta_unit", DeltaUnit(self.delta_unit))
        if self.align and self.align_origin:
            raise UsageError("--align and --align-origin cannot be combined")
        if not (self.ape or self.rpe):
            raise UsageError("nothing to compute: enable APE or RPE")


@dataclass(frozen=True)
class MetricResult:
    """Errors of one metric: one value per matched pose (APE) or per pose pair (RPE)."""

    metric: str  # "APE" | "RPE"
    pose_relation: PoseRelation
    errors: np.ndarray
    timestamps: np.ndarray  # estimate stamp of each error (the later pose of an RPE pair)
    statistics: ErrorStatistics
    pairs: np.ndarray | None = None  # RPE: (K,2) indices into the matched poses

    @property
    def unit(self) -> str:
        return UNITS[self.pose_relation]


@dataclass(frozen=True)
class EvaluationResult:
    association: Association
    alignment: Alignment
    aligned_estimate: Trajectory  # the matched estimate poses after the alignment
    ape: MetricResult | None
    rpe: MetricResult | None

    @property
    def matched_poses(self) -> int:
        return len(self.association)


def evaluate(reference: Trajectory, estimate: Trajectory, options: EvalOptions = EvalOptions()) -> EvaluationResult:
    """Score `estimate` against `reference` (both T_world_body trajectories)."""
    association = associate_trajectories(
        reference, estimate, options.t_max_diff, options.t_offset, options.t_start, options.t_end
    )
    ref_poses = association.reference.poses()
    aligned_poses, alignment = align_poses(
        ref_poses,
        association.estimate.poses(),
        align=options.align,
        correct_scale=options.correct_scale,
        align_origin=options.align_origin,
        n_to_align=options.n_to_align,
    )
    stamps = association.estimate.timestamps
    ape = rpe = None
    if options.ape:
        errors = ape_errors(ref_poses, aligned_poses, options.pose_relation)
        ape = MetricResult("APE", options.pose_relation, errors, stamps, error_statistics(errors))
    if options.rpe:
        pairs = rpe_pairs(
            ref_poses if options.pairs_from_reference else aligned_poses,
            options.delta,
            options.delta_unit,
            options.all_pairs,
            options.delta_tol,
        )
        errors, pairs = rpe_errors(ref_poses, aligned_poses, options.pose_relation, pairs)
        rpe = MetricResult("RPE", options.pose_relation, errors, stamps[pairs[:, 1]], error_statistics(errors), pairs)
    aligned = Trajectory.from_poses(stamps, aligned_poses)
    return EvaluationResult(association, alignment, aligned, ape, rpe)
