"""The `segment` stage over a run folder: resumable per-frame work, then one detections file.

Open-set (default): for every frame of the feature store (RUN/features, written by `extract`), the
frame's RGB-D data comes from the dataset (the DATASET argument, else the path the feature manifest
records) and `segment_frame` turns it into detections. Closed-set (`external_detections` set): an
external detector's file replaces the features (segment/closed_set.py).

Each frame's result is cached atomically as RUN/segments/<mode>/frame_XXXXXX.json together with a key:
the SHA-256 of everything that determines it (the parameters that matter, the feature file's bytes or
the external file's, the dataset). A rerun reuses a frame whose key matches and redoes the others, so an
interrupted run resumes where it stopped and a change of parameters redoes exactly what it affects.
The detections file is written (atomically) only once every frame is done:
RUN/detections.jsonl (open-set) or RUN/detections_closed_set.jsonl (closed-set).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Protocol

import numpy as np

from loss_slam_cli import __version__
from loss_slam_cli.atomic import write_text_atomic
from loss_slam_cli.config import DatasetConfig, SegmentConfig
from loss_slam_cli.detections import Detection, FrameDetections, write_detections
from loss_slam_cli.feature_store import FeatureStore
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.input_files import sha256_file
from loss_slam_cli.progress import StageProgress
from loss_slam_cli.frame import Frame
from loss_slam_cli.segment.ground_truth import find_ground_truth, ground_truth_id
from loss_slam_cli.segment.lift import frame_centres
from loss_slam_cli.segment.object_parts import join_parts, part_rules
from loss_slam_cli.segment.presets import apply_preset, region_rules
from loss_slam_cli.segment.resample import resize_nearest
from loss_slam_cli.segment.surface_rules import surface_rules

if TYPE_CHECKING:
    from loss_slam_cli.segment.closed_set import ExternalDetections

CACHE_VERSION = 2  # 2: gt_object_id from ground-truth masks, region GrabCut
OPEN_SET_OUTPUT = "detections.jsonl"
CLOSED_SET_OUTPUT = "detections_closed_set.jsonl"
# Parameters that change an open-set frame's result (the others only choose outputs or the mode).
_OPEN_SET_KEYS = (
    "k_max", "elbow_ratio", "elbow_pick", "train_every", "niter", "nredo", "seed", "threads",
    "saliency_threshold", "erosion_kernel", "grabcut_iterations", "grabcut_roi_margin", "min_area", "drop_border",
)
_CLOSED_SET_KEYS = ("erosion_kernel", "min_score", "max_time_diff")
# The features' and the dataset's stamps of one frame come from the same source: they agree to rounding.
_STAMP_TOLERANCE = 1e-3


class FrameSource(Protocol):
    """What `segment` needs of a dataset: datasets.Sequence satisfies it."""

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> Frame: ...

    @property
    def timestamps(self) -> np.ndarray: ...


@dataclass(frozen=True)
class FrameHooks:
    """Called around each frame, in order: `before(index)` (e.g. wait for its features; False: leave the frame
    out, as a real-time replay does with keyframes it had to skip), `after(detections)`. `in_flight`: how many
    frames may have passed `before` while the oldest of them still waits for its `after` (frames are segmented
    that many at a time, up to [segment] threads): 1 unless the caller can hand over frames that far ahead."""

    before: Callable[[int], bool | None]
    after: Callable[[FrameDetections], None]
    in_flight: int = 1


@dataclass
class SegmentReport:
    path: Path
    mode: str  # open-set | closed-set
    frames: int = 0
    computed: int = 0
    reused: int = 0
    objects: int = 0
    dropped_no_depth: int = 0
    dropped_small: int = 0
    dropped_border: int = 0
    dropped_surface: int = 0  # pieces of floor or wall (segment/surface_rules.py)
    split_masks: int = 0  # masks over several objects and the room, cut (segment/mask_split.py)
    split_parts: int = 0  # the instances they became
    seconds: list[float] = field(default_factory=list)  # wall time of each computed frame

    @property
    def median_seconds(self) -> float:
        return float(np.median(self.seconds)) if self.seconds else 0.0


def run_segment(
    run_dir: str | Path,
    dataset_path: str | Path | None = None,
    dataset_cfg: DatasetConfig | None = None,
    segment_cfg: SegmentConfig | None = None,
    overlays_dir: str | Path | None = None,
    progress: bool = True,
    out: str | Path | None = None,
) -> Path:
    """Segment every frame of RUN (resumable) and return the detections file written."""
    return segment_run(run_dir, dataset_path, dataset_cfg, segment_cfg, overlays_dir, progress, out).path


def segment_run(
    run_dir: str | Path,
    dataset_path: str | Path | None = None,
    dataset_cfg: DatasetConfig | None = None,
    segment_cfg: SegmentConfig | None = None,
    overlays_dir: str | Path | None = None,
    progress: bool = True,
    out: str | Path | None = None,
    sequence: FrameSource | None = None,
    hooks: FrameHooks | None = None,
) -> SegmentReport:
    """`run_segment` with its statistics. `sequence` replaces opening the dataset (tests, callers that hold it);
    `hooks` let a caller stream: wait for a frame's features before it is segmented, take its detections after."""
    run_dir = Path(run_dir)
    cfg = apply_preset(segment_cfg or SegmentConfig())
    dataset_cfg = dataset_cfg or DatasetConfig()
    store = FeatureStore(run_dir)
    closed = bool(cfg.external_detections)
    if closed:
        from loss_slam_cli.segment.closed_set import read_external_detections

        external = read_external_detections(cfg.external_detections, cfg.num_classes)
    manifest = store.read_manifest() if (not closed or store.exists()) else None
    path, dataset_cfg = _resolve_dataset(run_dir, manifest, dataset_path, dataset_cfg)
    if sequence is None:
        from loss_slam_cli.datasets import open_sequence

        sequence = open_sequence(path, dataset_cfg)
    dataset_id = {"path": str(Path(path).resolve()), "format": getattr(sequence, "format", "") or dataset_cfg.format}
    overlays = None if overlays_dir is None else Path(overlays_dir)
    if closed:
        return _closed_set(run_dir, manifest, external, sequence, dataset_id, cfg, overlays, progress, out)
    return _open_set(run_dir, store, manifest, sequence, dataset_id, cfg, overlays, progress, out, hooks)


# --------------------------------------------------------------------------------------------------


def _resolve_dataset(
    run_dir: Path, manifest: dict[str, Any] | None, dataset_path, dataset_cfg: DatasetConfig
) -> tuple[Path, DatasetConfig]:
    if dataset_path is not None:
        return Path(dataset_path), dataset_cfg
    recorded = (manifest or {}).get("dataset") or {}
    if not recorded.get("path"):
        raise UsageError(f"{run_dir}: give the DATASET: the feature-store manifest records none")
    if dataset_cfg.format == "auto" and recorded.get("format"):
        dataset_cfg = dataclasses.replace(dataset_cfg, format=str(recorded["format"]))
    return Path(recorded["path"]), dataset_cfg


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


class _FrameCache:
    """RUN/segments/<mode>/frame_XXXXXX.json: one frame's detections and summary, under its key."""

    def __init__(self, root: Path):
        self.root = root

    def path(self, index: int) -> Path:
        return self.root / f"frame_{index:06d}.json"

    def load(self, index: int, key: str) -> tuple[FrameDetections, dict[str, Any]] | None:
        try:
            d = json.loads(self.path(index).read_text(encoding="utf-8"))
            if d.get("cache_version") != CACHE_VERSION or d.get("key") != key:
                return None
            f = d["frame"]
            fd = FrameDetections(
                frame_index=int(f["frame_index"]),
                timestamp=float(f["timestamp"]),
                objects=[Detection.from_json(o) for o in f["objects"]],
                image_size=(int(f["image_size"][0]), int(f["image_size"][1])),
                dropped_no_depth=int(f["dropped_no_depth"]),
            )
            return fd, dict(d.get("summary", {}))
        except (OSError, ValueError, KeyError, TypeError, IndexError):
            return None  # missing or damaged: redo the frame

    def save(self, index: int, key: str, fd: FrameDetections, summary: dict[str, Any]) -> None:
        doc = {"cache_version": CACHE_VERSION, "key": key, "frame": fd.to_json(), "summary": summary}
        write_text_atomic(self.path(index), json.dumps(doc, separators=(",", ":")) + "\n")


def _segment_frames(
    report: SegmentReport,
    indices: list[int],
    label: str,
    progress: bool,
    cache: _FrameCache,
    key_of: Callable[[int], str],
    outputs_of: Callable[[int], list[Path]],
    compute: Callable[[int, Frame], tuple[FrameDetections, dict[str, Any]]],
    read: Callable[[int], Frame],
    hooks: FrameHooks | None = None,
    finish: Callable[[FrameDetections], FrameDetections] | None = None,
    in_flight: int = 1,
) -> list[FrameDetections]:
    """Each frame from the cache when its key matches and its extra outputs exist, else read (here, in order: a
    dataset reader is not shared between threads) and computed and cached. Up to `in_flight` frames are computed
    at once on threads; every frame is cached, finished and handed to `hooks.after` in order, and is the same
    whatever `in_flight` (its computation depends on nothing but its inputs). Until one frame has been handed over,
    one is computed at a time: a frame beside the first would take half the cores from the result a streamed run
    shows first. `compute` returns the frame's
    detections and a summary whose "seconds" is its segmentation time; `finish` (cheap, deterministic) turns a
    cached or computed frame into its final detections."""
    results: dict[int, FrameDetections] = {}
    pending: deque[tuple[int, str, Future | None, tuple[FrameDetections, dict[str, Any]] | None]] = deque()
    with StageProgress(label, total=len(indices), unit="keyframes", enabled=progress) as bar, \
            ThreadPoolExecutor(max(1, in_flight), thread_name_prefix="loss-slam-segment") as pool:

        def hand_over_oldest() -> None:
            index, key, future, cached = pending.popleft()
            if future is None:
                fd, summary = cached
                report.reused += 1
            else:
                fd, summary = future.result()
                cache.save(index, key, fd, summary)
                fd = _as_cached(fd)
                report.computed += 1
                report.seconds.append(float(summary["seconds"]))
            _tally(report, summary)
            if finish is not None:
                fd = finish(fd)
            results[index] = fd
            if hooks is not None:
                hooks.after(fd)
            bar.advance(1, note=f"{len(fd.objects)} objects")

        try:
            for index in indices:
                if hooks is not None and hooks.before(index) is False:
                    bar.advance(1, note="skipped")
                    continue
                key = key_of(index)
                cached = cache.load(index, key)
                if cached is not None and all(p.is_file() for p in outputs_of(index)):
                    pending.append((index, key, None, cached))
                else:
                    pending.append((index, key, pool.submit(compute, index, read(index)), None))
                at_once = max(1, in_flight) if results else 1
                while len(pending) >= at_once or (pending and pending[0][2] is None):
                    hand_over_oldest()
            while pending:
                hand_over_oldest()
        except BaseException:
            _cache_what_finishes(pending, cache)  # an interrupted run keeps every frame it computed
            raise
    frames = [results[i] for i in indices if i in results]
    report.frames = len(frames)
    report.objects = sum(len(f.objects) for f in frames)
    report.dropped_no_depth = sum(f.dropped_no_depth for f in frames)
    return frames


def _cache_what_finishes(pending, cache: _FrameCache) -> None:
    for index, key, future, _ in pending:
        if future is None or future.cancel():  # cancel(): True where it had not started
            continue
        try:
            fd, summary = future.result()
        except Exception:  # noqa: BLE001 - the error that stopped the run is the one raised
            continue
        cache.save(index, key, fd, summary)


def _tally(report: SegmentReport, summary: dict[str, Any]) -> None:
    report.dropped_small += int(summary.get("dropped_small", 0))
    report.dropped_border += int(summary.get("dropped_border", 0))
    report.dropped_surface += int(summary.get("dropped_surface", 0))
    report.split_masks += int(summary.get("split_masks", 0))
    report.split_parts += int(summary.get("split_parts", 0))


def _as_cached(fd: FrameDetections) -> FrameDetections:
    """The frame as a rerun reads it back from the cache (numbers rounded as stored), so that `finish` gives a
    resumed run the same bytes as a fresh one."""
    objects = [Detection.from_json(d.to_json()) for d in fd.objects]
    return dataclasses.replace(fd, objects=objects)


def _frame(sequence: FrameSource, index: int) -> Frame:
    if not 0 <= index < len(sequence):
        raise InputError(None, f"frame {index} is not in the dataset ({len(sequence)} frames): wrong DATASET?")
    return sequence[index]


def _label_image(masks: list[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """uint16 image: 0 = no object, j + 1 = detection j (a later one wins where masks overlap)."""
    out = np.zeros(shape, np.uint16)
    for j, m in enumerate(masks):
        out[resize_nearest(m, shape)] = j + 1
    return out


def _check_stamp(store_path: Path, feature_stamp: float, frame: Frame, index: int) -> None:
    if abs(feature_stamp - frame.timestamp) > _STAMP_TOLERANCE:
        raise InputError(
            store_path,
            f"features are for t = {feature_stamp:.6f} but dataset frame {index} is at t = {frame.timestamp:.6f} "
            "(features extracted from another dataset?)",
        )


def _open_set(
    run_dir: Path, store: FeatureStore, manifest: dict[str, Any] | None, sequence: FrameSource,
    dataset_id: dict[str, str], cfg: SegmentConfig, overlays: Path | None, progress: bool, out,
    hooks: FrameHooks | None = None,
) -> SegmentReport:
    from loss_slam_cli.segment.open_set import segment_frame
    from loss_slam_cli.segment.overlays import open_set_overlay, write_png

    manifest = manifest or {}
    indices = [int(i) for i in manifest.get("frames", store.indices())]
    if not indices:
        raise InputError(store.root, "the feature store holds no frames")
    params = {k: getattr(cfg, k) for k in _OPEN_SET_KEYS}
    params["preset"] = cfg.preset  # a preset also sets rules that are not options (segment/presets.py)
    params["region_rules"] = dataclasses.asdict(region_rules(cfg.preset))  # so a change of them recomputes
    surface = surface_rules(cfg.preset)
    params["surface_rules"] = None if surface is None else dataclasses.asdict(surface)
    if cfg.train_min:  # only when set: off, the key of every frame cached before the option existed
        params["train_min"] = cfg.train_min
    if cfg.device != "cpu":  # a GPU k-means' centroids differ from faiss' in the last digits
        params["device"] = cfg.device
    truth = find_ground_truth(dataset_id["path"])
    params["ground_truth_masks"] = truth.digest if truth is not None else None
    masks_dir = run_dir / "masks"
    report = SegmentReport(path=Path(out) if out else run_dir / OPEN_SET_OUTPUT, mode="open-set")

    def key_of(index: int) -> str:
        feature_file = store.frame_path(index)
        if not feature_file.is_file():
            raise InputError(feature_file, "missing feature file (run `loss-slam extract` again)")
        return _digest({"v": CACHE_VERSION, "params": params, "features": sha256_file(feature_file), "dataset": dataset_id})

    def outputs_of(index: int) -> list[Path]:
        return _extra_outputs(index, overlays, masks_dir if cfg.save_masks else None)

    def compute(index: int, frame: Frame) -> tuple[FrameDetections, dict[str, Any]]:
        features = store.read(index)
        _check_stamp(store.frame_path(index), features.timestamp, frame, index)
        t0 = time.perf_counter()
        dets, debug = segment_frame(frame.rgb, frame.depth, frame.K, features, cfg)
        seconds = time.perf_counter() - t0
        h, w = frame.rgb.shape[:2]
        if truth is not None:
            _attach_ground_truth(dets, debug, truth.at(frame.timestamp, _STAMP_TOLERANCE))
        if overlays is not None:
            write_png(overlays / _png_name(index), open_set_overlay(debug, dets))
        if cfg.save_masks:
            kept = [inst.mask for inst, ok in zip(debug.instances, debug.lifted) if ok]
            write_png(masks_dir / _png_name(index), _label_image(kept, (h, w)))
        fd = FrameDetections(index, frame.timestamp, dets, (w, h), debug.dropped_no_depth)
        return fd, {**debug.summary(), "seconds": round(seconds, 6)}

    cache = _FrameCache(run_dir / "segments" / "open-set")
    frames = _segment_frames(report, indices, "segment", progress, cache, key_of, outputs_of, compute,
                             lambda index: _frame(sequence, index), hooks,
                             finish=_object_detections(cfg.preset, cfg.centre_points, sequence, indices[0]),
                             in_flight=min(cfg.threads, hooks.in_flight if hooks is not None else cfg.threads))
    latent_dim = next((len(o.latent) for f in frames for o in f.objects), 0)
    if latent_dim == 0:
        latent_dim = int(store.read(frames[0].frame_index if frames else indices[0]).descriptors.shape[-1])
    write_detections(
        report.path, frames, latent_dim, "segment",
        encoder=manifest.get("encoder"), segment=dataclasses.asdict(cfg), dataset=dataset_id,
        loss_slam_version=__version__,
    )
    return report


def _object_detections(
    preset: str, centre: bool, sequence: FrameSource, first: int
) -> Callable[[FrameDetections], FrameDetections] | None:
    """A frame's final detections from its cached ones: the parts of one object joined, then, with `centre`
    ([segment] centre_points), each point moved from the visible surface to its object's estimated centre
    (segment/lift.py). The `authors` preset does neither. Both are cheap and need no mask, so the per-frame
    cache stays valid."""
    parts = part_rules(preset)
    if parts is None:
        return None
    if not centre:
        return lambda fd: join_parts(fd, parts)[0]
    focal: list[float] = []

    def finish(fd: FrameDetections) -> FrameDetections:
        if not focal:  # the colour camera's fx, from the dataset (one frame read only if it names no K)
            K = getattr(sequence, "K", None)
            focal.append(float((K if K is not None else _frame(sequence, first).K)[0, 0]))
        return frame_centres(join_parts(fd, parts)[0], focal[0])

    return finish


def _attach_ground_truth(dets: list[Detection], debug: Any, truth: np.ndarray | None) -> None:
    """Each detection's gt_object_id from the frame's ground-truth instance mask (none without a mask)."""
    if truth is None:
        return
    kept = [inst.mask for inst, ok in zip(debug.instances, debug.lifted) if ok]
    for det, mask in zip(dets, kept):
        det.gt_object_id = ground_truth_id(mask, truth)


def _closed_set(
    run_dir: Path, manifest: dict[str, Any] | None, ext: "ExternalDetections", sequence: FrameSource,
    dataset_id: dict[str, str], cfg: SegmentConfig, overlays: Path | None, progress: bool, out,
) -> SegmentReport:
    from loss_slam_cli.segment.closed_set import closed_set_frame, match_frames
    from loss_slam_cli.segment.overlays import closed_set_overlay, write_png

    by_frame = match_frames(ext, sequence.timestamps, cfg.max_time_diff)
    indices = [int(i) for i in manifest["frames"]] if manifest and "frames" in manifest else sorted(by_frame)
    params = {k: getattr(cfg, k) for k in _CLOSED_SET_KEYS}
    file_key = {"v": CACHE_VERSION, "params": params, "num_classes": ext.num_classes,
                "file": sha256_file(ext.path), "dataset": dataset_id}
    masks_dir = run_dir / "masks_closed_set"
    report = SegmentReport(path=Path(out) if out else run_dir / CLOSED_SET_OUTPUT, mode="closed-set")

    def outputs_of(index: int) -> list[Path]:
        return _extra_outputs(index, overlays, masks_dir if cfg.save_masks else None)

    def compute(index: int, frame: Frame) -> tuple[FrameDetections, dict[str, Any]]:
        h, w = frame.rgb.shape[:2]
        t0 = time.perf_counter()
        dets, masks, dropped = closed_set_frame(
            by_frame.get(index), (h, w), frame.depth, frame.K, ext, cfg.erosion_kernel, cfg.min_score
        )
        seconds = time.perf_counter() - t0
        if overlays is not None:
            write_png(overlays / _png_name(index), closed_set_overlay(frame.rgb, masks, dets, ext.class_names))
        if cfg.save_masks:
            write_png(masks_dir / _png_name(index), _label_image(masks, (h, w)))
        return FrameDetections(index, frame.timestamp, dets, (w, h), dropped), {"seconds": round(seconds, 6)}

    cache = _FrameCache(run_dir / "segments" / "closed-set")
    frames = _segment_frames(
        report, indices, "closed-set", progress, cache, lambda i: _digest({**file_key, "frame": i}), outputs_of, compute,
        lambda index: _frame(sequence, index),
    )
    write_detections(
        report.path, frames, ext.num_classes, "closed-set",
        external_detections=str(ext.path), class_names=ext.class_names, segment=dataclasses.asdict(cfg),
        dataset=dataset_id, loss_slam_version=__version__,
    )
    return report


def _png_name(index: int) -> str:
    return f"frame_{index:06d}.png"


def _extra_outputs(index: int, overlays: Path | None, masks_dir: Path | None) -> list[Path]:
    return [d / _png_name(index) for d in (overlays, masks_dir) if d is not None]
