"""Streaming slam: keyframes flow read -> encode -> segment -> back end, the stages overlapped.

A worker thread reads each keyframe batch and encodes it (torch releases the GIL while it computes) into the
feature store; this thread takes each keyframe as soon as its features are written, segments it (up to
[segment] threads keyframes at once, on threads: faiss and OpenCV release the GIL) and feeds it, in order, to the
incremental back end, so the first estimate comes after the first keyframe, not after the whole front end,
and the time per keyframe approaches the slowest stage instead of the sum. The worker runs at most a few
frames ahead (memory stays flat). Only the worker touches the dataset reader.

Every stage keeps its own files and caches (RUN/features, RUN/segments, detections.jsonl), so the outputs are
the batch run's, byte for byte, and an interrupted run resumes like a batch one. trajectory.tum is written as a
snapshot every `snapshot_every` keyframes (report.json, written last, is what says a run is finished).

With `realtime` (realtime.py) a player thread offers the keyframes at the recording's pace to a slot of one or
two; the worker encodes what it takes from there, one keyframe at a time, and the frames the slot let go are
left out of segmentation and the back end.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from loss_slam_cli.config import Config
from loss_slam_cli.detections import DetectionsFile, FrameDetections, as_written, keep_within_range, read_detections, within_range
from loss_slam_cli.errors import InputError
from loss_slam_cli.feature_store import FeatureStore
from loss_slam_cli.frame import Frame
from loss_slam_cli.pipeline import preflight
from loss_slam_cli.pipeline.backend_loop import backend_label, odometry_noise
from loss_slam_cli.pipeline.front_end import run_segment_stage
from loss_slam_cli.pipeline.layout import RunLayout
from loss_slam_cli.pipeline.realtime import NewestSlot, RealtimeOptions, Replay
from loss_slam_cli.progress import StageProgress
from loss_slam_cli.slam.backend import Backend, KeyframeEstimate, SlamResult
from loss_slam_cli.trajectory import write_tum

AHEAD = 4  # frames the worker may hold beyond the batch being segmented
SNAPSHOT_EVERY = 25  # keyframes between trajectory.tum snapshots


class _Stopped(Exception):
    """The consumer gave up: the worker leaves quietly."""


class FrameHandoff:
    """Keyframes read (and their features written) by the worker, taken by segmentation in order. Until the first
    keyframe is released (segmented and given to the back end) the worker holds no other: the first estimate, what
    a streamed run shows first, then has the cores to itself."""

    def __init__(self, sequence: Any, ahead: int):
        self._sequence = sequence
        self._ahead = ahead
        self._released_any = False
        self._frames: dict[int, Frame] = {}
        self._ready: set[int] = set()
        self._skipped: set[int] = set()
        self._cv = threading.Condition()
        self._error: BaseException | None = None
        self._stopped = False

    # the worker's side
    def _wait_for_fewer_than(self, limit: int) -> None:
        """Under self._cv: until fewer than `limit` keyframes are held (or the stream is stopped: _Stopped)."""
        while len(self._frames) >= limit and not self._stopped:
            self._cv.wait()
        if self._stopped:
            raise _Stopped

    def wait_for_room(self, batch_size: int) -> None:
        """Before the next batch is read and encoded: until it fits beside the `ahead` keyframes held (beside none
        before the first is released)."""
        with self._cv:
            self._wait_for_fewer_than((self._ahead if self._released_any else 0) + batch_size)

    def put(self, index: int, frame: Frame, batch_size: int) -> None:
        with self._cv:
            self._wait_for_fewer_than(self._ahead + batch_size)
            self._frames[index] = frame
            self._ready.add(index)
            self._cv.notify_all()

    def skip(self, index: int) -> None:
        """A keyframe that will never come (a real-time replay let it go)."""
        with self._cv:
            self._skipped.add(index)
            self._cv.notify_all()

    def fail(self, exc: BaseException) -> None:
        with self._cv:
            self._error = exc
            self._cv.notify_all()

    # segmentation's side
    def wait_for(self, index: int) -> bool:
        """True once the keyframe is here, False if it was skipped."""
        with self._cv:
            while index not in self._ready and index not in self._skipped and self._error is None:
                self._cv.wait()
            if self._error is not None:
                raise self._error
            return index in self._ready

    def release(self, index: int) -> None:
        with self._cv:
            self._frames.pop(index, None)
            self._released_any = True
            self._cv.notify_all()

    def stop(self) -> None:
        with self._cv:
            self._stopped = True
            self._cv.notify_all()

    def __len__(self) -> int:
        return len(self._sequence)

    def __getitem__(self, index: int) -> Frame:
        self.wait_for(index)
        return self._frames[index]

    def __getattr__(self, name: str) -> Any:  # path, format, timestamps, K, ...: the sequence's own
        return getattr(self._sequence, name)


def _encode_all(plan: Any, encoder: Any, sequence: Any, handoff: FrameHandoff) -> None:
    """The worker: every keyframe batch read, encoded where not done yet, handed over."""
    from loss_slam_cli.encoder.extract import encode_images

    try:
        for start in range(0, len(plan.frames), plan.batch_size):
            batch = plan.frames[start : start + plan.batch_size]
            handoff.wait_for_room(len(batch))
            loaded = [sequence[i] for i in batch]  # the whole batch, so every frame is computed in its usual company
            if any(i not in plan.done for i in batch):
                plan.write_batch(batch, encode_images(encoder, [f.rgb for f in loaded]))
            for i, frame in zip(batch, loaded):
                handoff.put(i, frame, plan.batch_size)
    except _Stopped:
        return
    except BaseException as exc:  # handed to the consumer, which raises it in the main thread
        handoff.fail(exc)


def _encode_offered(plan: Any, encoder: Any, slot: NewestSlot, handoff: FrameHandoff) -> None:
    """The real-time worker: each keyframe taken from the player's slot encoded (where not done yet), handed over."""
    from loss_slam_cli.encoder.extract import encode_images

    try:
        while (item := slot.take()) is not None:
            index, frame = item
            if index not in plan.done:
                plan.write_batch([index], encode_images(encoder, [frame.rgb]))
            handoff.put(index, frame, 1)
    except _Stopped:
        return
    except BaseException as exc:
        handoff.fail(exc)


def _play(replay: Replay, frames: list[int], sequence: Any, slot: NewestSlot, handoff: FrameHandoff) -> None:
    try:
        replay.play(frames, sequence.__getitem__, slot, handoff.skip)
    except BaseException as exc:  # a frame that cannot be read ends the run, in the main thread
        handoff.fail(exc)


class StreamedBackEnd:
    """The back end fed each keyframe as segmentation finishes it (segment.run.FrameHooks)."""

    def __init__(self, layout: RunLayout, keyframes: list[int], odometry: Any, params: Any, max_depth: float,
                 handoff: FrameHandoff, bar: StageProgress, on_keyframe: Callable[[KeyframeEstimate], None] | None,
                 snapshot_every: int = SNAPSHOT_EVERY):
        self.layout, self.odometry, self.params, self.max_depth = layout, odometry, params, max_depth
        self.position = {index: k for k, index in enumerate(keyframes)}
        self.handoff, self.bar, self.on_keyframe, self.snapshot_every = handoff, bar, on_keyframe, snapshot_every
        self.backend: Backend | None = None
        self.skipped: list[int] = []
        self.replay: Replay | None = None  # told of each estimate, for the lag

    def before(self, index: int) -> bool:
        if not self.handoff.wait_for(index):
            self.bar.advance(1, note="skipped (real time)")
            return False
        if self.backend is None:  # the latents are cluster centroids of the descriptors: the same size
            latent_dim = int(FeatureStore(self.layout.root).read(index).descriptors.shape[-1])
            self.backend = Backend(self.params, latent_dim, odometry_noise(self.odometry))

    def after(self, frame: FrameDetections) -> None:
        self.handoff.release(frame.frame_index)
        k = self.position[frame.frame_index]
        if not self.odometry.valid[k]:
            self.skipped.append(k)
            self.bar.advance(1)
            return
        objects = within_range(as_written(frame).objects, self.max_depth)  # what the batch run reads
        estimate = self.backend.add_keyframe(frame.timestamp, self.odometry.poses[k], objects, frame.frame_index)
        if self.replay is not None:
            self.replay.estimate_made(frame.frame_index)
        if self.on_keyframe is not None:
            self.on_keyframe(estimate)
        x, y, z = estimate.pose[:3, 3]
        self.bar.advance(1, note=f"t={frame.timestamp:.2f} at ({x:+.2f}, {y:+.2f}, {z:+.2f}), {estimate.landmarks} landmarks")
        if self.snapshot_every > 0 and len(self.backend) % self.snapshot_every == 0:
            write_tum(self.layout.trajectory, self.backend.current_trajectory(),
                      header="loss-slam slam: snapshot of a run in progress (report.json is written when it ends)")

    def finish(self) -> SlamResult:
        if self.backend is None or not len(self.backend):
            raise InputError(self.layout.root, "no keyframe reached the back end")
        result = self.backend.finish()
        result.skipped_keyframes = self.skipped
        return result


@dataclass
class StreamOutcome:
    detections_path: Path
    detections: DetectionsFile
    odometry: Any
    params: Any
    result: SlamResult
    seconds: float
    realtime: dict[str, Any] | None = None  # realtime.Replay.summary() of a real-time replay


def stream_front_and_back_end(
    layout: RunLayout, sequence: Any, cfg: Config, params_for: Callable[[dict], Any], progress: bool,
    on_keyframe: Callable[[KeyframeEstimate], None] | None, overwrite: bool, realtime: RealtimeOptions | None = None,
) -> StreamOutcome:
    """Extract, segment and the back end over an open sequence, overlapped; with `realtime`, the keyframes
    offered at the recording's pace and skipped when the pipeline is behind. `params_for(feature_manifest)`
    gives the back end's parameters."""
    from loss_slam_cli.encoder.extract import encoder_info, plan_extraction
    from loss_slam_cli.encoder.registry import build_encoder, resolve_config
    from loss_slam_cli.odometry import resolve_keyframe_odometry
    from loss_slam_cli.segment.run import FrameHooks

    t0 = time.perf_counter()
    resolved = resolve_config(cfg.extract)
    if realtime is not None:  # one keyframe at a time, as they come (what the manifest then records)
        resolved = replace(resolved, batch_size=1)
    encoder = build_encoder(cfg.extract)
    plan = plan_extraction(sequence, layout.root, encoder_info(encoder), resolved, overwrite)
    stamps = np.asarray(plan.manifest["timestamps"], dtype=float)
    odometry = resolve_keyframe_odometry(sequence, stamps, cfg.dataset, cfg.slam)  # every keyframe's: skipped ones compose
    preflight.check_keyframes(odometry, sequence.path)
    params = params_for(plan.manifest)
    handoff = FrameHandoff(sequence, AHEAD if realtime is None else 0)
    replay, threads = None, []
    if realtime is None:
        threads.append(threading.Thread(target=_encode_all, args=(plan, encoder, sequence, handoff), name="loss-slam-encode", daemon=True))
    else:
        replay = Replay(dict(zip(plan.frames, stamps.tolist())), realtime)
        slot: NewestSlot = NewestSlot(realtime.depth, lambda item: replay.dropped(item[0], handoff.skip))
        threads.append(threading.Thread(target=_play, args=(replay, plan.frames, sequence, slot, handoff), name="loss-slam-player", daemon=True))
        threads.append(threading.Thread(target=_encode_offered, args=(plan, encoder, slot, handoff), name="loss-slam-encode", daemon=True))
    label = f"slam {backend_label(params, upper=True)} ({'real time' if realtime else 'streaming'})"
    with StageProgress(label, total=len(plan.frames), unit="keyframes", enabled=progress, line_first=True) as bar:
        back_end = StreamedBackEnd(layout, plan.frames, odometry, params, cfg.dataset.max_depth, handoff, bar, on_keyframe)
        back_end.replay = replay
        for thread in threads:
            thread.start()
        in_flight = AHEAD if realtime is None else 1  # a real-time slot holds one keyframe: nothing to take ahead
        try:
            report = run_segment_stage(layout, handoff, cfg, progress=False, hooks=FrameHooks(back_end.before, back_end.after, in_flight))
        finally:
            handoff.stop()
            if replay is not None:
                replay.stopped.set()
                slot.close()
            for thread in threads:
                thread.join()
    if replay is None or not replay.skipped:  # a replay that skipped leaves the store for a later run to complete
        plan.finish(time.perf_counter() - t0)
    result = back_end.finish()
    detections = read_detections(report.path)
    keep_within_range(detections.frames, cfg.dataset.max_depth)  # beyond --max-depth is no reading, as for the batch run
    return StreamOutcome(report.path, detections, odometry, params, result, time.perf_counter() - t0,
                         None if replay is None else replay.summary())
