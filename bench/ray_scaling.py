"""Benchmark: the noise sweep and extraction on Ray workers against one process, on this machine.

    python bench/ray_scaling.py              # writes bench/results/ray_scaling.json
    python bench/ray_scaling.py --quick      # a smaller sweep (a smoke run)

Measured in one run (the machine is shared: the load average is recorded before and after):
- the noise sweep (experiment.run_cell, the function both paths run) serially in this process, then as Ray tasks
  on a local instance with 2 workers; Ray's start and the workers' first imports are timed apart (`ray_start_s`,
  `warmup_s`: paid once per command) from the sweep itself; the cells are checked equal to the serial ones;
- the overhead per task: N empty tasks through the same runner (units.run_on_ray);
- extraction throughput: a random ViT-S/8 (DINO key layout) at load size 112, stride 8, float32, on MemorySource
  frames: one process vs Ray actors (each with this process's torch threads, so one actor per 2 cores here),
  frames/s and frames/s per actor; the feature files are checked equal byte for byte.
The sim world uses seed 9413 (no test, default or other benchmark uses it). Its length (`--frames`, default 240
keyframes) sizes a unit: a sweep unit is one back end over the whole world, 1-2 s here, as in a real sweep; a world
of 60 keyframes makes units of 0.2 s, where Ray's scheduling and the driver's own work are a larger share.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from machine_info import machine_info  # noqa: E402

from loss_slam_cli.atomic import write_text_atomic  # noqa: E402
from loss_slam_cli.config import ExtractConfig, SimConfig, load_config  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "ray_scaling.json"
WORLD_SEED = 9413


def _noop(shared, unit):
    return unit


def sweep_inputs(root: Path, frames: int):
    from loss_slam_cli.datasets import open_sequence
    from loss_slam_cli.detections import read_detections
    from loss_slam_cli.pipeline.experiment import SweepInputs
    from loss_slam_cli.pipeline.slam_run import focal_length
    from loss_slam_cli.sim.generate import generate

    cfg = load_config(None)
    world = root / "world"
    generate(world, SimConfig(seed=WORLD_SEED, frames=frames, width=160, height=120, objects=12))
    dets = read_detections(world / "detections_oracle.jsonl")
    with open_sequence(world, cfg.dataset) as seq:
        gt, K = seq.groundtruth, seq.K
    return SweepInputs(dets, gt, cfg.slam, focal_length(cfg.slam, dets, K), "em", cfg.eval.t_max_diff)


def bench_sweep(ray, inputs, units) -> dict:
    from loss_slam_cli.pipeline.distributed.units import run_on_ray, run_serial
    from loss_slam_cli.pipeline.experiment import TIMING_FIELDS, run_cell
    from loss_slam_cli.progress import StageProgress

    def results(cells):
        return [{k: v for k, v in vars(c).items() if k not in TIMING_FIELDS} for c in cells]

    serial, on_ray = {}, {}
    load_before = round(os.getloadavg()[0], 2)
    t0, cpu0 = time.perf_counter(), time.process_time()
    with StageProgress("serial", len(units), enabled=False) as bar:
        run_serial(run_cell, inputs, units, str, serial.__setitem__, bar)
    serial_s, serial_cpu_s = time.perf_counter() - t0, time.process_time() - cpu0
    t0 = time.perf_counter()
    with StageProgress("ray", len(units), enabled=False) as bar:
        failures = run_on_ray(ray, run_cell, inputs, units, str, on_ray.__setitem__, bar)
    ray_s = time.perf_counter() - t0
    assert not failures, failures
    same = results([serial[u] for u in units]) == results([on_ray[u] for u in units])
    return {"units": len(units), "serial_s": serial_s, "serial_cpu_s": serial_cpu_s, "ray_s": ray_s,
            "speedup": serial_s / ray_s, "load_average_1min_before": load_before,
            "cells_equal_to_serial": same, "median_unit_s": statistics.median(serial[u].seconds for u in units)}


def bench_overhead(ray, n: int) -> dict:
    from loss_slam_cli.pipeline.distributed.units import run_on_ray
    from loss_slam_cli.progress import StageProgress

    out = {}
    t0 = time.perf_counter()
    with StageProgress("noop", n, enabled=False) as bar:
        run_on_ray(ray, _noop, None, list(range(n)), str, out.__setitem__, bar)
    wall = time.perf_counter() - t0
    return {"tasks": n, "wall_s": wall, "per_task_ms": 1000 * wall / n, "workers": 2}


def bench_extract(ray, root: Path, frames: int) -> dict:
    from extract_helpers import MemorySource, store_bytes, vits8_checkpoint

    from loss_slam_cli.encoder.extract import extract_frames
    from loss_slam_cli.encoder.registry import build_encoder, resolve_config
    from loss_slam_cli.pipeline.distributed.extract import extract_on_ray

    weights = vits8_checkpoint(root / "vits8.pth")
    cfg = ExtractConfig(encoder="vit", weights=str(weights), load_size=112, stride=8, dtype="float32", every=1, batch_size=2)
    resolved = resolve_config(cfg)
    source = MemorySource(frames, height=120, width=160)
    t0 = time.perf_counter()
    serial = extract_frames(source, root / "serial", build_encoder(cfg), resolved, progress=False)
    serial_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    on_ray = extract_on_ray(ray, source, root / "ray", cfg, resolved, progress=False)
    ray_s = time.perf_counter() - t0  # actors' start (model load) included
    threads = serial.manifest["runtime"]["threads"]
    workers = max(1, int(ray.cluster_resources()["CPU"]) // threads)  # actors compute with this process's threads
    return {
        "frames": frames, "encoder": "random ViT-S/8, load size 112, stride 8, float32, batch 2",
        "serial_frames_per_s": frames / serial_s, "serial_torch_threads": serial.manifest["runtime"]["threads"],
        "ray_frames_per_s": frames / ray_s, "ray_actors": workers, "ray_threads_per_actor": threads,
        "ray_frames_per_s_per_actor": frames / ray_s / workers,
        "ray_encode_only_frames_per_s": frames / on_ray.seconds,
        "files_equal_to_serial": store_bytes(root / "serial") == store_bytes(root / "ray"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--frames", type=int, default=240, help="keyframes of the sweep's world")
    args = parser.parse_args()
    import ray

    from loss_slam_cli.pipeline.experiment import sweep_units

    doc = {"machine": machine_info(), "world_seed": WORLD_SEED, "frames": 30 if args.quick else args.frames}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        inputs = sweep_inputs(root, 30 if args.quick else args.frames)
        units = sweep_units([1, 3] if args.quick else [1, 2, 3, 4], [0, 1], ["odometry", "ml", "mm", "em"])
        t0 = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
        doc["ray_start_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        from loss_slam_cli.pipeline.distributed.units import run_on_ray
        from loss_slam_cli.pipeline.experiment import run_cell
        from loss_slam_cli.progress import StageProgress

        with StageProgress("warmup", 2, enabled=False) as bar:  # both workers import the sweep's modules once
            run_on_ray(ray, run_cell, inputs, units[:2], str, lambda u, c: None, bar)
        doc["warmup_s"] = time.perf_counter() - t0
        doc["sweep"] = bench_sweep(ray, inputs, units)
        print(json.dumps(doc["sweep"]), flush=True)
        doc["overhead"] = bench_overhead(ray, 100 if args.quick else 400)
        print(json.dumps(doc["overhead"]), flush=True)
        doc["extract"] = bench_extract(ray, root, 12 if args.quick else 24)
        print(json.dumps(doc["extract"]), flush=True)
        ray.shutdown()
    doc["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
