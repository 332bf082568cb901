"""The paper's noise sweep (Table I): APE of each back end as the odometry noise grows.

For every multiplier M and seed s the odometry is `noisy-gt:M:s` (ground-truth keyframe steps + N(0,
(0.001 M)^2) per axis); on the same detections it runs the variants

    odometry        the noisy odometry alone (no back end)
    ml, mm, em      the open-set back ends
    geometric       the geometric-only ablation (no latent gate), with `geometric_backend` (EM by default)

and scores each trajectory against the ground truth with `evaluate`: translation APE RMSE, unaligned (the
headline: every run starts at the ground-truth first pose, so the frames agree by construction and
aligning would fit away part of the drift the back ends are there to remove) and SE(3)-aligned (evo -a),
plus the data-association quality when the detections carry ground-truth object ids.
"""

from __future__ import annotations

import dataclasses
import re
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from loss_slam_cli.config import SlamConfig
from loss_slam_cli.detections import DetectionsFile
from loss_slam_cli.errors import UsageError
from loss_slam_cli.pipeline.accuracy import ape_rmse
from loss_slam_cli.slam.da_quality import association_quality
from loss_slam_cli.pipeline.backend_loop import run_backend
from loss_slam_cli.odometry.keyframes import OdometrySpec, keyframe_odometry
from loss_slam_cli.pipeline.slam_run import slam_params
from loss_slam_cli.trajectory import Trajectory

VARIANTS = ("odometry", "geometric", "ml", "mm", "em")
VARIANT_LABELS = {
    "odometry": "Noisy odometry",
    "geometric": "Geometric-only",
    "ml": "Open-set ML",
    "mm": "Open-set MM",
    "em": "Open-set EM",
}


@dataclass
class SweepCell:
    variant: str
    multiplier: float
    seed: int
    ape_unaligned_m: float
    ape_se3_m: float
    seconds: float
    keyframes_per_second: float | None = None
    landmarks: int | None = None
    da_precision: float | None = None
    da_recall: float | None = None
    mixtures: int | None = None


TIMING_FIELDS = ("seconds", "keyframes_per_second")  # vary run to run: kept out of noise_sweep.json


def parse_multipliers(text: str) -> list[float]:
    """'1..5' (integers, inclusive) or '1,2,3.5'."""
    text = text.strip()
    m = re.fullmatch(r"(\d+)\.\.(\d+)", text)
    try:
        if m:
            lo, hi = int(m.group(1)), int(m.group(2))
            if hi < lo:
                raise ValueError
            return [float(v) for v in range(lo, hi + 1)]
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"--multipliers {text!r}: expected A..B (e.g. 1..5) or a list (e.g. 1,2,5)") from None
    if not values or any(v < 0 for v in values):
        raise UsageError(f"--multipliers {text!r}: expected non-negative numbers")
    return values


@dataclass(frozen=True)
class SweepUnit:
    """One run of the sweep: a variant at one noise multiplier and seed (on the sweep's one world)."""

    multiplier: float
    seed: int
    variant: str

    @property
    def name(self) -> str:
        return f"M={self.multiplier:g} seed={self.seed} {self.variant}"

    @property
    def file_name(self) -> str:
        return f"M{self.multiplier:g}_s{self.seed}_{self.variant}.json"


@dataclass
class SweepInputs:
    """What every unit of a sweep shares: the world's detections and ground truth, and the settings."""

    detections: DetectionsFile
    groundtruth: Trajectory
    cfg: SlamConfig
    focal_length: float
    geometric_backend: str = "em"
    t_max_diff: float = 0.01


def sweep_units(multipliers: Sequence[float], seeds: Sequence[int], variants: Sequence[str] = VARIANTS) -> list[SweepUnit]:
    """Every (multiplier, seed, variant), in the order of the sweep's tables."""
    unknown = set(variants) - set(VARIANTS)
    if unknown:
        raise UsageError(f"unknown variants {sorted(unknown)} (known: {', '.join(VARIANTS)})")
    return [SweepUnit(float(m), int(s), v) for m in multipliers for s in seeds for v in variants]


def run_cell(inputs: SweepInputs, unit: SweepUnit) -> SweepCell:
    """One unit -> its cell; a pure function of its arguments (timings aside), run in-process or as a Ray task."""
    cfg, groundtruth, t_max_diff = inputs.cfg, inputs.groundtruth, inputs.t_max_diff
    stamps = np.array([f.timestamp for f in inputs.detections.frames])
    m, s, variant = unit.multiplier, unit.seed, unit.variant
    t0 = time.perf_counter()
    odometry = keyframe_odometry(
        OdometrySpec("noisy-gt", multiplier=m, seed=s), stamps, dataset_odometry=None, groundtruth=groundtruth,
        sigma_rotation=cfg.odometry_sigma_rotation, sigma_translation=cfg.odometry_sigma_translation,
        noisy_gt_base_std=cfg.noisy_gt_base_std, max_gap=cfg.odometry_max_gap,
    )
    if variant == "odometry":
        traj = odometry.trajectory()
        return SweepCell(variant, m, s, ape_rmse(groundtruth, traj, False, t_max_diff),
                         ape_rmse(groundtruth, traj, True, t_max_diff), time.perf_counter() - t0)
    backend = inputs.geometric_backend if variant == "geometric" else variant
    run_cfg = dataclasses.replace(cfg, backend=backend, geometric_only=variant == "geometric")
    detections = inputs.detections
    result = run_backend(detections.frames, odometry, slam_params(run_cfg, inputs.focal_length, detections.header), detections.latent_dim)
    seconds = time.perf_counter() - t0
    quality = association_quality((o.landmark, o.gt_object_id) for o in result.observations)
    return SweepCell(
        variant, m, s,
        ape_rmse(groundtruth, result.trajectory, False, t_max_diff),
        ape_rmse(groundtruth, result.trajectory, True, t_max_diff),
        seconds,
        keyframes_per_second=len(result.keyframe_frame_indices) / seconds,
        landmarks=len(result.landmarks),
        da_precision=None if quality is None else quality["precision"],
        da_recall=None if quality is None else quality["recall"],
        mixtures=result.association_counts()["mixture"],
    )


def noise_sweep(
    detections: DetectionsFile,
    groundtruth: Trajectory,
    cfg: SlamConfig,
    focal_length: float,
    multipliers: Sequence[float],
    seeds: Sequence[int],
    variants: Sequence[str] = VARIANTS,
    geometric_backend: str = "em",
    t_max_diff: float = 0.01,
    progress: Callable[[str], None] | None = None,
) -> list[SweepCell]:
    """Run every (multiplier, seed, variant) in this process; the same inputs give the same cells (timings aside)."""
    inputs = SweepInputs(detections, groundtruth, cfg, focal_length, geometric_backend, t_max_diff)
    cells: list[SweepCell] = []
    for unit in sweep_units(multipliers, seeds, variants):
        if progress:
            progress(unit.name)
        cells.append(run_cell(inputs, unit))
    return cells


def summarise(cells: Sequence[SweepCell]) -> dict[str, dict[str, dict[str, float | None]]]:
    """variant -> multiplier -> mean/std over seeds of APE (both), ratio to odometry, DA precision/recall."""
    odo = {(c.multiplier, c.seed): c for c in cells if c.variant == "odometry"}
    out: dict[str, dict[str, dict[str, float | None]]] = {}
    for variant in VARIANTS:
        mine = [c for c in cells if c.variant == variant]
        if not mine:
            continue
        out[variant] = {}
        for m in sorted({c.multiplier for c in mine}):
            at = [c for c in mine if c.multiplier == m]
            ua = np.array([c.ape_unaligned_m for c in at])
            se = np.array([c.ape_se3_m for c in at])
            ratios = [c.ape_unaligned_m / odo[(m, c.seed)].ape_unaligned_m for c in at if (m, c.seed) in odo]
            prec = [c.da_precision for c in at if c.da_precision is not None]
            rec = [c.da_recall for c in at if c.da_recall is not None]
            out[variant][f"{m:g}"] = {
                "ape_unaligned_mean_m": float(ua.mean()),
                "ape_unaligned_std_m": float(ua.std()),
                "ape_se3_mean_m": float(se.mean()),
                "ape_se3_std_m": float(se.std()),
                "ratio_to_odometry": float(np.mean(ratios)) if ratios else None,
                "da_precision": float(np.mean(prec)) if prec else None,
                "da_recall": float(np.mean(rec)) if rec else None,
                "seeds": len(at),
            }
    return out


def markdown_table(summary: dict[str, dict[str, dict[str, float | None]]], key: str = "ape_unaligned") -> str:
    """Rows: methods, columns: noise multipliers; cells: mean +- std over seeds (m), like the paper's Table I."""
    multipliers = sorted({m for v in summary.values() for m in v}, key=float)
    head = "| Method | " + " | ".join(f"x{m}" for m in multipliers) + " |"
    lines = [head, "|" + "---|" * (len(multipliers) + 1)]
    for variant, by_m in summary.items():
        row = []
        for m in multipliers:
            s = by_m.get(m)
            if s is None:
                row.append("-")
                continue
            cell = f"{s[key + '_mean_m']:.3f} ± {s[key + '_std_m']:.3f}"
            if variant != "odometry" and s["ratio_to_odometry"] is not None and key == "ape_unaligned":
                cell += f" ({s['ratio_to_odometry']:.2f}x)"
            row.append(cell)
        lines.append(f"| {VARIANT_LABELS[variant]} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def da_table(summary: dict[str, dict[str, dict[str, float | None]]]) -> str:
    multipliers = sorted({m for v in summary.values() for m in v}, key=float)
    lines = ["| Method | " + " | ".join(f"x{m}" for m in multipliers) + " |", "|" + "---|" * (len(multipliers) + 1)]
    for variant, by_m in summary.items():
        if variant == "odometry":
            continue
        row = []
        for m in multipliers:
            s = by_m.get(m) or {}
            p, r = s.get("da_precision"), s.get("da_recall")
            row.append("-" if p is None else f"{p:.3f} / {r:.3f}")
        lines.append(f"| {VARIANT_LABELS[variant]} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def sweep_markdown(summary: dict[str, Any], meta: dict[str, Any]) -> str:
    parts = [
        f"# Noise sweep: {meta['dataset']}",
        "",
        f"{meta['keyframes']} keyframes, detections: {meta['detections']}, seeds: {meta['seeds']}, "
        f"odometry noise std {meta['base_std']:g} x M per axis per keyframe step.",
        "",
        "## APE RMSE (m), translation, unaligned (ratio to the noisy odometry)",
        "",
        markdown_table(summary, "ape_unaligned"),
        "## APE RMSE (m), translation, SE(3)-aligned (evo -a)",
        "",
        markdown_table(summary, "ape_se3"),
    ]
    if any(s.get("da_precision") is not None for v in summary.values() for s in v.values()):
        parts += ["## Data association vs ground truth (precision / recall)", "", da_table(summary)]
    return "\n".join(parts)
