"""report.json's body for a slam run: what ran, with what, how fast, how well."""

from __future__ import annotations

import dataclasses
import resource
from pathlib import Path
from typing import Any

import numpy as np

from loss_slam_cli import __version__
from loss_slam_cli.config import SlamConfig
from loss_slam_cli.detections import DetectionsFile
from loss_slam_cli.slam.backend import SlamParams, SlamResult
from loss_slam_cli.slam.da_quality import association_quality, map_completeness
from loss_slam_cli.keyframe_odometry import KeyframeOdometry


def peak_rss_mb() -> float:
    """This process's peak resident memory. Linux's VmHWM, not ru_maxrss: the latter keeps the parent's
    peak across fork + exec, so a small child of a big parent would report the parent's memory."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _first_last(times: np.ndarray) -> dict[str, float | None]:
    n = max(1, len(times) // 10)
    first = float(times[:n].mean()) if len(times) else 0.0
    last = float(times[-n:].mean()) if len(times) else 0.0
    return {
        "median": float(np.median(times) * 1e3) if len(times) else 0.0,
        "first_10pct_mean": first * 1e3,
        "last_10pct_mean": last * 1e3,
        "last_over_first": last / first if first > 0 else None,
    }


def timing_summary(result: SlamResult, loop_seconds: float) -> dict[str, Any]:
    """Speed of the keyframe loop: wall clock, and CPU time of this process (what one free core would do)."""
    cpu = float(result.keyframe_cpu_seconds.sum())
    n = len(result.keyframe_seconds)
    return {
        "keyframes_per_second": n / loop_seconds if loop_seconds > 0 else None,
        "keyframes_per_cpu_second": n / cpu if cpu > 0 else None,
        "per_keyframe_ms": _first_last(result.keyframe_seconds),
        "per_keyframe_cpu_ms": _first_last(result.keyframe_cpu_seconds),
    }


def build_report(
    result: SlamResult,
    odometry: KeyframeOdometry,
    cfg: SlamConfig,
    params: SlamParams,
    dataset_path: Path,
    run_dir: Path,
    det_path: Path,
    det_source: str,
    detections: DetectionsFile,
    stages: dict[str, float],
    loop_seconds: float,
    sources: dict[str, str] | None = None,
) -> dict[str, Any]:
    on_map = result.map_ids
    quality = association_quality((o.landmark, o.gt_object_id) for o in result.observations if o.landmark in on_map)
    if quality is not None:
        quality["detections_off_map"] = sum(1 for o in result.observations if o.landmark not in on_map and o.gt_object_id is not None)
    return {
        "loss_slam_version": __version__,
        "dataset": str(dataset_path),
        "run": str(run_dir),
        "backend": params.backend,
        "geometric_only": params.gates.geometric_only,
        "odometry": odometry.label,
        "odometry_details": odometry.details,
        "detections": {"path": str(det_path), "source": det_source, "header_source": detections.header.get("source")},
        "config": dataclasses.asdict(cfg),
        "latent_gate": {"alpha": params.gates.alpha, "source": (sources or {}).get("alpha", ""),
                        "alpha_unambiguous": params.gates.alpha_unambiguous},
        "noise": {
            "source": (sources or {}).get("noise", ""),
            "bearing_sigma_rad": params.noise.bearing_sigma,
            "range_sigma_m": f"{params.noise.range_sigma} + {params.noise.range_sigma_quadratic} * r^2",
            "odometry_sigma_rotation_rad": odometry.sigma_rotation,
            "odometry_sigma_translation_m": odometry.sigma_translation,
            # 6x6 (rx, ry, rz, tx, ty, tz) where the source states one (rgbd), else null: diagonal from the sigmas
            "odometry_step_covariance": None if odometry.covariance is None else np.asarray(odometry.covariance).tolist(),
            "mahalanobis_gate_d2": params.gates.d2_max,
        },
        "keyframes": {
            "total": len(detections.frames),
            "used": len(result.keyframe_frame_indices),
            "skipped_no_odometry": len(result.skipped_keyframes),
        },
        **timing_summary(result, loop_seconds),
        "stage_seconds": {k: round(v, 4) for k, v in stages.items()},
        "peak_rss_mb": round(peak_rss_mb(), 1),
        "landmarks": len(result.landmarks),
        "lifecycle": result.lifecycle,
        "merges": {"counts": result.merge_counts, "merged": result.merges},
        "revivals": result.revivals,
        "factors": result.n_factors,
        "associations": result.association_counts(),
        "da_quality": quality,
        "map_completeness": map_completeness(
            ((o.landmark, o.gt_object_id) for o in result.observations), result.landmark_status, result.merges
        ),
    }

