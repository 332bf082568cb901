"""Generated trajectories for the eval tests, and evo run the way `evo_ape` / `evo_rpe` run it.

evo (GPL-3.0) is imported here only, as the reference to compare against.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from loss_slam_cli.trajectory import Trajectory, write_tum

logging.getLogger("evo").setLevel(logging.ERROR)

T0 = 1_305_031_102.0  # TUM-like epoch stamps, so float rounding of large stamps is exercised


def ground_truth(n: int = 200, rate: float = 30.0, seed: int = 0) -> Trajectory:
    """A smooth hand-held-like path: loops in x-y, bobbing z, heading along the path plus wobble."""
    rng = np.random.default_rng(seed)
    t = T0 + np.arange(n) / rate + rng.uniform(-0.002, 0.002, n)
    s = np.linspace(0.0, 2.5 * np.pi, n)
    positions = np.stack([1.5 * np.cos(s) + 0.1 * s, 1.0 * np.sin(2 * s), 0.8 + 0.1 * np.sin(5 * s)], axis=1)
    positions += np.cumsum(rng.normal(0, 0.002, (n, 3)), axis=0)
    heading = np.unwrap(np.arctan2(np.gradient(positions[:, 1]), np.gradient(positions[:, 0])))
    euler = np.stack([0.1 * np.sin(3 * s), 0.08 * np.cos(4 * s), heading], axis=1)
    quats = Rotation.from_euler("xyz", euler).as_quat()
    return Trajectory(t, positions, quats)


def perturbed(
    gt: Trajectory,
    seed: int = 1,
    position_noise: float = 0.02,
    angle_noise: float = 0.02,
    scale: float = 1.0,
    rigid: bool = True,
) -> Trajectory:
    """gt seen through an unknown frame (random rigid motion, optional scale) with noise and drift."""
    rng = np.random.default_rng(seed)
    n = len(gt)
    poses = gt.poses()
    drift = np.cumsum(rng.normal(0, position_noise / 10, (n, 3)), axis=0)
    poses[:, :3, 3] += rng.normal(0, position_noise, (n, 3)) + drift
    noise = Rotation.from_rotvec(rng.normal(0, angle_noise, (n, 3))).as_matrix()
    poses[:, :3, :3] = poses[:, :3, :3] @ noise
    if rigid:
        frame = np.eye(4)
        frame[:3, :3] = Rotation.from_rotvec(rng.normal(0, 1.0, 3)).as_matrix()
        frame[:3, 3] = rng.normal(0, 2.0, 3)
        poses = frame @ poses
    poses[:, :3, 3] *= scale
    return Trajectory.from_poses(gt.timestamps.copy(), poses)


@dataclass(frozen=True)
class Scenario:
    name: str
    reference: Trajectory
    estimate: Trajectory
    t_offset: float = 0.0  # the offset that undoes the estimate's clock shift


def scenarios() -> list[Scenario]:
    """noisy / scaled / clock-shifted / dropped poses / unmatched stamps / estimate denser than gt."""
    gt = ground_truth()
    rng = np.random.default_rng(7)
    out = [Scenario("noisy", gt, _jittered(perturbed(gt, seed=1), rng))]
    out.append(Scenario("scaled", gt, _jittered(perturbed(gt, seed=2, scale=0.37), rng)))
    shifted = perturbed(gt, seed=3, scale=1.8)
    out.append(
        Scenario("offset", gt, Trajectory(shifted.timestamps + 0.25, shifted.positions, shifted.quaternions), -0.25)
    )
    keep = np.sort(rng.choice(len(gt), size=int(0.7 * len(gt)), replace=False))
    out.append(Scenario("dropped", gt, perturbed(gt, seed=4).subset(keep)))
    est = perturbed(gt, seed=5, scale=2.5)
    # extra estimate poses half-way between gt stamps (beyond t_max_diff) and outside the gt's time span
    gaps = (gt.timestamps[:-1] + gt.timestamps[1:]) / 2
    extra_t = np.concatenate(
        [gt.timestamps[0] - 1.0 - np.arange(5) * 0.1, gaps[::10], gt.timestamps[-1] + 0.5 + np.arange(5) * 0.1]
    )
    extra = perturbed(
        Trajectory(extra_t, rng.normal(0, 1, (len(extra_t), 3)), _random_quats(rng, len(extra_t))), seed=6
    )
    order = np.argsort(np.concatenate([est.timestamps, extra.timestamps]), kind="stable")
    merged = Trajectory(
        np.concatenate([est.timestamps, extra.timestamps])[order],
        np.concatenate([est.positions, extra.positions])[order],
        np.concatenate([est.quaternions, extra.quaternions])[order],
    )
    out.append(Scenario("unmatched", gt.subset(np.arange(20, len(gt) - 20)), merged))
    dense_gt = ground_truth(n=600, rate=90.0, seed=8)
    out.append(
        Scenario("sparse-estimate", dense_gt, perturbed(dense_gt, seed=9, scale=0.8).subset(np.arange(0, 600, 4)))
    )
    return out


def _jittered(traj: Trajectory, rng: np.random.Generator) -> Trajectory:
    return Trajectory(traj.timestamps + rng.uniform(-0.004, 0.004, len(traj)), traj.positions, traj.quaternions)


def _random_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def write_pair(folder: Path, scenario: Scenario) -> tuple[Path, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    gt_path, est_path = folder / f"{scenario.name}_gt.txt", folder / f"{scenario.name}_est.txt"
    write_tum(gt_path, scenario.reference)
    write_tum(est_path, scenario.estimate)
    return gt_path, est_path


EVO_DELTA_UNITS = {"f": "frames", "m": "meters", "d": "degrees", "r": "radians"}


def evo_result(
    gt_path: Path,
    est_path: Path,
    *,
    relation: str = "translation_part",
    t_max_diff: float = 0.01,
    t_offset: float = 0.0,
    t_start: float | None = None,
    t_end: float | None = None,
    align: bool = False,
    correct_scale: bool = False,
    align_origin: bool = False,
    n_to_align: int = -1,
    rpe: dict | None = None,
):
    """evo's Result for the files, computed as `evo_ape tum GT EST ...` (or `evo_rpe` when rpe is given)."""
    from evo.core import metrics, sync
    from evo.main_ape import ape
    from evo.main_rpe import rpe as evo_rpe
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(gt_path))
    est = file_interface.read_tum_trajectory_file(str(est_path))
    if t_start is not None or t_end is not None:
        ref.reduce_to_time_range(t_start, t_end)
    ref, est = sync.associate_trajectories(ref, est, max_diff=t_max_diff, offset_2=t_offset)
    common = dict(align=align, correct_scale=correct_scale, n_to_align=n_to_align, align_origin=align_origin)
    relation_enum = metrics.PoseRelation[relation]
    if rpe is None:
        return ape(ref, est, relation_enum, **common)
    return evo_rpe(
        ref,
        est,
        relation_enum,
        delta=rpe.get("delta", 1),
        delta_unit=metrics.Unit[EVO_DELTA_UNITS[rpe.get("delta_unit", "f")]],
        rel_delta_tol=rpe.get("delta_tol", 0.1),
        all_pairs=rpe.get("all_pairs", False),
        pairs_from_reference=rpe.get("pairs_from_reference", False),
        **common,
    )


REL_TOL = 1e-9
# Errors that are zero in exact arithmetic (the first pose after origin alignment) come out as
# round-off of ~1e-16 in both programs; no relative tolerance can compare those.
ABS_FLOOR = 1e-12


def assert_close(mine: float, theirs: float, what: str) -> None:
    assert abs(mine - theirs) <= REL_TOL * abs(theirs) + ABS_FLOOR, f"{what}: {mine!r} vs evo {theirs!r}"


def assert_stats_equal(mine: dict, evo_stats: dict, what: str = "") -> None:
    assert set(evo_stats) <= set(mine), f"missing statistics: {set(evo_stats) - set(mine)}"
    for key, value in evo_stats.items():
        assert_close(mine[key], float(value), f"{what} {key}")
