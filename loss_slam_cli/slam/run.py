"""The `slam` stage over a dataset and a run folder: detections (made or given) + odometry -> back end -> RUN/.

Detections (`--detections`):
- "" (default): RUN/detections.jsonl. `extract` and `segment` are run first (both resumable: frames
  already in RUN/features and RUN/segments are reused), unless RUN holds a detections file and no
  feature store (detections put there by hand, or by another tool), which is then used as it is;
- "oracle": DATASET/detections_oracle.jsonl (beside the bag for bags), written by `loss-slam sim`;
- a path: any detections file (e.g. the closed-set baseline's).
"""

from __future__ import annotations

import dataclasses
import resource
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from loss_slam_cli import __version__
from loss_slam_cli.config import Config, SlamConfig
from loss_slam_cli.detections import DetectionsFile, read_detections
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.slam.accuracy import ape_summary
from loss_slam_cli.slam.association import GateParams
from loss_slam_cli.slam.da_quality import association_quality
from loss_slam_cli.slam.keyframe_loop import SlamParams, SlamResult, run_keyframe_loop
from loss_slam_cli.slam.noise_model import MeasurementNoise
from loss_slam_cli.keyframe_odometry import KeyframeOdometry
from loss_slam_cli.odometry import resolve_keyframe_odometry
from loss_slam_cli.slam.outputs import write_outputs, write_report

ORACLE_FILE = "detections_oracle.jsonl"
RUN_DETECTIONS = "detections.jsonl"


@dataclass
class SlamRun:
    result: SlamResult
    report: dict[str, Any]
    paths: dict[str, Path]


def slam_params(cfg: SlamConfig, focal_length: float) -> SlamParams:
    """The back end's parameters from the [slam] section."""
    return SlamParams(
        backend=cfg.backend,
        gates=GateParams(cfg.alpha, cfg.beta, cfg.search_radius, cfg.geometric_only),
        noise=MeasurementNoise.from_pixels(cfg.pixel_sigma, focal_length, cfg.range_sigma, cfg.range_sigma_quadratic),
        prior_sigma=cfg.prior_sigma,
        relinearize_threshold=cfg.relinearize_threshold,
        relinearize_skip=cfg.relinearize_skip,
        grid_refresh_every=cfg.grid_refresh_every,
    )


def focal_length(cfg: SlamConfig, detections: DetectionsFile, K: np.ndarray | None) -> float:
    """[slam] focal_length if set, else the detections header's intrinsics, else the dataset's K."""
    if cfg.focal_length > 0:
        return float(cfg.focal_length)
    intr = detections.header.get("intrinsics")
    if intr:
        return float(np.mean(intr[:2]))
    if K is not None:
        return float(np.mean([K[0, 0], K[1, 1]]))
    raise UsageError("no focal length: set [slam] focal_length (the detections header and the dataset give none)")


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


def _front_end(dataset_path: Path, run_dir: Path, cfg: Config, progress: bool) -> Path:
    from loss_slam_cli.encoder.extract import run_extract
    from loss_slam_cli.encoder.store import FeatureStore
    from loss_slam_cli.segment.run import run_segment

    existing = run_dir / RUN_DETECTIONS
    if existing.is_file() and not FeatureStore(run_dir).exists():
        return existing
    run_extract(dataset_path, run_dir, cfg.dataset, cfg.extract, overwrite=False, progress=progress)
    return Path(run_segment(run_dir, dataset_path, cfg.dataset, cfg.segment, progress=progress))


def resolve_detections(dataset_path: Path, run_dir: Path, cfg: Config, progress: bool) -> tuple[Path, str]:
    """The detections file to use and how it was obtained."""
    spec = cfg.slam.detections
    if spec == "oracle":
        # a TUM sim folder holds the file; a bag (file or ROS2 folder) written by the sim sits beside it
        is_bag = dataset_path.is_file() or (dataset_path / "metadata.yaml").is_file()
        path = (dataset_path.parent if is_bag else dataset_path) / ORACLE_FILE
        if path.is_file():
            return path, "oracle"
        raise InputError(dataset_path, f"no {ORACLE_FILE} here (oracle detections are written by `loss-slam sim`)")
    if spec:
        return Path(spec), "file"
    return _front_end(dataset_path, run_dir, cfg, progress), "front end (RUN/detections.jsonl)"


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


def run_slam(
    dataset_path: str | Path,
    run_dir: str | Path,
    cfg: Config,
    progress: Callable[[int, int, int], None] | bool = True,
) -> SlamRun:
    """Everything `loss-slam slam` does; `progress(done, total, landmarks)` or True for a rich bar."""
    from loss_slam_cli.datasets import open_sequence

    t0 = time.perf_counter()
    dataset_path, run_dir = Path(dataset_path), Path(run_dir)
    stages: dict[str, float] = {}
    sequence = open_sequence(dataset_path, cfg.dataset)
    try:
        det_path, det_source = resolve_detections(dataset_path, run_dir, cfg, progress is not False)
        t1 = time.perf_counter()
        stages["front_end" if det_source.startswith("front") else "load_dataset"] = t1 - t0
        detections = read_detections(det_path)
        if not detections.frames:
            raise InputError(det_path, "no frames in the detections file")
        for f in detections.frames:  # beyond --max-depth is no reading, for given detections too
            f.objects[:] = [d for d in f.objects if d.range <= cfg.dataset.max_depth]
        stamps = np.array([f.timestamp for f in detections.frames])
        groundtruth = sequence.groundtruth
        odometry = resolve_keyframe_odometry(sequence, stamps, cfg.dataset, cfg.slam)
        params = slam_params(cfg.slam, focal_length(cfg.slam, detections, sequence.K))
    finally:
        sequence.close()
    t2 = time.perf_counter()
    stages["load_detections_and_odometry"] = t2 - t1
    result = _loop(detections, odometry, params, progress)
    t3 = time.perf_counter()
    stages.update({f"loop.{k}": v for k, v in result.stage_seconds.items()})
    header = (
        f"loss-slam {__version__} slam: backend {params.backend}{' geometric-only' if params.gates.geometric_only else ''}, "
        f"odometry {odometry.label}, detections {det_path}\nT_world_cam of the camera optical frame, t tx ty tz qx qy qz qw"
    )
    paths = write_outputs(run_dir, result, detections.frames, detections.latent_dim, header, groundtruth, cfg.slam.map_png)
    stages["outputs"] = time.perf_counter() - t3
    report = build_report(result, odometry, cfg.slam, params, dataset_path, run_dir, det_path, det_source, detections, stages, t3 - t2)
    if groundtruth is not None:
        report["ape_vs_groundtruth"] = {
            "estimate": ape_summary(groundtruth, result.trajectory, cfg.eval.t_max_diff),
            "odometry": ape_summary(groundtruth, result.odometry, cfg.eval.t_max_diff),
        }
    paths["report"] = write_report(run_dir, report)
    return SlamRun(result, report, paths)


def _loop(detections: DetectionsFile, odometry: KeyframeOdometry, params: SlamParams, progress) -> SlamResult:
    total = len(detections.frames)
    if callable(progress):
        return run_keyframe_loop(detections.frames, odometry, params, detections.latent_dim, lambda n, m: progress(n, total, m))
    if not progress:
        return run_keyframe_loop(detections.frames, odometry, params, detections.latent_dim)
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    label = f"{params.backend.upper()}{' geometric-only' if params.gates.geometric_only else ''}"
    with Progress(
        TextColumn(f"[bold]slam[/] {label}"), BarColumn(), MofNCompleteColumn(), TextColumn("keyframes"),
        TextColumn("{task.fields[landmarks]} landmarks"), TimeElapsedColumn(), TimeRemainingColumn(),
    ) as bar:
        task = bar.add_task("", total=total, landmarks=0)
        every = max(1, total // 200)

        def tick(n: int, landmarks: int) -> None:
            if n % every == 0 or n == total:
                bar.update(task, completed=n, landmarks=landmarks)

        return run_keyframe_loop(detections.frames, odometry, params, detections.latent_dim, tick)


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
) -> dict[str, Any]:
    quality = association_quality((o.landmark, o.gt_object_id) for o in result.observations)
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
        "noise": {
            "bearing_sigma_rad": params.noise.bearing_sigma,
            "range_sigma_m": f"{params.noise.range_sigma} + {params.noise.range_sigma_quadratic} * r^2",
            "odometry_sigma_rotation_rad": odometry.sigma_rotation,
            "odometry_sigma_translation_m": odometry.sigma_translation,
            "mahalanobis_gate_d2": params.gates.d2_max,
        },
        "keyframes": {
            "total": len(detections.frames),
            "used": len(result.keyframe_frames),
            "skipped_no_odometry": len(result.skipped_keyframes),
        },
        **timing_summary(result, loop_seconds),
        "stage_seconds": {k: round(v, 4) for k, v in stages.items()},
        "peak_rss_mb": round(peak_rss_mb(), 1),
        "landmarks": len(result.landmarks),
        "factors": result.n_factors,
        "associations": result.association_counts(),
        "da_quality": quality,
    }

