"""Render the keyframes of a drive, each with its own noise stream.

Each keyframe's noise comes from its own generator, seeded by (world seed, keyframe index), so any
keyframe can be rendered alone (to check a stored frame, or to render a world in pieces) and gives
the same pixels as in the whole run.
"""

from __future__ import annotations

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


def render_keyframes(world: World, poses: np.ndarray, K: np.ndarray, width: int, height: int, seed: int,
                     params: RenderParams) -> Iterator[RenderedView]:
    """(rgb, depth, ids) for each pose, in order, rendered lazily (one view in memory at a time)."""
    for i, T in enumerate(poses):
        yield render_keyframe(world, T, K, width, height, seed, i, params)
