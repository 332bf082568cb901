"""Streaming vs batch slam on one unseen sim world: wall time end to end, time to the first estimate, identical outputs.

    python bench/stream.py [--seed 7301] [--frames 60] [--width 320 --height 240] [--out bench/results/stream.json]

Both runs use the default offline encoder and the paper preset, from an empty run folder, in this process; the
machine record (load included) goes into the JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine_info import machine_info  # noqa: E402

from loss_slam_cli.config import Config, ExtractConfig, SimConfig, SlamConfig  # noqa: E402
from loss_slam_cli.pipeline.slam_run import run_slam  # noqa: E402
from loss_slam_cli.sim.generate import generate  # noqa: E402


def one(world: Path, run: Path, stream: bool) -> dict:
    cfg = Config(extract=ExtractConfig(encoder="classic"), slam=SlamConfig(odometry="noisy-gt:2"))
    first: list[float] = []
    t0 = time.perf_counter()
    outcome = run_slam(world, run, cfg, progress=False, stream=stream,
                       on_keyframe=lambda e: first.append(time.perf_counter() - t0) if not first else None)
    wall = time.perf_counter() - t0
    return {"wall_s": round(wall, 2), "first_estimate_s": round(first[0], 2),
            "keyframes": len(outcome.result.trajectory.timestamps),
            "per_keyframe_s": round(wall / len(outcome.result.trajectory.timestamps), 3)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=7301)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "stream.json")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        world = Path(tmp) / "world"
        generate(world, SimConfig(seed=args.seed, frames=args.frames, width=args.width, height=args.height))
        batch = one(world, Path(tmp) / "batch", stream=False)
        stream = one(world, Path(tmp) / "stream", stream=True)
        same = all((Path(tmp) / "batch" / n).read_bytes().replace(b"/batch", b"") ==
                   (Path(tmp) / "stream" / n).read_bytes().replace(b"/stream", b"")
                   for n in ("trajectory.tum", "landmarks.json"))
    doc = {"world": {"seed": args.seed, "frames": args.frames, "size": [args.width, args.height]},
           "batch": batch, "stream": stream, "stream_over_batch_wall": round(stream["wall_s"] / batch["wall_s"], 3),
           "identical_outputs": same, "machine": machine_info()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(json.dumps({k: doc[k] for k in ("batch", "stream", "stream_over_batch_wall", "identical_outputs")}, indent=1))


if __name__ == "__main__":
    main()
