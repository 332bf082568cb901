"""Benchmark: the whole `loss-slam segment` command per 640x480 keyframe, this tree against another, on the same features.

    python bench/segment_stage.py --against /path/to/other/tree [--seeds 4911,4912:photo] [--frames 24]
                                  [--presets paper,fast] [--rounds 2] [--out bench/results/segment_stage.json]

bench/segment.py times `segment_frame` one frame after another inside one process; this times what a user waits
for: `loss-slam segment RUN` over a run folder (reading the dataset, every frame, the cache, detections.jsonl),
so that frames segmented at once (`[segment] threads`) count. Per world (`loss-slam sim`, 640 x 480, N:photo =
photographed room) and preset, the features are extracted once by this tree (`loss-slam extract --preset P`,
the classic encoder); then each tree segments a copy of that run folder from an empty segment cache, the two
trees alternating (which goes first swaps every round), each in its own process (PYTHONPATH = the tree). Per
tree: wall and CPU (the child's user + system time) per keyframe, medians over the rounds; per preset whether the
two trees' detections.jsonl are the same bytes (apart from the header). The load average is recorded per run:
only ratios taken in one run compare.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from machine_info import machine_info  # noqa: E402

from loss_slam_cli.atomic import write_text_atomic  # noqa: E402


def cli(tree: Path, *args: str) -> tuple[float, float]:
    """Run `loss-slam ARGS` with `tree` first on the path: (wall s, CPU s of the child)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "loss_slam_cli", *args], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode:
        raise SystemExit(f"loss-slam {' '.join(args)} failed (tree {tree}): {done.stderr.strip()[-400:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def detections_body(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8").splitlines()[1:]  # the header names the run folder


def median(values: list[float]) -> float:
    values = sorted(values)
    mid = len(values) // 2
    return values[mid] if len(values) % 2 else 0.5 * (values[mid - 1] + values[mid])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--against", type=Path, required=True, help="the other source tree (a checkout's root)")
    ap.add_argument("--seeds", default="4911,4912:photo")
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--presets", default="paper,fast")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--work", type=Path, default=None, help="keep worlds and run folders here")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "segment_stage.json")
    args = ap.parse_args(argv)
    this = HERE.parent
    trees = {"this": this, "other": args.against.resolve()}
    work = args.work or Path(tempfile.mkdtemp(prefix="segment_stage_"))
    result: dict = {"benchmark": "segment_stage", "trees": {k: str(v) for k, v in trees.items()},
                    "frames_per_world": args.frames, "machine": machine_info(), "worlds": {}}
    for spec in args.seeds.split(","):
        seed, _, texture = spec.partition(":")
        world = work / f"world_{seed}_{texture or 'plain'}"
        if not world.is_dir():
            cli(this, "sim", str(world), "--seed", seed, "--frames", str(args.frames), "--width", "640", "--height",
                "480", "--room-texture", texture or "plain")
        for preset in args.presets.split(","):
            features = work / f"features_{seed}_{texture or 'plain'}_{preset}"
            if not (features / "features" / "manifest.json").is_file():
                cli(this, "extract", str(world), "--run", str(features), "--preset", preset, "--encoder", "classic")
            runs: dict[str, list[dict]] = {"this": [], "other": []}
            for r in range(args.rounds):
                order = ["this", "other"] if r % 2 == 0 else ["other", "this"]
                for name in order:
                    run = work / f"run_{seed}_{texture or 'plain'}_{preset}_{name}"
                    shutil.rmtree(run, ignore_errors=True)
                    shutil.copytree(features, run)
                    load = os.getloadavg()[0]
                    wall, cpu = cli(trees[name], "segment", str(run), "--preset", preset)
                    runs[name].append({"wall_s": round(wall, 3), "cpu_s": round(cpu, 3), "load_at_start": round(load, 2)})
            same = detections_body(work / f"run_{seed}_{texture or 'plain'}_{preset}_this" / "detections.jsonl") == \
                detections_body(work / f"run_{seed}_{texture or 'plain'}_{preset}_other" / "detections.jsonl")
            entry = {"same_detections": same, "runs": runs}
            for name in runs:
                entry[name] = {"wall_per_keyframe_s": round(median([x["wall_s"] for x in runs[name]]) / args.frames, 4),
                               "cpu_per_keyframe_s": round(median([x["cpu_s"] for x in runs[name]]) / args.frames, 4)}
            entry["wall_this_over_other"] = round(entry["this"]["wall_per_keyframe_s"] / entry["other"]["wall_per_keyframe_s"], 3)
            entry["cpu_this_over_other"] = round(entry["this"]["cpu_per_keyframe_s"] / entry["other"]["cpu_per_keyframe_s"], 3)
            result["worlds"].setdefault(spec, {})[preset] = entry
            print(f"{spec} {preset}: wall/kf this {entry['this']['wall_per_keyframe_s']} other "
                  f"{entry['other']['wall_per_keyframe_s']} ({entry['wall_this_over_other']}x), CPU/kf this "
                  f"{entry['this']['cpu_per_keyframe_s']} other {entry['other']['cpu_per_keyframe_s']}, same detections: {same}",
                  flush=True)
    result["machine"]["load_average_at_end"] = list(os.getloadavg())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
