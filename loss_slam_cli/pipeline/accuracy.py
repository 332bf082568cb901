"""Trajectory accuracy of a run against ground truth, through `evaluate` (evo's APE, translation part).

Two numbers per trajectory:
- unaligned: the estimate as it is. Every `noisy-gt` run starts from the ground-truth first pose (the
  prior), so estimate and ground truth share a frame by construction, and this is the error a user of the
  map would see. It is the headline number of the noise sweep.
- se3: after the SE(3) Umeyama alignment of `evo_ape -a`, needed when the odometry has its own frame (real
  datasets); it hides the part of the drift that a rigid motion explains.
"""

from __future__ import annotations

from loss_slam_cli.evaluate.evaluation import EvalOptions, evaluate
from loss_slam_cli.trajectory import Trajectory


def ape_rmse(groundtruth: Trajectory, estimate: Trajectory, align: bool, t_max_diff: float = 0.01) -> float:
    """RMSE (m) of the translation APE of `estimate` against `groundtruth`."""
    result = evaluate(groundtruth, estimate, EvalOptions(t_max_diff=t_max_diff, align=align))
    assert result.ape is not None
    return float(result.ape.statistics.rmse)


MIN_ALIGNED = 3  # poses an SE(3) alignment needs


def ape_summary(groundtruth: Trajectory, estimate: Trajectory, t_max_diff: float = 0.01) -> dict[str, float | None]:
    """Both numbers; se3 is None for a run of fewer keyframes than an alignment needs (a short real-time replay)."""
    return {
        "unaligned_rmse_m": ape_rmse(groundtruth, estimate, False, t_max_diff),
        "se3_rmse_m": ape_rmse(groundtruth, estimate, True, t_max_diff) if len(estimate) >= MIN_ALIGNED else None,
    }
