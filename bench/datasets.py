"""Benchmark: dataset open time (indexing) and per-frame read time for every format, 640x480.

    python bench/datasets.py        # writes bench/results/datasets.json

The same 120 synthetic 640x480 frames are written in each format; then, per format, the median over
repeats of: opening (index the stamps, read intrinsics and poses, decode frame 0), reading one frame
at a random position, and reading all frames in order. Wall-clock and this process's CPU time are both
recorded (the machine is shared; CPU time is what an uncontended core would take).
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from loss_slam_cli.atomic import write_text_atomic
from loss_slam_cli.datasets import open_sequence
from loss_slam_cli.datasets.write import WRITE_FORMATS, write_sequence
from loss_slam_cli.frame import Frame

WIDTH, HEIGHT, FRAMES, REPEATS = 640, 480, 120, 3
K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])


def frames():
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    depth = (rng.integers(2500, 20000, (HEIGHT, WIDTH)) / 5000).astype(np.float32)
    for i in range(FRAMES):
        yield Frame(1000.0 + i / 30, np.roll(base, i, axis=1), np.roll(depth, i, axis=0), K, np.eye(4))


def timed(fn):
    wall, cpu = time.perf_counter(), time.process_time()
    result = fn()
    return time.perf_counter() - wall, time.process_time() - cpu, result


def main() -> None:
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for fmt in WRITE_FORMATS:
            path = Path(tmp) / {"rosbag1": "s.bag", "mcap": "s.mcap"}.get(fmt, fmt)
            write_wall, write_cpu, _ = timed(lambda: write_sequence(path, frames(), fmt, K))
            size = sum(p.stat().st_size for p in path.rglob("*")) if path.is_dir() else path.stat().st_size
            opens, randoms, sweeps = [], [], []
            for r in range(REPEATS):
                w, c, seq = timed(lambda: open_sequence(path))
                opens.append((w, c))
                idx = np.random.default_rng(r).integers(0, FRAMES, 10)
                w, c, _ = timed(lambda: [seq[int(i)] for i in idx])
                randoms.append((w / len(idx), c / len(idx)))
                w, c, _ = timed(lambda: sum(1 for _ in seq))
                sweeps.append((w / FRAMES, c / FRAMES))
                seq.close()
            med = lambda xs, k: round(statistics.median(x[k] for x in xs) * 1000, 2)  # noqa: E731
            results[fmt] = {
                "bytes": size,
                "write_ms_per_frame": round(write_wall / FRAMES * 1000, 2),
                "write_cpu_ms_per_frame": round(write_cpu / FRAMES * 1000, 2),
                "open_ms": med(opens, 0), "open_cpu_ms": med(opens, 1),
                "random_frame_ms": med(randoms, 0), "random_frame_cpu_ms": med(randoms, 1),
                "sequential_frame_ms": med(sweeps, 0), "sequential_frame_cpu_ms": med(sweeps, 1),
            }
            print(fmt, results[fmt], flush=True)
    machine = {"platform": platform.platform(), "python": sys.version.split()[0], "cpu_count": os.cpu_count(),
               "load_average": os.getloadavg(), "date": datetime.datetime.now().isoformat(timespec="seconds")}
    out = {"machine": machine, "frames": FRAMES, "resolution": [WIDTH, HEIGHT], "repeats": REPEATS, "results": results}
    write_text_atomic(Path(__file__).parent / "results" / "datasets.json", json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
