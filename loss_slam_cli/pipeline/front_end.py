"""The front end over an open sequence: extract (encoder/) into RUN/features, then segment (segment/) into
RUN/detections.jsonl. Both stages are resumable: frames already in the run folder are reused."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from loss_slam_cli.config import Config
from loss_slam_cli.feature_store import FeatureStore
from loss_slam_cli.pipeline.layout import RunLayout


def run_extract_stage(
    layout: RunLayout, sequence, cfg: Config, overwrite: bool = False, progress: bool = True,
    on_ready: Callable[[], None] | None = None, ray_address: str | None = None,
):
    """Features of the keyframes of `sequence`; returns encoder.extract.ExtractResult. `on_ready()` runs once the
    encoder and its weights are at hand, before the long work. With `ray_address`, on Ray actors (the same files)."""
    from loss_slam_cli.encoder.extract import extract_frames
    from loss_slam_cli.encoder.registry import build_encoder, resolve_config

    resolved = resolve_config(cfg.extract)
    if ray_address is not None:
        from loss_slam_cli.pipeline.distributed.extract import extract_on_ray
        from loss_slam_cli.pipeline.distributed.session import ray_session

        with ray_session(ray_address) as ray:
            return extract_on_ray(ray, sequence, layout.root, cfg.extract, resolved, overwrite, progress, on_ready)
    encoder = build_encoder(cfg.extract)
    if on_ready is not None:
        on_ready()
    return extract_frames(sequence, layout.root, encoder, resolved, overwrite=overwrite, progress=progress)


def run_segment_stage(layout: RunLayout, sequence, cfg: Config, progress: bool = True, overlays: Path | None = None,
                      out: Path | None = None, hooks=None):
    """Detections of every keyframe in the feature store (or of an external detector's file); returns
    segment.run.SegmentReport."""
    from loss_slam_cli.plausibility import check_same_dataset
    from loss_slam_cli.segment.run import segment_run

    store = FeatureStore(layout.root)
    if store.exists():  # features of another recording must not be paired with this one's depth
        manifest = store.read_manifest()
        check_same_dataset(manifest.get("dataset"), sequence.path, len(sequence), sequence.timestamps,
                           manifest.get("timestamps"), store.root / "manifest.json")
    return segment_run(
        layout.root, sequence.path, cfg.dataset, cfg.segment, overlays_dir=overlays,
        progress=progress, out=out, sequence=sequence, hooks=hooks,
    )


def hand_made_detections(layout: RunLayout) -> bool:
    """RUN/detections.jsonl without a feature store: put there by hand (or by another tool), used as it is."""
    return layout.detections.is_file() and not FeatureStore(layout.root).exists()


def run_front_end(layout: RunLayout, sequence, cfg: Config, progress: bool = True, overwrite: bool = False) -> Path:
    """RUN/detections.jsonl, made by extract + segment where missing. A detections file in RUN without a feature
    store (put there by hand, or by another tool) is used as it is."""
    if hand_made_detections(layout):
        return layout.detections
    run_extract_stage(layout, sequence, cfg, overwrite=overwrite, progress=progress)
    return run_segment_stage(layout, sequence, cfg, progress=progress).path
