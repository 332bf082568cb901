"""Render the keyframes of a drive in order, on one process or several.

Each keyframe's noise comes from its own generator, seeded by (world seed, keyframe index), so any
keyframe can be rendered alone and the output does not depend on how many processes render it.
With workers > 1 a pool of spawned processes renders a few keyframes ahead of the consumer
(results are yielded in keyframe order; at most 2 x workers frames are in flight).
"""

from __future__ import annotations

from collections import deque
from typing import Iterator

import numpy as np

from loss_slam_cli.sim.render import RenderParams, render
from loss_slam_cli.sim.world import World

RenderedView = tuple[np.ndarray, np.ndarray, np.ndarray]  # rgb, depth, instance ids

_STREAM = 0x5C3E  # keeps the render noise apart from the other seeded streams of a world


def keyframe_rng(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng((int(seed), _STREAM, int(index)))


def render_keyframe(world: World, T_world_cam: np.ndarray, K: np.ndarray, width: int, height: int, seed: int,
                    index: int, params: RenderParams) -> RenderedView:
    """Keyframe `index` of world `seed`: the same pixels however and wherever it is rendered."""
    return render(world, T_world_cam, K, width, height, keyframe_rng(seed, index), params)


_job: dict = {}


def _init_worker(job: dict) -> None:
    _job.update(job)


def _render_in_worker(index: int) -> RenderedView:
    j = _job
    return render_keyframe(j["world"], j["poses"][index], j["K"], j["width"], j["height"], j["seed"], index, j["params"])


def render_keyframes(world: World, poses: np.ndarray, K: np.ndarray, width: int, height: int, seed: int,
                     params: RenderParams, workers: int = 1) -> Iterator[RenderedView]:
    """(rgb, depth, ids) for each pose, in order, rendered lazily."""
    if workers <= 1 or len(poses) < 4:
        for i, T in enumerate(poses):
            yield render_keyframe(world, T, K, width, height, seed, i, params)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    job = {"world": world, "poses": np.asarray(poses), "K": K, "width": width, "height": height, "seed": seed,
           "params": params}
    # spawn, not fork: the parent may run threads (a progress bar) whose locks a forked child would inherit
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker,
                             initargs=(job,)) as pool:
        pending: deque = deque()
        next_index = 0
        while next_index < len(poses) or pending:
            while next_index < len(poses) and len(pending) < 2 * workers:
                pending.append(pool.submit(_render_in_worker, next_index))
                next_index += 1
            yield pending.popleft().result()
