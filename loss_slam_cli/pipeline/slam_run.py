"""`loss-slam slam` over a dataset and a run folder: detections (made or given) + odometry -> back end -> RUN/.

The dataset is opened once; everything that can fail is checked before the long work (preflight.py).
Detections (`--detections`):
- "" (default): RUN/detections.jsonl, made by the front end (extract + segment, resumable) where missing;
- "oracle": DATASET/detections_oracle.jsonl (beside the bag for bags), written by `loss-slam sim`;
- a path: any detections file (e.g. the closed-set baseline's).
"""

from __future__ import annotations

import logging
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from loss_slam_cli import __version__
from loss_slam_cli.config import Config, SlamConfig
from loss_slam_cli.detections import DetectionsFile, keep_within_range, read_detections
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.pipeline import preflight
from loss_slam_cli.pipeline.accuracy import ape_summary
from loss_slam_cli.pipeline.backend_loop import backend_label, run_backend
from loss_slam_cli.pipeline.front_end import hand_made_detections, run_front_end
from loss_slam_cli.pipeline.layout import RunLayout
from loss_slam_cli.pipeline.outputs import write_outputs
from loss_slam_cli.pipeline.report import build_report
from loss_slam_cli.progress import StageProgress
from loss_slam_cli.slam.association import GateParams
from loss_slam_cli.slam.backend import KeyframeEstimate, SlamParams, SlamResult
from loss_slam_cli.slam.latent_gate import gate_alpha, gate_alpha_unambiguous
from loss_slam_cli.slam.merging import MergeParams
from loss_slam_cli.slam.revival import RevivalParams
from loss_slam_cli.slam.noise_model import MeasurementNoise, measurement_noise
from loss_slam_cli.keyframe_odometry import KeyframeOdometry
from loss_slam_cli.odometry import resolve_keyframe_odometry
from loss_slam_cli.odometry.keyframes import parse_odometry_spec
from loss_slam_cli.trajectory import Trajectory

ORACLE_FILE = "detections_oracle.jsonl"
_log = logging.getLogger(__name__)


@dataclass
class SlamRun:
    result: SlamResult
    report: dict[str, Any]
    paths: dict[str, Path]
    dataset_format: str = ""


def slam_params(cfg: SlamConfig, focal_length: float, header: dict[str, Any] | None = None) -> SlamParams:
    """The back end's parameters from the [slam] section ("auto": from the encoder the detections `header` names)."""
    return SlamParams(
        backend=cfg.backend,
        gates=GateParams(resolved_alpha(cfg, header)[0], cfg.beta, cfg.search_radius, cfg.geometric_only,
                         gate_alpha_unambiguous(cfg.alpha_unambiguous, _statistics(header))[0]),
        noise=resolved_noise(cfg, focal_length, header)[0],
        prior_sigma=cfg.prior_sigma,
        relinearize_threshold=cfg.relinearize_threshold,
        relinearize_skip=cfg.relinearize_skip,
        grid_refresh_every=cfg.grid_refresh_every,
        confirm_observations=cfg.confirm_observations,
        confirm_window=cfg.confirm_window,
        merge=MergeParams(cfg.merge, cfg.merge_beta, cfg.search_radius, cfg.merge_every, cfg.merge_max_co_observed,
                          cfg.merge_part_extent, cfg.merge_coincident_extent, cfg.merge_coincident_share, focal_length),
        revival=RevivalParams(cfg.revive_window, cfg.beta, cfg.search_radius),
    )


def _statistics(header: dict[str, Any] | None) -> dict[str, Any] | None:
    from loss_slam_cli.encoder.gate_statistics import gate_statistics

    return gate_statistics((header or {}).get("encoder"))


def resolved_alpha(cfg: SlamConfig, header: dict[str, Any] | None) -> tuple[float, str]:
    """alpha and where it came from: given, or the measured statistics of the detections' encoder."""
    return gate_alpha(cfg.alpha, _statistics(header))


def resolved_noise(cfg: SlamConfig, focal_length: float, header: dict[str, Any] | None) -> tuple[MeasurementNoise, str]:
    """The measurement noise and where it came from: given, or measured for the detections' encoder."""
    measured = (_statistics(header) or {}).get("point_noise")
    return measurement_noise(cfg.pixel_sigma, cfg.range_sigma, cfg.range_sigma_quadratic, focal_length, measured)


def focal_length(cfg: SlamConfig, detections: DetectionsFile, K: np.ndarray | None) -> float:
    """[slam] focal_length if set, else the detections header's intrinsics, else the dataset's K."""
    return focal_from_header(cfg, detections.header, K)


def focal_from_header(cfg: SlamConfig, header: dict[str, Any], K: np.ndarray | None) -> float:
    if cfg.focal_length > 0:
        return float(cfg.focal_length)
    intr = header.get("intrinsics")
    if intr:
        return float(np.mean(intr[:2]))
    if K is not None:
        return float(np.mean([K[0, 0], K[1, 1]]))
    raise UsageError("no focal length: set --focal-length ([slam] focal_length): the detections header and the dataset give none")


def oracle_path(dataset_path: Path) -> Path:
    """A TUM sim folder holds the oracle file; a bag (file or ROS2 folder) written by the sim sits beside it."""
    is_bag = dataset_path.is_file() or (dataset_path / "metadata.yaml").is_file()
    return (dataset_path.parent if is_bag else dataset_path) / ORACLE_FILE


def given_detections(dataset_path: Path, spec: str) -> tuple[Path, str] | None:
    """The detections file named by --detections, or None when the front end makes them."""
    if spec == "oracle":
        path = oracle_path(dataset_path)
        if path.is_file():
            return path, "oracle"
        raise InputError(dataset_path, f"no {ORACLE_FILE} here (oracle detections are written by `loss-slam sim`)")
    if spec:
        if not Path(spec).is_file():
            raise InputError(spec, "no such detections file (--detections, [slam] detections)")
        return Path(spec), "file"
    return None


def check_back_end_options(cfg: SlamConfig) -> None:
    """Back-end options, checked before the front end (the focal length is known only later)."""
    slam_params(cfg, 1.0)
    parse_odometry_spec(cfg.odometry, cfg.seed)


@dataclass
class PreparedRun:
    """What the back end needs from the dataset, read with the dataset opened once."""

    detections: DetectionsFile
    detections_path: Path
    detections_source: str
    groundtruth: Trajectory | None
    odometry: KeyframeOdometry | None  # None when not asked for (the noise sweep makes its own)
    focal_length: float
    dataset_format: str
    seconds: dict[str, float]
    groundtruth_source: str = ""


@contextmanager
def _checked_dataset(
    dataset_path: Path, layout: RunLayout, cfg: Config, front_end: bool, on_ready: Callable[[str], None] | None,
    with_odometry: bool = True, require_groundtruth: str = "",
) -> Iterator[tuple[Any, str]]:
    """The dataset opened once, and everything checked that can be before the long work; yields the open sequence
    and its reader's name (after `on_ready(name)`)."""
    from loss_slam_cli.pipeline.checked_sequence import open_checked

    check_back_end_options(cfg.slam)
    preflight.check_writable(layout.root)
    with open_checked(dataset_path, cfg.dataset) as sequence:
        if with_odometry:
            preflight.check_odometry(cfg, sequence)
        if require_groundtruth and sequence.groundtruth is None:
            raise InputError(dataset_path, f"no ground truth: {require_groundtruth}")
        if front_end:
            preflight.check_intrinsics(sequence, str(dataset_path))
        dataset_format = str(getattr(sequence, "format", "") or cfg.dataset.format)
        if on_ready is not None:
            on_ready(dataset_format)
        yield sequence, dataset_format


def prepare_run(
    dataset_path: Path, layout: RunLayout, cfg: Config, progress: bool = True, with_odometry: bool = True,
    overwrite: bool = False, on_ready: Callable[[str], None] | None = None, require_groundtruth: str = "",
) -> PreparedRun:
    """Open the dataset once, check what can be checked, run the front end where needed, read the detections
    and the odometry at their stamps. `on_ready(dataset_format)` runs after the checks, before any long work;
    `require_groundtruth` names what needs ground truth, if anything does."""
    t0 = time.perf_counter()
    given = given_detections(dataset_path, cfg.slam.detections)
    with _checked_dataset(dataset_path, layout, cfg, given is None, on_ready, with_odometry, require_groundtruth) as (
        sequence, dataset_format,
    ):
        if given is None:
            det_path, det_source = run_front_end(layout, sequence, cfg, progress, overwrite), "front end (RUN/detections.jsonl)"
        else:
            det_path, det_source = given
        t1 = time.perf_counter()
        detections = read_detections(det_path)
        if not detections.frames:
            raise InputError(det_path, "no frames in the detections file")
        keep_within_range(detections.frames, cfg.dataset.max_depth)  # beyond --max-depth is no reading, for given detections too
        odometry = _odometry(cfg, sequence, detections) if with_odometry else None
        focal = focal_length(cfg.slam, detections, sequence.K)
        groundtruth, groundtruth_source = sequence.groundtruth, sequence.groundtruth_source
    seconds = {"front_end" if given is None else "load_dataset": t1 - t0, "load_detections_and_odometry": time.perf_counter() - t1}
    return PreparedRun(detections, det_path, det_source, groundtruth, odometry, focal, dataset_format, seconds,
                       groundtruth_source)


def run_slam(
    dataset_path: str | Path,
    run_dir: str | Path,
    cfg: Config,
    progress: bool = True,
    on_keyframe: Callable[[KeyframeEstimate], None] | None = None,
    overwrite: bool = False,
    on_ready: Callable[[str], None] | None = None,
    stream: bool = True,
) -> SlamRun:
    """Everything `loss-slam slam` does; `on_keyframe` sees each keyframe's estimate as it is made. With the
    front end to run and `stream`, its stages and the back end overlap (stream.py); the outputs are the same."""
    dataset_path, layout = Path(dataset_path), RunLayout(Path(run_dir))
    streamed = stream and not cfg.slam.detections and not hand_made_detections(layout)
    if cfg.slam.realtime and not streamed:
        raise UsageError("--realtime replays the recording through the streamed front end: "
                         + ("drop --batch" if not stream else "it does not apply to given detections (--detections, or RUN/detections.jsonl made elsewhere)"))
    if streamed:
        return _run_streamed(dataset_path, layout, cfg, progress, on_keyframe, overwrite, on_ready)
    prep = prepare_run(dataset_path, layout, cfg, progress, overwrite=overwrite, on_ready=on_ready)
    params = slam_params(cfg.slam, prep.focal_length, prep.detections.header)
    preflight.check_keyframes(prep.odometry, prep.detections_path)
    t2 = time.perf_counter()
    result = _back_end(prep.detections, prep.odometry, params, progress, on_keyframe)
    stages = dict(prep.seconds, **{f"loop.{k}": v for k, v in result.stage_seconds.items()})
    finished = FinishedRun(prep.detections, prep.detections_path, prep.detections_source, prep.groundtruth,
                           prep.odometry, params, result, stages, time.perf_counter() - t2, prep.focal_length,
                           prep.groundtruth_source)
    return _write_run(dataset_path, layout, cfg, finished, prep.dataset_format)


@dataclass
class FinishedRun:
    detections: DetectionsFile
    detections_path: Path
    detections_source: str
    groundtruth: Trajectory | None
    odometry: KeyframeOdometry
    params: SlamParams
    result: SlamResult
    stages: dict[str, float]
    loop_seconds: float
    focal_length: float
    groundtruth_source: str = ""
    realtime: dict[str, Any] | None = None  # what a real-time replay skipped, and its lag


def _after_the_first_estimate(start: Callable[[], Any], on_keyframe: Callable[[KeyframeEstimate], None] | None):
    """on_keyframe, with `start` called once, at the first estimate: work that would slow the first keyframe if it
    ran beside it (an import holds the GIL), started when the first result is out."""
    started: list[Any] = []

    def hook(estimate: KeyframeEstimate) -> None:
        if not started:
            started.append(start())
        if on_keyframe is not None:
            on_keyframe(estimate)

    return hook


def _run_streamed(dataset_path: Path, layout: RunLayout, cfg: Config, progress: bool,
                  on_keyframe: Callable[[KeyframeEstimate], None] | None, overwrite: bool,
                  on_ready: Callable[[str], None] | None) -> SlamRun:
    from loss_slam_cli.pipeline.realtime import RealtimeOptions
    from loss_slam_cli.pipeline.stream import stream_front_and_back_end

    t0 = time.perf_counter()
    realtime = RealtimeOptions(cfg.slam.realtime_rate, cfg.slam.realtime_queue) if cfg.slam.realtime else None
    with _checked_dataset(dataset_path, layout, cfg, True, on_ready) as (sequence, dataset_format):
        groundtruth, groundtruth_source = sequence.groundtruth, sequence.groundtruth_source
        focal = focal_from_header(cfg.slam, {}, sequence.K)  # segment's detections header names no intrinsics
        if cfg.slam.map_png:  # drawn at the end: matplotlib imported meanwhile, once the first estimate is out
            from loss_slam_cli.views.map_png import import_matplotlib_in_background

            on_keyframe = _after_the_first_estimate(import_matplotlib_in_background, on_keyframe)

        def params_for(manifest: dict[str, Any]) -> SlamParams:  # from what segment's detections header will say
            return slam_params(cfg.slam, focal, {"encoder": manifest.get("encoder")})

        out = stream_front_and_back_end(layout, sequence, cfg, params_for, progress, on_keyframe, overwrite, realtime)
    stages = {"front_end_and_back_end_streamed": time.perf_counter() - t0, **{f"loop.{k}": v for k, v in out.result.stage_seconds.items()}}
    source = "front end (RUN/detections.jsonl), streamed" + (", real time" if realtime else "")
    finished = FinishedRun(out.detections, out.detections_path, source, groundtruth, out.odometry, out.params, out.result,
                           stages, out.seconds, focal, groundtruth_source, out.realtime)
    return _write_run(dataset_path, layout, cfg, finished, dataset_format)


def _write_run(dataset_path: Path, layout: RunLayout, cfg: Config, run: FinishedRun, dataset_format: str) -> SlamRun:
    """The report (APE against ground truth where there is one) and every output, as one transaction."""
    result, params, odometry = run.result, run.params, run.odometry
    report = build_report(
        result, odometry, cfg.slam, params, dataset_path, layout.root, run.detections_path, run.detections_source,
        run.detections, run.stages, run.loop_seconds,
        {"alpha": resolved_alpha(cfg.slam, run.detections.header)[1],
         "noise": resolved_noise(cfg.slam, run.focal_length, run.detections.header)[1]},
    )
    if run.realtime is not None:
        from loss_slam_cli.pipeline.realtime import notice

        report["keyframes"]["skipped_realtime"] = run.realtime["skipped"]
        report["keyframes"]["total"] += run.realtime["skipped"]
        report["realtime"] = run.realtime
        _log.warning(notice(run.realtime))
    if run.groundtruth is not None:
        report["groundtruth"] = run.groundtruth_source or "the dataset's"
        if run.groundtruth_source and not run.groundtruth_source.startswith("file "):  # a choice among a recording's
            _log.warning(f"ground truth: {run.groundtruth_source}")
        report["ape_vs_groundtruth"] = {
            "estimate": ape_summary(run.groundtruth, result.trajectory, cfg.eval.t_max_diff),
            "odometry": ape_summary(run.groundtruth, result.odometry, cfg.eval.t_max_diff),
        }
    header = (
        f"loss-slam {__version__} slam: backend {backend_label(params)}, "
        f"odometry {odometry.label}, detections {run.detections_path}\nT_world_cam of the camera optical frame, t tx ty tz qx qy qz qw"
    )
    paths = write_outputs(layout, result, run.detections.latent_dim, header, report, run.groundtruth, cfg.slam.map_png,
                          (run.detections, run.detections_path))
    return SlamRun(result, report, paths, dataset_format)


def _odometry(cfg: Config, sequence, detections: DetectionsFile) -> KeyframeOdometry:
    stamps = np.array([f.timestamp for f in detections.frames])
    return resolve_keyframe_odometry(sequence, stamps, cfg.dataset, cfg.slam)


def _back_end(
    detections: DetectionsFile,
    odometry: KeyframeOdometry,
    params: SlamParams,
    progress: bool,
    on_keyframe: Callable[[KeyframeEstimate], None] | None,
) -> SlamResult:
    with StageProgress(f"slam {backend_label(params, upper=True)}", total=len(detections.frames), unit="keyframes", enabled=progress) as bar:

        def tick(done: int, estimate: KeyframeEstimate | None) -> None:
            if estimate is not None and on_keyframe is not None:
                on_keyframe(estimate)
            bar.advance(done - bar.done, note=f"{estimate.landmarks} landmarks" if estimate else bar.note)

        return run_backend(detections.frames, odometry, params, detections.latent_dim, tick)
