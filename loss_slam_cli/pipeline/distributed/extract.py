"""`extract --ray`: keyframes encoded by Ray actors, each loading the encoder once (one per GPU with
`--device cuda`, else one per this machine's torch thread count of CPUs), frames sent in chunks of whole batches (so every frame is computed in the
company it has in a serial run), the files written here by the driver - the same store, manifest and bytes
as `encoder.extract.extract_frames`, resumable the same way. Only the driver reads the dataset and writes
the run folder; the workers need the weights file at the same path (or $TORCH_HOME)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

from loss_slam_cli.config import ExtractConfig
from loss_slam_cli.encoder.extract import (
    EncoderInfo, ExtractResult, FrameSource, encode_images, encoder_info, plan_extraction,
)
from loss_slam_cli.errors import LossSlamError
from loss_slam_cli.pipeline.distributed.units import RETRIES, UnitFailure, UnitsFailed
from loss_slam_cli.progress import StageProgress

CHUNK_FRAMES = 16  # frames per actor call: large enough to hide a call's overhead, small enough to balance
IN_FLIGHT = 2  # chunks queued per actor, so an actor never waits for the driver's next one


class EncoderActor:
    """One encoder per worker process, loaded once, computing with `threads` torch threads."""

    def __init__(self, cfg: ExtractConfig, threads: int):
        import torch

        from loss_slam_cli.encoder.registry import build_encoder

        torch.set_num_threads(max(1, threads))
        self.encoder = build_encoder(cfg)

    def info(self) -> EncoderInfo:
        return encoder_info(self.encoder)

    def encode(self, batches: list[list[Any]]) -> list[list[Any]]:
        return [encode_images(self.encoder, images) for images in batches]


@dataclass
class _Chunk:
    batches: list[list[int]]
    tries: int = 0

    @property
    def name(self) -> str:
        return f"frames {self.batches[0][0]}-{self.batches[-1][-1]}"


def extract_on_ray(
    ray: Any, source: FrameSource, run_dir, extract_cfg: ExtractConfig, resolved: ExtractConfig,
    overwrite: bool = False, progress: bool = True, on_ready: Callable[[], None] | None = None,
    chunk_frames: int = CHUNK_FRAMES,
) -> ExtractResult:
    """`extract_cfg` builds the encoder in the actors; `resolved` (registry.resolve_config of it) is what the
    manifest records, as in a serial run. `on_ready()` runs once the first actor holds the encoder."""
    actors = _start_actors(ray, extract_cfg)
    plan = plan_extraction(source, run_dir, _first_info(ray, actors), resolved, overwrite)
    if on_ready is not None:
        on_ready()
    chunks = _chunks(list(plan.batches_to_do()), chunk_frames)
    failures: list[UnitFailure] = []
    started = time.perf_counter()
    with StageProgress("extract", total=len(plan.frames), unit="keyframes", enabled=progress, done=len(plan.done)) as bar:
        pending: dict[Any, tuple[_Chunk, Any]] = {}

        def submit(chunk: _Chunk, actor: Any) -> None:
            images = [[source[i].rgb for i in batch] for batch in chunk.batches]
            chunk.tries += 1
            pending[actor.encode.remote(images)] = (chunk, actor)

        queue = list(chunks)
        for actor in actors * IN_FLIGHT:
            if queue:
                submit(queue.pop(0), actor)
        while pending:
            [ref], _ = ray.wait(list(pending), num_returns=1)
            chunk, actor = pending.pop(ref)
            try:
                encoded = ray.get(ref)
            except ray.exceptions.RayError as exc:
                if chunk.tries <= RETRIES:
                    queue.insert(0, chunk)
                else:
                    failures.append(UnitFailure(chunk.name, _cause(exc)))
            else:
                for batch, features in zip(chunk.batches, encoded):
                    bar.advance(plan.write_batch(batch, features), note=chunk.name)
            if queue:
                submit(queue.pop(0), actor)
    if failures:
        raise UnitsFailed("chunks of keyframes", failures, len(chunks), plan.store.root)
    return plan.finish(time.perf_counter() - started)


def _first_info(ray: Any, actors: list[Any]) -> EncoderInfo:
    """The encoder's description from the first actor; an encoder that cannot be built (missing weights...)
    is the user's one-line error, as in a serial run."""
    try:
        return ray.get(actors[0].info.remote())
    except ray.exceptions.RayError as exc:
        cause = _original(exc)
        if isinstance(cause, LossSlamError):
            raise cause from None
        raise LossSlamError(f"the encoder failed to start on a Ray worker: {_cause(exc)}") from None


def _original(exc: BaseException) -> BaseException:
    """The exception raised in the worker (a task's `cause`, or an actor constructor's)."""
    for attr in ("cause", "creation_task_error"):
        inner = getattr(exc, attr, None)
        if isinstance(inner, BaseException):
            return _original(inner) if inner is not exc else inner
    return exc


def _start_actors(ray: Any, cfg: ExtractConfig) -> list[Any]:
    """One actor per GPU (`--device cuda`), else one per `threads` CPUs, where `threads` is this process's torch
    thread count: torch's CPU results depend on it (a saliency value moved in the last bit with 1 thread
    instead of 2), so each actor computes with the threads a serial run here would, and gets as many CPUs."""
    import torch

    from loss_slam_cli.errors import UsageError

    threads = torch.get_num_threads()
    resources = ray.cluster_resources()
    on_gpu = cfg.device.startswith("cuda")
    if on_gpu:
        count, cpus = int(resources.get("GPU", 0)), 1
        if count < 1:
            raise UsageError("--device cuda --ray: the Ray cluster has no GPU (start its nodes with `ray start --num-gpus N`)")
    else:
        cpus = min(threads, int(resources.get("CPU", 1)))
        count = max(1, int(resources.get("CPU", 1)) // cpus)
    actor = ray.remote(EncoderActor).options(num_cpus=cpus, num_gpus=1 if on_gpu else 0, max_restarts=1, max_task_retries=0)
    return [actor.remote(cfg, threads) for _ in range(count)]


def _chunks(batches: list[list[int]], chunk_frames: int) -> list[_Chunk]:
    chunks: list[_Chunk] = []
    for batch in batches:
        if chunks and sum(map(len, chunks[-1].batches)) + len(batch) <= chunk_frames:
            chunks[-1].batches.append(batch)
        else:
            chunks.append(_Chunk([batch]))
    return chunks


def _cause(exc: BaseException) -> str:
    cause = _original(exc)
    text = str(cause).strip().splitlines()
    return f"{type(cause).__name__}: {text[0]}" if text else type(cause).__name__
