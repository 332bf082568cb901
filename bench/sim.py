"""Benchmark: sim rendering speed (frames/s) at 320x240 and 640x480, and full `generate` throughput.

    python bench/sim.py            # writes bench/results/sim.json

Each figure is the median over several repeats of rendering the same keyframes of a 20-object world
(the machine is shared: medians, and both resolutions measured in the same run). Besides wall-clock
frames/s, frames per CPU-second of this process is recorded: on a loaded machine it is what one
uncontended core would do. The renderer is single-threaded numpy (one core per process).
"""

from __future__ import annotations

import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from loss_slam_cli.atomic import write_text_atomic
from machine_info import machine_info
from loss_slam_cli.config import SimConfig
from loss_slam_cli.sim.path import loop_trajectory
from loss_slam_cli.sim.render import default_intrinsics, render
from loss_slam_cli.sim.world import make_world

RESOLUTIONS = [(320, 240), (640, 480)]
FRAMES = 60
REPEATS = 5




def render_fps(width: int, height: int) -> dict:
    world = make_world(0, 20)
    poses = loop_trajectory(FRAMES, 1, axes=world.loop).poses()
    K = default_intrinsics(width, height)
    rates, cpu_rates = [], []
    for r in range(REPEATS):
        rng = np.random.default_rng(r)
        t0, c0 = time.perf_counter(), time.process_time()
        for T in poses:
            render(world, T, K, width, height, rng)
        rates.append(FRAMES / (time.perf_counter() - t0))
        cpu_rates.append(FRAMES / (time.process_time() - c0))
    return {"frames_per_repeat": FRAMES, "repeats": REPEATS, "fps_median": round(statistics.median(rates), 2),
            "fps_all": [round(x, 2) for x in rates],
            "fps_per_cpu_second_median": round(statistics.median(cpu_rates), 2)}


def generate_fps(fmt: str, frames: int = 60) -> dict:
    from loss_slam_cli.sim.generate import generate

    cfg = SimConfig(seed=0, frames=frames, format=fmt)
    rates = []
    for _ in range(3):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            generate(Path(tmp) / "w", cfg)
            rates.append(frames / (time.perf_counter() - t0))
    return {"frames": frames, "width": cfg.width, "height": cfg.height, "fps_median": round(statistics.median(rates), 2)}


def main() -> None:
    result = {"machine": machine_info(), "render": {}, "generate": {}}
    for w, h in RESOLUTIONS:
        result["render"][f"{w}x{h}"] = render_fps(w, h)
        print(f"render {w}x{h}: {result['render'][f'{w}x{h}']['fps_median']} frames/s (median)")
    try:
        for fmt in ("tum", "rosbag1", "rosbag2", "mcap"):
            result["generate"][fmt] = generate_fps(fmt)
            print(f"generate {fmt} 320x240: {result['generate'][fmt]['fps_median']} frames/s (render + write + oracle)")
    except ImportError as exc:  # datasets.write not there yet
        result["generate"] = {"skipped": str(exc)}
    if hasattr(os, "getloadavg"):
        result["machine"]["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
    out = Path(__file__).parent / "results" / "sim.json"
    write_text_atomic(out, json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
