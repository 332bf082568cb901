"""Memory of a long streamed slam run: RSS sampled every N keyframes over a 1,800-keyframe sim sequence.

    python bench/stream_memory.py [--seed 9177] [--keyframes 1800] [--every 50] [--warmup 300]
                                  [--trace] [--out bench/results/stream_memory.json]
    python bench/stream_memory.py --backend-only   # the back end alone, added to the same JSON

`--backend-only` feeds the incremental back end (EM) oracle detections of a sim world of the same seed and
length (no images, no front end) and samples its RSS the same way: the part of the growth that is the back
end's own state (iSAM2 keeps every pose and factor; the map and the per-observation records grow with it).

The whole pipeline streams (offline encoder and the fast preset at a small resolution, so it finishes in
minutes); at every sample the process's RSS and the live frames / feature objects are recorded. Growth is the
least-squares slope of RSS over the keyframes after the warm-up, in MB per 100 keyframes. `--trace` also runs
tracemalloc and records the source lines whose allocations grew most between the first sample after the
warm-up and the last (slow: use it on a shorter run). The machine record (load included) goes into the JSON.
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine_info import machine_info  # noqa: E402

from loss_slam_cli.config import Config, ExtractConfig, SegmentConfig, SimConfig, SlamConfig  # noqa: E402
from loss_slam_cli.encoder.base import DenseFeatures  # noqa: E402
from loss_slam_cli.feature_store import FrameFeatures  # noqa: E402
from loss_slam_cli.frame import Frame  # noqa: E402
from loss_slam_cli.pipeline.slam_run import run_slam  # noqa: E402
from loss_slam_cli.sim.generate import generate  # noqa: E402

TRACKED = (Frame, FrameFeatures, DenseFeatures)


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status")


def live_counts() -> dict[str, int]:
    counts = {t.__name__: 0 for t in TRACKED}
    for obj in gc.get_objects():
        if type(obj) in TRACKED:
            counts[type(obj).__name__] += 1
    return counts


def config(width: int) -> Config:
    """Offline encoder and fast preset at a load size of the image width (the minimum area scaled with it)."""
    return Config(
        extract=ExtractConfig(encoder="classic", preset="fast", load_size=width),
        segment=SegmentConfig(preset="fast", k_max=8, nredo=1, min_area=60),
        slam=SlamConfig(odometry="noisy-gt:2", map_png=False),
    )


def slope(xs: list[float], ys: list[float]) -> float | None:
    if len(xs) < 2:
        return None
    n = len(xs)
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx > 0 else None


class Sampler:
    def __init__(self, every: int, warmup: int, trace: bool):
        self.every, self.warmup, self.trace = every, warmup, trace
        self.done, self.samples = 0, []
        self.t0 = time.perf_counter()
        self.snapshots: list = []

    def __call__(self, estimate) -> None:
        self.done += 1
        if self.done % self.every:
            return
        gc.collect()
        self.samples.append({"keyframes": self.done, "rss_mb": round(rss_mb(), 1), "seconds": round(time.perf_counter() - self.t0, 1),
                             "landmarks": estimate.landmarks, **live_counts()})
        if self.trace and self.done >= self.warmup and (not self.snapshots or self.done % (4 * self.every) == 0):
            self.snapshots.append(tracemalloc.take_snapshot())

    def growth(self) -> list[dict]:
        if len(self.snapshots) < 2:
            return []
        stats = self.snapshots[-1].compare_to(self.snapshots[0], "lineno")
        return [{"where": str(s.traceback), "grew_kb": round(s.size_diff / 1024, 1), "count_diff": s.count_diff} for s in stats[:12]]


def backend_alone(seed: int, keyframes: int, every: int, warmup: int) -> dict:
    import numpy as np

    from loss_slam_cli.odometry.keyframes import OdometrySpec, keyframe_odometry
    from loss_slam_cli.pipeline.backend_loop import odometry_noise
    from loss_slam_cli.pipeline.slam_run import slam_params
    from loss_slam_cli.sim.generate import robot_trajectory
    from loss_slam_cli.sim.oracle import oracle_detections
    from loss_slam_cli.sim.render import default_intrinsics
    from loss_slam_cli.sim.world import make_world
    from loss_slam_cli.slam.backend import Backend

    K = default_intrinsics(320, 240)
    world = make_world(seed, 20)
    gt = robot_trajectory(world, SimConfig(seed=seed, frames=keyframes, objects=20))
    frames = oracle_detections(world.objects, gt.timestamps, gt.poses(), K, (320, 240), seed=seed, max_range=6.0)
    odometry = keyframe_odometry(OdometrySpec("noisy-gt", multiplier=2, seed=0), gt.timestamps, dataset_odometry=None,
                                 groundtruth=gt, sigma_rotation=0.0, sigma_translation=0.0, noisy_gt_base_std=0.001, max_gap=1.0)
    backend = Backend(slam_params(SlamConfig(), float(K[0, 0])), int(len(frames[0].objects[0].latent)) if frames[0].objects else 64,
                      odometry_noise(odometry))
    samples = []
    for k, f in enumerate(frames):
        backend.add_keyframe(f.timestamp, odometry.poses[k], f.objects, f.frame_index)
        if (k + 1) % every == 0:
            gc.collect()
            samples.append({"keyframes": k + 1, "rss_mb": round(rss_mb(), 1)})
    after = [s for s in samples if s["keyframes"] >= warmup]
    per_keyframe = slope([s["keyframes"] for s in after], [s["rss_mb"] for s in after])
    return {"detections_per_keyframe": round(float(np.mean([len(f.objects) for f in frames])), 2),
            "rss_growth_mb_per_100_keyframes": None if per_keyframe is None else round(100 * per_keyframe, 3),
            "samples": samples}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=9177)
    ap.add_argument("--keyframes", type=int, default=1800)
    ap.add_argument("--width", type=int, default=96)
    ap.add_argument("--height", type=int, default=72)
    ap.add_argument("--every", type=int, default=50)
    ap.add_argument("--warmup", type=int, default=300)
    ap.add_argument("--trace", action="store_true")
    ap.add_argument("--backend-only", action="store_true")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "stream_memory.json")
    args = ap.parse_args()
    machine = machine_info()
    if args.backend_only:
        doc = json.loads(args.out.read_text()) if args.out.is_file() else {}
        doc["backend_alone"] = {"machine": machine, **backend_alone(args.seed, args.keyframes, args.every, args.warmup)}
        args.out.write_text(json.dumps(doc, indent=1) + "\n")
        print(json.dumps({k: v for k, v in doc["backend_alone"].items() if k not in ("samples", "machine")}))
        return
    with tempfile.TemporaryDirectory() as tmp:
        world = Path(tmp) / "world"
        generate(world, SimConfig(seed=args.seed, frames=args.keyframes, width=args.width, height=args.height))
        if args.trace:
            tracemalloc.start(3)
        sampler = Sampler(args.every, args.warmup, args.trace)
        outcome = run_slam(world, Path(tmp) / "run", config(args.width), progress=False, stream=True, on_keyframe=sampler)
        end_rss = rss_mb()
    after = [s for s in sampler.samples if s["keyframes"] >= args.warmup]
    per_keyframe = slope([s["keyframes"] for s in after], [s["rss_mb"] for s in after])
    doc = {
        "world": {"seed": args.seed, "keyframes": args.keyframes, "size": [args.width, args.height]},
        "front_end": "classic encoder, fast preset, load size = width, k_max 8, nredo 1, min_area 60; noisy-gt:2 odometry",
        "keyframes_estimated": len(outcome.result.trajectory.timestamps),
        "landmarks": len(outcome.result.landmarks),
        "warmup_keyframes": args.warmup,
        "rss_growth_mb_per_100_keyframes": None if per_keyframe is None else round(100 * per_keyframe, 3),
        "rss_mb": {"first_after_warmup": after[0]["rss_mb"] if after else None, "last_sample": sampler.samples[-1]["rss_mb"] if sampler.samples else None,
                   "after_writing_outputs": round(end_rss, 1)},
        "max_live": {t.__name__: max((s[t.__name__] for s in sampler.samples), default=0) for t in TRACKED},
        "samples": sampler.samples,
        "traced_growth": sampler.growth(),
        "wall_s": round(time.perf_counter() - sampler.t0, 1),
        "machine": machine,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(json.dumps({k: doc[k] for k in ("keyframes_estimated", "rss_growth_mb_per_100_keyframes", "rss_mb", "max_live", "wall_s")}, indent=1))
    for g in doc["traced_growth"]:
        print(g)


if __name__ == "__main__":
    main()
