"""Trajectory evaluation: timestamp association, alignment, APE / RPE, statistics (evo's definitions).

Pure functions on numpy arrays and `Trajectory` objects; files are read in `sources`, written in
`report` (JSON) and `plot` (PNG). Typical library use:

    from loss_slam_cli.evaluate import EvalOptions, evaluate
    result = evaluate(read_tum("gt.txt"), read_tum("est.txt"), EvalOptions(align=True))
    result.ape.statistics.rmse
"""

from loss_slam_cli.evaluate.align import Alignment, align_poses, apply_alignment, umeyama
from loss_slam_cli.evaluate.associate import Association, associate_trajectories, nearest_time_matches
from loss_slam_cli.evaluate.evaluation import EvalOptions, EvaluationResult, MetricResult, evaluate
from loss_slam_cli.evaluate.metrics import DeltaUnit, PoseRelation, ape_errors, rpe_errors, rpe_pairs
from loss_slam_cli.evaluate.statistics import ErrorStatistics, error_statistics

__all__ = [
    "Alignment",
    "Association",
    "DeltaUnit",
    "ErrorStatistics",
    "EvalOptions",
    "EvaluationResult",
    "MetricResult",
    "PoseRelation",
    "align_poses",
    "apply_alignment",
    "ape_errors",
    "associate_trajectories",
    "error_statistics",
    "evaluate",
    "nearest_time_matches",
    "rpe_errors",
    "rpe_pairs",
    "umeyama",
]
