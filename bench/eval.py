"""Benchmark: `eval` of a 20,000-pose trajectory (APE with SE(3) alignment, and RPE).

    python bench/eval.py            # writes bench/results/eval.json

Times are medians over several repeats on the same data (the machine is shared). Measured: reading the two
TUM files, the library call (associate + align + APE + RPE), and the whole `loss-slam eval` path without
process start-up. When evo is installed, evo's `evo_ape -a` + `evo_rpe -a` on the same files is timed in the
same run (fewer repeats: it is slow), and the largest relative difference of the statistics is recorded.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from loss_slam_cli.atomic import write_text_atomic
from machine_info import machine_info
from loss_slam_cli.evaluate import EvalOptions, evaluate
from loss_slam_cli.evaluate.sources import read_estimate, read_reference
from loss_slam_cli.trajectory import Trajectory, write_tum

POSES = 20_000
REPEATS = 9
EVO_REPEATS = 2
OPTIONS = EvalOptions(align=True, rpe=True, delta=1, delta_unit="f")
OPTIONS_RPE_METRES_ALL_PAIRS = EvalOptions(align=True, ape=False, rpe=True, delta=1.0, delta_unit="m", all_pairs=True)




def make_pair(n: int, seed: int = 0) -> tuple[Trajectory, Trajectory]:
    """A 30 Hz random-walk ground truth and a noisy, rotated, slightly shifted-in-time estimate."""
    rng = np.random.default_rng(seed)
    stamps = 1.3e9 + np.arange(n) / 30.0
    positions = np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0)
    rotations = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0))
    gt = Trajectory(stamps, positions, rotations.as_quat())
    frame = Rotation.from_rotvec([0.3, -0.2, 1.0])
    est_positions = frame.apply(positions + rng.normal(0, 0.02, (n, 3))) + [1.0, 2.0, 0.5]
    est_rotations = frame * rotations * Rotation.from_rotvec(rng.normal(0, 0.01, (n, 3)))
    est = Trajectory(stamps + rng.uniform(-0.003, 0.003, n), est_positions, est_rotations.as_quat())
    return gt, est


def median_seconds(fn, repeats: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def evo_once(gt_path: Path, est_path: Path) -> tuple[dict, dict]:
    import logging

    from evo.core import metrics, sync
    from evo.main_ape import ape
    from evo.main_rpe import rpe
    from evo.tools import file_interface

    logging.getLogger("evo").setLevel(logging.ERROR)
    ref, est = sync.associate_trajectories(
        file_interface.read_tum_trajectory_file(str(gt_path)), file_interface.read_tum_trajectory_file(str(est_path))
    )
    ape_stats = ape(ref, est, metrics.PoseRelation.translation_part, align=True).stats
    ref, est = sync.associate_trajectories(
        file_interface.read_tum_trajectory_file(str(gt_path)), file_interface.read_tum_trajectory_file(str(est_path))
    )
    rpe_stats = rpe(
        ref, est, metrics.PoseRelation.translation_part, delta=1, delta_unit=metrics.Unit.frames, align=True
    ).stats
    return ape_stats, rpe_stats


def main() -> None:
    gt, est = make_pair(POSES)
    with tempfile.TemporaryDirectory() as tmp:
        gt_path, est_path = Path(tmp) / "gt.txt", Path(tmp) / "est.txt"
        write_tum(gt_path, gt)
        write_tum(est_path, est)
        ref, estimate = read_reference(gt_path), read_estimate(est_path)
        result = evaluate(ref, estimate, OPTIONS)

        library_s, library_all = median_seconds(lambda: evaluate(ref, estimate, OPTIONS), REPEATS)
        read_s, _ = median_seconds(lambda: (read_reference(gt_path), read_estimate(est_path)), REPEATS)
        end_to_end_s, _ = median_seconds(
            lambda: evaluate(read_reference(gt_path), read_estimate(est_path), OPTIONS), REPEATS
        )
        all_pairs_s, _ = median_seconds(lambda: evaluate(ref, estimate, OPTIONS_RPE_METRES_ALL_PAIRS), 3)

        evo = None
        try:
            evo_s, _ = median_seconds(lambda: evo_once(gt_path, est_path), EVO_REPEATS)
            evo_ape, evo_rpe = evo_once(gt_path, est_path)
            ours = {"ape": result.ape.statistics.as_dict(), "rpe": result.rpe.statistics.as_dict()}
            worst = max(
                abs(ours[m][k] - float(v)) / abs(float(v))
                for m, stats in (("ape", evo_ape), ("rpe", evo_rpe))
                for k, v in stats.items()
            )
            evo = {
                "ape_a_plus_rpe_s_median": round(evo_s, 4),
                "repeats": EVO_REPEATS,
                "speedup_library": round(evo_s / library_s, 1),
                "max_relative_difference_of_statistics": worst,
            }
        except ImportError:
            pass

    out = {
        "benchmark": "eval",
        "machine": machine_info(),
        "poses": POSES,
        "matched_poses": result.matched_poses,
        "repeats": REPEATS,
        "options": "APE translation with SE(3) Umeyama (-a), RPE translation delta 1 frame",
        "library_s_median": round(library_s, 4),
        "library_s_all": [round(t, 4) for t in library_all],
        "read_two_tum_files_s_median": round(read_s, 4),
        "read_plus_library_s_median": round(end_to_end_s, 4),
        "rpe_1m_all_pairs_s_median": round(all_pairs_s, 4),
        "ape_rmse": result.ape.statistics.rmse,
        "rpe_rmse": result.rpe.statistics.rmse,
        "evo": evo,
    }
    path = Path(__file__).resolve().parent / "results" / "eval.json"
    write_text_atomic(path, json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
