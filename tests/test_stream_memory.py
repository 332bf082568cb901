"""A streamed run keeps no past keyframe's image or features: what is alive at any keyframe is bounded by the
stream's look-ahead, not by the length of the recording (bench/stream_memory.py measures the RSS)."""

from __future__ import annotations

import gc
import weakref
from typing import Any

import numpy as np
import pytest

from loss_slam_cli.config import Config, ExtractConfig, SegmentConfig, SimConfig, SlamConfig
from loss_slam_cli.datasets import open_sequence
from loss_slam_cli.encoder.base import DenseFeatures
from loss_slam_cli.feature_store import FrameFeatures
from loss_slam_cli.pipeline.layout import RunLayout
from loss_slam_cli.pipeline.realtime import RealtimeOptions
from loss_slam_cli.pipeline.slam_run import focal_from_header, slam_params
from loss_slam_cli.pipeline.stream import AHEAD, stream_front_and_back_end
from loss_slam_cli.segment.presets import apply_preset
from loss_slam_cli.sim.generate import generate

KEYFRAMES = 24
CFG = Config(
    extract=ExtractConfig(encoder="classic", preset="fast", load_size=64),
    segment=SegmentConfig(preset="fast", k_max=6, nredo=1, min_area=40),
    slam=SlamConfig(odometry="noisy-gt:2", map_png=False),
)


class Watched:
    """A sequence whose every frame served is watched through weak references (its images are not kept here)."""

    def __init__(self, sequence: Any):
        self._sequence = sequence
        self.images: list[weakref.ref] = []

    def __len__(self) -> int:
        return len(self._sequence)

    def __getitem__(self, index: int):
        frame = self._sequence[index]
        self.images += [weakref.ref(frame.rgb), weakref.ref(frame.depth)]
        return frame

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sequence, name)

    def alive(self) -> int:
        return sum(r() is not None for r in self.images) // 2


def live(*types: type) -> int:
    return sum(1 for obj in gc.get_objects() if type(obj) in types)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    out = tmp_path_factory.mktemp("world") / "room"
    generate(out, SimConfig(seed=9131, frames=KEYFRAMES, width=64, height=48, objects=10))
    return out


@pytest.mark.parametrize("realtime", [None, RealtimeOptions(rate=20.0)], ids=["stream", "realtime"])
def test_past_keyframes_images_and_features_are_not_kept(world, tmp_path, realtime):
    seen: list[tuple[int, int]] = []
    with open_sequence(world, CFG.dataset) as seq:
        watched = Watched(seq)
        focal = focal_from_header(CFG.slam, {}, seq.K)

        def on_keyframe(estimate) -> None:
            gc.collect()
            seen.append((watched.alive(), live(FrameFeatures, DenseFeatures)))

        out = stream_front_and_back_end(RunLayout(tmp_path / "run"), watched, CFG,
                                        lambda manifest: slam_params(CFG.slam, focal, {"encoder": manifest.get("encoder")}),
                                        False, on_keyframe, False, realtime)
    estimated = len(out.result.trajectory.timestamps)
    assert len(seen) == estimated and (estimated == KEYFRAMES if realtime is None else 2 <= estimated <= KEYFRAMES)
    assert len(watched.images) // 2 >= estimated  # every keyframe was read (a skipped one too)
    images, features = np.array(seen).T
    # the one in the back end, the look-ahead of the worker (one batch beyond AHEAD), the one being read
    assert images.max() <= AHEAD + CFG.extract.batch_size + 2, images
    # the frames being segmented (up to [segment] threads: 2 in `fast`) and the worker's newest; none of the past
    # ones (the real-time replay segments one at a time)
    in_flight = apply_preset(CFG.segment).threads if realtime is None else 1
    assert features.max() <= in_flight + 1, features
    del out
    gc.collect()
    assert watched.alive() == 0



def test_the_worker_waits_beside_the_first_keyframe_then_runs_ahead():
    """Until the first keyframe is released (segmented, given to the back end) the worker reads no other, so the
    first estimate has the cores; then it holds up to AHEAD beyond the one being segmented."""
    import threading
    import time

    from loss_slam_cli.pipeline.stream import FrameHandoff

    handoff = FrameHandoff(list(range(20)), AHEAD)
    read: list[int] = []

    def worker():
        try:
            for i in range(20):
                handoff.wait_for_room(1)
                read.append(i)  # where the worker reads and encodes keyframe i
                handoff.put(i, f"frame {i}", 1)
        except Exception:  # stop(): the worker's way out
            pass

    def settled(n: int) -> list[int]:
        deadline = time.monotonic() + 5
        while len(read) < n and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.2)  # and nothing more comes
        return list(read)

    thread = threading.Thread(target=worker, daemon=True)
    thread.start()
    assert settled(1) == [0]  # the first keyframe alone
    handoff.release(0)
    assert settled(AHEAD + 2) == list(range(AHEAD + 2))  # 1 .. AHEAD + 1 held
    handoff.release(1)
    assert settled(AHEAD + 3) == list(range(AHEAD + 3))
    handoff.stop()
    thread.join(5)
    assert not thread.is_alive()
