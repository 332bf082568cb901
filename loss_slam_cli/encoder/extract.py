"""`extract`: dense features of a sequence's keyframes into the feature store (RUN/features/), resumable.

The manifest is written first (with `complete: false`), then one file per keyframe, each atomically, then the
manifest again with `complete: true`. A second run with the same parameters checks every frame file, keeps
the valid ones and redoes missing or corrupt ones, so an interrupted run resumes where it stopped and ends
with the same files as an uninterrupted one. Keyframes are processed in fixed batches (the i-th batch is
always the same frames), so a redone frame is computed exactly as it was the first time.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterator, Protocol, Sequence

import numpy as np

from loss_slam_cli import __version__
from loss_slam_cli.config import DatasetConfig, ExtractConfig
from loss_slam_cli.encoder.base import Encoder
from loss_slam_cli.feature_store import MANIFEST, FeatureStore, FrameFeatures
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.frame import Frame
from loss_slam_cli.progress import StageProgress

MANIFEST_FORMAT = "loss-slam features"
MANIFEST_VERSION = 1
# What decides the frame files' contents; a stored manifest must agree on these to be resumed.
COMPARED = ("format", "version", "encoder", "dataset", "frames", "timestamps")
RUNTIME_FIELDS = ("weights", "download", "device", "batch_size")  # recorded under `runtime`, not compared


class FrameSource(Protocol):
    """What extraction reads: a `datasets.Sequence`, or anything with the same few members."""

    path: Path
    format: str

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> Frame: ...

    @property
    def timestamps(self) -> np.ndarray: ...


@dataclass
class ExtractResult:
    manifest: dict[str, Any]
    computed: int  # frames encoded in this run
    reused: int  # valid frame files kept from an earlier run
    seconds: float  # wall time spent encoding (loading frames included)

    @property
    def seconds_per_frame(self) -> float | None:
        return self.seconds / self.computed if self.computed else None


def select_keyframes(timestamps: Sequence[float] | np.ndarray, every: int = 0, keyframe_rate: float = 5.0) -> list[int]:
    """Dataset indices of the keyframes: every `every`-th frame, or (every = 0) at most `keyframe_rate` Hz.

    The rate rule takes a frame once a keyframe period has passed since the last one, less half the source's
    median frame period (so 30 Hz gives every 6th frame despite jitter, and dropped frames are skipped over)."""
    t = np.asarray(timestamps, dtype=np.float64)
    if every < 0:
        raise UsageError(f"--every must be >= 0 (0 = {keyframe_rate:g} Hz keyframes), got {every}")
    if every > 0:
        return list(range(0, len(t), every))
    if len(t) == 0 or keyframe_rate <= 0:
        return list(range(len(t)))
    period = 1.0 / keyframe_rate
    source_period = float(np.median(np.diff(t))) if len(t) > 1 else period
    threshold = period - 0.5 * min(source_period, period)
    chosen, last = [0], t[0]
    for i in range(1, len(t)):
        if t[i] - last >= threshold:
            chosen.append(i)
            last = t[i]
    return chosen


def run_extract(
    dataset_path: str | Path,
    run_dir: str | Path,
    dataset_cfg: DatasetConfig,
    extract_cfg: ExtractConfig,
    overwrite: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Features for the keyframes of the dataset at `dataset_path` into RUN/features/; returns the manifest."""
    return extract_dataset(dataset_path, run_dir, dataset_cfg, extract_cfg, overwrite, progress).manifest


def extract_dataset(
    dataset_path: str | Path,
    run_dir: str | Path,
    dataset_cfg: DatasetConfig,
    extract_cfg: ExtractConfig,
    overwrite: bool = False,
    progress: bool = True,
) -> ExtractResult:
    from loss_slam_cli.datasets import open_sequence
    from loss_slam_cli.encoder.registry import build_encoder, resolve_config

    with open_sequence(dataset_path, dataset_cfg) as seq:  # first: a bad path fails before weights are read
        cfg = resolve_config(extract_cfg)
        encoder = build_encoder(extract_cfg)
        return extract_frames(seq, run_dir, encoder, cfg, overwrite=overwrite, progress=progress)


def extract_frames(
    source: FrameSource,
    run_dir: str | Path,
    encoder: Encoder,
    cfg: ExtractConfig,
    overwrite: bool = False,
    progress: bool = True,
) -> ExtractResult:
    """Encode the keyframes of `source` into RUN/features/ (the seam behind `run_extract`)."""
    plan = plan_extraction(source, run_dir, encoder_info(encoder), cfg, overwrite)
    started = time.perf_counter()
    with StageProgress("extract", total=len(plan.frames), unit="keyframes", enabled=progress, done=len(plan.done)) as bar:
        for batch in plan.batches_to_do():
            loaded = [source[i] for i in batch]  # the whole batch, so every frame is computed in its usual company
            bar.advance(plan.write_batch(batch, encode_images(encoder, [f.rgb for f in loaded])))
    return plan.finish(time.perf_counter() - started)


@dataclass
class EncoderInfo:
    """What the manifest records of an encoder (an encoder in another process sends this back)."""

    name: str
    description: dict[str, Any]
    weights_origin: Any  # None: the manifest records the configured weights path


def encoder_info(encoder: Encoder) -> EncoderInfo:
    return EncoderInfo(encoder.name, encoder.describe(), getattr(encoder, "weights_origin", None))


@dataclass
class ExtractionPlan:
    """A prepared feature store: the manifest written (`complete: false`), the keyframes, those already done."""

    store: FeatureStore
    manifest: dict[str, Any]
    frames: list[int]
    done: set[int]
    batch_size: int
    computed: int = 0

    def batches_to_do(self) -> Iterator[list[int]]:
        """The fixed batches (the i-th batch is always the same frames) that hold a frame still to encode."""
        for batch in _batches(self.frames, self.batch_size):
            if any(i not in self.done for i in batch):
                yield batch

    def write_batch(self, batch: list[int], features: Sequence[Any]) -> int:
        """Write the batch's frames not yet done (one file each, atomically); returns how many."""
        stamp_of = dict(zip(self.manifest["frames"], self.manifest["timestamps"]))
        written = 0
        for i, f in zip(batch, features):
            if i in self.done:
                continue
            self.store.write(FrameFeatures(
                frame_index=i, timestamp=stamp_of[i], descriptors=f.descriptors, saliency=f.saliency,
                load_shape=tuple(f.load_shape), patch_size=f.patch_size, stride=f.stride,
            ))
            written += 1
        self.computed += written
        return written

    def finish(self, seconds: float) -> ExtractResult:
        self.manifest["complete"] = True
        self.store.write_manifest(self.manifest)
        return ExtractResult(self.manifest, self.computed, len(self.done), seconds)


def plan_extraction(
    source: FrameSource, run_dir: str | Path, info: EncoderInfo, cfg: ExtractConfig, overwrite: bool = False
) -> ExtractionPlan:
    if cfg.batch_size < 1:
        raise UsageError(f"--batch-size must be >= 1, got {cfg.batch_size}")
    store = FeatureStore(run_dir)
    timestamps = np.asarray(source.timestamps, dtype=np.float64)
    frames = select_keyframes(timestamps, cfg.every, cfg.keyframe_rate)
    manifest = build_manifest(source, info, cfg, frames, [float(timestamps[i]) for i in frames])
    _prepare_store(store, manifest, overwrite)
    store.write_manifest(manifest)
    stamp_of = dict(zip(manifest["frames"], manifest["timestamps"]))
    done = {i for i in frames if _is_done(store, i, stamp_of[i])}
    return ExtractionPlan(store, manifest, frames, done, cfg.batch_size)


def build_manifest(
    source: FrameSource, info: EncoderInfo, cfg: ExtractConfig, frames: list[int], timestamps: list[float]
) -> dict[str, Any]:
    parameters = asdict(cfg)
    runtime = {name: parameters.pop(name) for name in RUNTIME_FIELDS}
    runtime["weights"] = info.weights_origin if info.weights_origin is not None else {"path": cfg.weights}
    torch = sys.modules.get("torch")  # loaded by the encoders that run on it, never just for this record
    if torch is not None:
        runtime.update(torch=torch.__version__, threads=torch.get_num_threads())
    description = {"name": info.name, **info.description}  # every encoder's manifest names it
    return {
        "format": MANIFEST_FORMAT,
        "version": MANIFEST_VERSION,
        "package_version": __version__,
        "encoder": description,
        "weights_sha256": description.get("weights_sha256", ""),
        "parameters": parameters,
        "dataset": {"path": str(Path(source.path).resolve()), "format": source.format, "frames": len(source)},
        "frames": frames,
        "timestamps": timestamps,
        "runtime": runtime,
        "complete": False,
    }


def _prepare_store(store: FeatureStore, manifest: dict[str, Any], overwrite: bool) -> None:
    """Refuse to mix features made with other parameters into a store, unless told to replace them."""
    path = store.root / MANIFEST
    for stale in store.root.glob(".*.tmp"):  # temp files of a killed run's atomic writes
        stale.unlink(missing_ok=True)
    leftovers = store.indices()
    if store.exists():
        try:
            stored = store.read_manifest()
        except InputError:
            if not overwrite:
                raise
            stored = None
        if stored is not None and not overwrite:
            differences = _differences({k: stored.get(k) for k in COMPARED}, {k: manifest[k] for k in COMPARED})
            if differences:
                raise InputError(
                    path, f"feature store made with other parameters ({differences}); pass --overwrite to replace it"
                )
            return
    elif leftovers and not overwrite:
        raise InputError(store.root, f"{len(leftovers)} frame files but no {MANIFEST}; pass --overwrite to replace them")
    for i in leftovers:
        store.frame_path(i).unlink(missing_ok=True)


def _differences(stored: dict[str, Any], asked: dict[str, Any], shown: int = 3) -> str:
    a, b = _flatten(stored), _flatten(asked)
    keys = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    text = [f"{k}: stored {_short(a.get(k))}, asked {_short(b.get(k))}" for k in keys[:shown]]
    return "; ".join(text) + (f"; +{len(keys) - shown} more" if len(keys) > shown else "")


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): value}


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:37]}..."


def _is_done(store: FeatureStore, index: int, timestamp: float) -> bool:
    """A frame file that loads, is intact (zip CRC) and belongs to this keyframe."""
    try:
        f = store.read(index)
    except InputError:
        return False
    return f.frame_index == index and f.timestamp == timestamp


def encode_images(encoder: Encoder, images: list[np.ndarray]) -> list[Any]:
    """One batch through the encoder (its batched path where it has one)."""
    batch_fn = getattr(encoder, "features_batch", None)
    if batch_fn is not None:
        return batch_fn(images)
    return [encoder.features(rgb) for rgb in images]


def _batches(frames: list[int], size: int) -> Iterator[list[int]]:
    for start in range(0, len(frames), size):
        yield frames[start : start + size]
