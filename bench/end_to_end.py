"""End to end: `slam` per keyframe at 640x480 with the offline encoder, `fast` and `paper`, against a bare ViT forward.

    python bench/end_to_end.py [--seed 7611] [--frames 30] [--presets fast,paper] [--sample]
                               [--out bench/results/end_to_end.json]

One unseen sim world (seed 7611: no test, default or other benchmark uses it) at 640 x 480 is run through
`run_slam` (the streamed front end: classic encoder -> segment -> EM back end, odometry noisy-gt:2) from an
empty run folder for each preset (`--preset` of `slam`: extract and segment), in this process. The yardstick,
measured in the same run and on the same load (before, between and after the presets): one bare fp32 ViT-S/8
forward (encoder/vit.py, random weights, seed 0) at 240 x 320, stride 8, all 12 blocks, torch's threads.

Per keyframe: wall and CPU (process_time, all threads) over the whole run / keyframes; the steady state,
(total - time to the first estimate) / (keyframes - 1), wall and CPU, which leaves out the start (imports,
encoder build, the first frame) but not the end (trajectory, map, report and map.png written once); and the
streaming pace, (last estimate - first estimate) / (keyframes - 1): how fast estimates come while the data
streams, what a long recording approaches. `finish_s` is the end's fixed cost (last estimate to return). Under load, compare the ratios to the forward taken in the same run. The issue's goals: `fast` <= 0.5x the bare forward per keyframe (>= 5 keyframes/s where the
forward takes 0.4 s), `paper` >= 1 keyframe/s. `--sample` also times the README's main job (sample_data/sim_room,
--backend em, the defaults). The machine is shared: the load average is recorded, and wall-time ratios taken
in one run are what compares.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from machine_info import machine_info  # noqa: E402

from loss_slam_cli.atomic import write_text_atomic  # noqa: E402
from loss_slam_cli.config import Config, ExtractConfig, SegmentConfig, SimConfig, SlamConfig  # noqa: E402
from loss_slam_cli.encoder.vit import VisionTransformer  # noqa: E402
from loss_slam_cli.pipeline.slam_run import run_slam  # noqa: E402
from loss_slam_cli.sim.generate import generate  # noqa: E402

SAMPLE = Path(__file__).resolve().parent.parent / "sample_data" / "sim_room"


def bare_forward_seconds(repeats: int) -> tuple[list[float], list[float]]:
    """(wall, CPU) seconds of single bare fp32 ViT-S/8 forwards at 240 x 320, stride 8 (after one warm-up)."""
    torch.manual_seed(0)
    model = VisionTransformer().eval()
    model.set_stride(8)
    x = torch.randn(1, 3, 240, 320)
    walls, cpus = [], []
    with torch.inference_mode():
        model(x)
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            model(x)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
    return walls, cpus


def one_run(dataset: Path, run: Path, cfg: Config) -> dict:
    marks: list[tuple[float, float]] = []  # (wall, CPU) since the start, at each keyframe's estimate
    t0, c0 = time.perf_counter(), time.process_time()
    outcome = run_slam(dataset, run, cfg, progress=False,
                       on_keyframe=lambda e: marks.append((time.perf_counter() - t0, time.process_time() - c0)))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = len(outcome.result.trajectory.timestamps)
    (first_wall, first_cpu), (last_wall, last_cpu) = marks[0], marks[-1]
    steady = (wall - first_wall) / max(n - 1, 1)
    steady_cpu = (cpu - first_cpu) / max(n - 1, 1)
    streaming = (last_wall - first_wall) / max(n - 1, 1)
    return {"keyframes": n, "wall_s": round(wall, 2), "cpu_s": round(cpu, 2), "first_estimate_s": round(first_wall, 2),
            "wall_per_keyframe_s": round(wall / n, 4), "cpu_per_keyframe_s": round(cpu / n, 4),
            "steady_wall_per_keyframe_s": round(steady, 4), "steady_cpu_per_keyframe_s": round(steady_cpu, 4),
            "steady_keyframes_per_s": round(1.0 / steady, 2),
            "streaming_wall_per_keyframe_s": round(streaming, 4),
            "streaming_cpu_per_keyframe_s": round((last_cpu - first_cpu) / max(n - 1, 1), 4),
            "streaming_keyframes_per_s": round(1.0 / streaming, 2),
            "finish_s": round(wall - last_wall, 2),
            "load_average_at_end": list(os.getloadavg())}


def preset_config(preset: str) -> Config:
    return Config(extract=ExtractConfig(encoder="classic", preset=preset), segment=SegmentConfig(preset=preset),
                  slam=SlamConfig(odometry="noisy-gt:2"))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=7611)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--presets", default="fast,paper")
    ap.add_argument("--repeats", type=int, default=5, help="bare forwards per measuring point")
    ap.add_argument("--sample", action="store_true", help="also time the README's main job on sample_data/sim_room")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "end_to_end.json")
    args = ap.parse_args(argv)

    info = machine_info()
    forward_wall, forward_cpu = bare_forward_seconds(args.repeats)
    runs: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        world = Path(tmp) / "world"
        generate(world, SimConfig(seed=args.seed, frames=args.frames, width=640, height=480))
        for preset in filter(None, args.presets.split(",")):
            runs[preset] = one_run(world, Path(tmp) / preset, preset_config(preset))
            w, c = bare_forward_seconds(args.repeats)
            forward_wall += w
            forward_cpu += c
            print(preset, json.dumps(runs[preset]), flush=True)
        if args.sample:
            cfg = Config(slam=SlamConfig(backend="em"))
            runs["README main job (sample_data/sim_room --backend em)"] = one_run(SAMPLE, Path(tmp) / "sample", cfg)
    forward = {"wall_s_median": round(float(np.median(forward_wall)), 4), "cpu_s_median": round(float(np.median(forward_cpu)), 4),
               "samples": len(forward_wall), "torch_threads": torch.get_num_threads()}
    for preset, r in runs.items():
        if preset in ("fast", "paper"):
            r["steady_per_keyframe_over_bare_forward"] = round(r["steady_wall_per_keyframe_s"] / forward["wall_s_median"], 3)
            r["per_keyframe_over_bare_forward"] = round(r["wall_per_keyframe_s"] / forward["wall_s_median"], 3)
            r["steady_cpu_per_keyframe_over_bare_forward_cpu"] = round(r["steady_cpu_per_keyframe_s"] / forward["cpu_s_median"], 3)
            r["streaming_per_keyframe_over_bare_forward"] = round(r["streaming_wall_per_keyframe_s"] / forward["wall_s_median"], 3)
    info["load_average_at_end"] = list(os.getloadavg())
    doc = {
        "benchmark": "end_to_end",
        "goals": {"fast": "per keyframe <= 0.5x one bare fp32 ViT-S/8 forward at 240x320 stride 8 (>= 5 keyframes/s on 2 cores)",
                  "paper": ">= 1 keyframe/s", "README main job": "< 45 s on 2 quiet cores"},
        "world": {"seed": args.seed, "frames": args.frames, "size": [640, 480], "encoder": "classic",
                  "odometry": "noisy-gt:2", "backend": "em"},
        "bare_fp32_vit_s8_forward_240x320_stride8": forward,
        "runs": runs,
        "machine": info,
    }
    write_text_atomic(args.out, json.dumps(doc, indent=2) + "\n")
    print(json.dumps({k: doc[k] for k in ("bare_fp32_vit_s8_forward_240x320_stride8", "runs")}, indent=1))


if __name__ == "__main__":
    main()
