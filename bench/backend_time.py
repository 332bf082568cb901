"""Benchmark: is the back end's per-keyframe time flat over a long run? (issue 15)

    python bench/backend_time.py                  # writes bench/results/backend_time.json
    python bench/backend_time.py --quick          # 300 keyframes, a smoke run
    python bench/backend_time.py --front-end RUN/detections.jsonl WORLD/groundtruth.txt --tiles 12 \
        --out bench/results/backend_time_front_end.json      # a real front end's detections, played 12 times

A sim world driven for many laps (20 objects, 1,000 keyframes at 5 Hz = 10 laps by default) with oracle
detections (geometric visibility: no rendering), plus `--spurious` random detections per keyframe (a random
point in the camera's view, a random latent: what a front end's false positives look like to the back end;
most stay tentative and are discarded). Or a real front end's detections file of a sim world, tiled (the
sim's drive is a closed loop, so the copies continue it). EM back end with the default [slam] settings,
noisy-gt odometry x3. Per keyframe, the back end's CPU time (process_time, robust on a shared machine),
split into iSAM2's update, the lazy back-substitution paid by the first estimate read after it, the joint
marginal query and the rest (Python), against the keyframe index:
- the slope: least squares CPU ms = base + a * detections + b * keyframe, b as ms per 100 keyframes
  (the growth at a fixed number of detections), on all keyframes and on the second half;
- last 10 % / middle 10 % (and first 10 %) of the CPU time (means), and the same per part;
- what iSAM2's work follows: the earlier observations of the landmarks each keyframe observes, the variables
  each update re-eliminated.
Variants (`--variants`) are iSAM2 settings that might flatten it; repeats are interleaved in one process, so
ratios compare like with like; the machine and its load are recorded, and whether the repeats gave the same
trajectory and map (sha1). Seeds: sim world `--seed` (default 8151, no test or default uses it).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import gtsam
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_info import machine_info  # noqa: E402

from loss_slam_cli.atomic import write_text_atomic  # noqa: E402
from loss_slam_cli.config import SimConfig, SlamConfig  # noqa: E402
from loss_slam_cli.detections import Detection, FrameDetections  # noqa: E402
from loss_slam_cli.odometry.keyframes import OdometrySpec, keyframe_odometry  # noqa: E402
from loss_slam_cli.pipeline.accuracy import ape_rmse  # noqa: E402
from loss_slam_cli.pipeline.backend_loop import odometry_noise  # noqa: E402
from loss_slam_cli.detections import read_detections  # noqa: E402
from loss_slam_cli.pipeline.slam_run import focal_from_header, slam_params  # noqa: E402
from loss_slam_cli.trajectory import Trajectory, read_tum  # noqa: E402
from loss_slam_cli.sim.generate import robot_trajectory  # noqa: E402
from loss_slam_cli.sim.oracle import DEFAULT_LATENT_DIM, oracle_detections  # noqa: E402
from loss_slam_cli.sim.render import default_intrinsics  # noqa: E402
from loss_slam_cli.sim.world import make_world  # noqa: E402
import loss_slam_cli.slam.backend as backend_module  # noqa: E402
from loss_slam_cli.slam.backend import Backend  # noqa: E402
from loss_slam_cli.slam.graph import IncrementalGraph  # noqa: E402
from loss_slam_cli.slam.da_quality import association_quality  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "backend_time.json"
WIDTH, HEIGHT = 320, 240
MULTIPLIER = 3.0
# name -> ([slam] overrides, iSAM2 parameter overrides): the default and what might flatten the iSAM2 part
VARIANTS = {
    "default": ({}, {}),
    "no_factor_cache": ({}, {"cacheLinearizedFactors": False}),
    "relinearize_skip_10": ({"relinearize_skip": 10}, {}),
}


def world_inputs(seed: int, keyframes: int, laps: int, spurious: int):
    world = make_world(seed, 20)
    gt = robot_trajectory(world, SimConfig(seed=seed, frames=keyframes, objects=20, loops=laps))
    K = default_intrinsics(WIDTH, HEIGHT)
    frames = oracle_detections(world.objects, gt.timestamps, gt.poses(), K, (WIDTH, HEIGHT), seed=seed, max_range=6.0)
    if spurious:
        frames = with_spurious(frames, K, spurious, seed)
    return frames, gt, K


def with_spurious(frames: list[FrameDetections], K: np.ndarray, per_frame: int, seed: int) -> list[FrameDetections]:
    """`per_frame` extra detections per keyframe: a random pixel at a random depth (0.5-5 m), a random unit latent."""
    rng = np.random.default_rng((seed, 0x5B0))
    out = []
    for f in frames:
        extra = []
        for _ in range(per_frame):
            u, v, z = rng.uniform(20, WIDTH - 20), rng.uniform(20, HEIGHT - 20), rng.uniform(0.5, 5.0)
            p = np.array([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
            latent = rng.standard_normal(DEFAULT_LATENT_DIM)
            r = float(np.linalg.norm(p))
            extra.append(Detection(latent=latent / np.linalg.norm(latent), pixel=(float(u), float(v)),
                                   bbox=(int(u) - 10, int(v) - 10, int(u) + 10, int(v) + 10), area=400,
                                   bearing=p / r, range=r, point=p, gt_object_id=None))
        out.append(dataclasses.replace(f, objects=list(f.objects) + extra))
    return out


class TimedGraph(IncrementalGraph):
    """The back end's iSAM2 wrapper, with the CPU time of its iSAM2 calls per keyframe (and an iSAM2 parameter variant)."""

    variant: dict = {}

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if self.variant:
            params = self.isam.params()
            for name, value in self.variant.items():
                setattr(params, name, value)
            self.isam = gtsam.ISAM2(params)
        self.cpu = dict.fromkeys(("isam2_update", "first_estimate", "joint_marginal"), 0.0)
        self._fresh = False

    def update(self) -> None:
        c0 = time.process_time()
        super().update()
        self.cpu["isam2_update"] += time.process_time() - c0
        self._fresh = True

    def pose(self, i: int):
        c0 = time.process_time()
        out = super().pose(i)
        # the first estimate read after an update pays iSAM2's lazy back-substitution (updateDelta)
        self.cpu["first_estimate" if self._fresh else "isam2_update"] += time.process_time() - c0
        self._fresh = False
        return out

    def joint_marginal(self, keys):
        c0 = time.process_time()
        out = super().joint_marginal(keys)
        self.cpu["joint_marginal"] += time.process_time() - c0
        return out


def tiled_front_end(detections: Path, groundtruth: Path, tiles: int):
    """A real front end's detections file (and its world's ground truth) played `tiles` times in a row: the sim's
    drive is a closed loop, so the copies continue it (more laps, the same detections each lap)."""
    dets, gt = read_detections(detections), read_tum(groundtruth)
    period = float(np.median(np.diff(gt.timestamps)))
    span = float(gt.timestamps[-1] - gt.timestamps[0]) + period
    n = len(dets.frames)
    frames = [dataclasses.replace(f, frame_index=f.frame_index + t * n, timestamp=f.timestamp + t * span)
              for t in range(tiles) for f in dets.frames]
    poses = np.concatenate([gt.poses()] * tiles)
    stamps = np.concatenate([gt.timestamps + t * span for t in range(tiles)])
    K = default_intrinsics(WIDTH, HEIGHT)  # the sim's camera (the detections header may carry none)
    K[0, 0] = K[1, 1] = focal_from_header(SlamConfig(), dets.header, K)
    return frames, Trajectory.from_poses(stamps, poses), K, dets.header


def run(frames, gt, K, cfg: SlamConfig, seed: int, isam_variant: dict, header: dict | None = None) -> dict:
    stamps = np.array([f.timestamp for f in frames])
    odo = keyframe_odometry(OdometrySpec("noisy-gt", multiplier=MULTIPLIER, seed=seed), stamps, dataset_odometry=None,
                            groundtruth=gt, sigma_rotation=0.0, sigma_translation=0.0,
                            noisy_gt_base_std=cfg.noisy_gt_base_std, max_gap=1.0)
    params = slam_params(cfg, float(K[0, 0]), header or {})
    latent_dim = next(len(d.latent) for f in frames for d in f.objects)
    TimedGraph.variant = isam_variant
    backend_module.IncrementalGraph = TimedGraph
    try:
        backend = Backend(params, latent_dim, odometry_noise(odo))
    finally:
        backend_module.IncrementalGraph = IncrementalGraph
    graph = backend._graph
    parts = {k: [] for k in ("isam2_update", "first_estimate", "joint_marginal", "rest")}
    landmarks, reeliminated, degree = [], [], []
    for f, frame in enumerate(frames):
        before = dict(graph.cpu)
        c0 = time.process_time()
        estimate = backend.add_keyframe(frame.timestamp, odo.poses[f], frame.objects, frame.frame_index)
        total = time.process_time() - c0
        spent = {k: graph.cpu[k] - before[k] for k in graph.cpu}
        for k, v in spent.items():
            parts[k].append(v)
        parts["rest"].append(total - sum(spent.values()))
        landmarks.append(backend.landmark_count)
        reeliminated.append(graph.last_result.getVariablesReeliminated())
        # observations so far of the landmarks this keyframe observed: what iSAM2's work follows
        degree.append(sum(len(backend._obs_of.get(o.landmark, ())) for o in estimate.decisions))
    result = backend.finish()
    cpu = result.keyframe_cpu_seconds
    detections = [len(f.objects) for f in frames]
    on_map = result.map_ids
    quality = association_quality((o.landmark, o.gt_object_id) for o in result.observations if o.landmark in on_map) or {}
    return {
        "keyframes": len(cpu),
        "loop_cpu_s": round(float(cpu.sum()), 3),
        "cpu": summary(cpu, detections),
        "cpu_parts_ms": {k: thirds(np.asarray(v)) for k, v in parts.items()},
        "reeliminated_variables": thirds(np.asarray(reeliminated, dtype=float), scale=1.0),
        "observations_of_observed_landmarks": thirds(np.asarray(degree, dtype=float), scale=1.0),
        "isam2_us_per_observation_of_observed_landmarks": isam2_fit(parts, degree),
        "landmarks_on_map_at": {"first_10pc_end": landmarks[len(cpu) // 10 - 1], "middle": landmarks[len(cpu) // 2],
                                 "end": landmarks[-1]},
        "map_landmarks": len(result.landmarks),
        "lifecycle": result.lifecycle,
        "n_factors": result.n_factors,
        "ape_unaligned_m": ape_rmse(gt, result.trajectory, align=False),
        "odometry_ape_unaligned_m": ape_rmse(gt, result.odometry, align=False),
        "da_precision": quality.get("precision"),
        "da_recall": quality.get("recall"),
        "trajectory_sha1": hashlib.sha1(np.ascontiguousarray(result.trajectory.poses()).tobytes()).hexdigest()[:16],
        "map_sha1": hashlib.sha1(np.concatenate([lm.position for lm in result.landmarks] or [np.zeros(0)]).tobytes()).hexdigest()[:16],
        "cpu_ms_median_per_100_keyframes": [round(1e3 * float(np.median(cpu[k:k + 100])), 3) for k in range(0, len(cpu), 100)],
    }


def isam2_fit(parts: dict[str, list[float]], degree: list[int]) -> float:
    """Least squares iSAM2 CPU (update + back-substitution) = a + b * observations of the landmarks seen; b in us."""
    y = 1e6 * (np.asarray(parts["isam2_update"]) + np.asarray(parts["first_estimate"]))
    A = np.column_stack([np.ones(len(y)), degree])
    return round(float(np.linalg.lstsq(A, y, rcond=None)[0][1]), 3)


def windows(x: np.ndarray) -> tuple[slice, slice, slice]:
    n = max(1, len(x) // 10)
    mid = len(x) // 2 - n // 2
    return slice(0, n), slice(mid, mid + n), slice(len(x) - n, len(x))


def thirds(x: np.ndarray, scale: float = 1e3) -> dict[str, float]:
    first, middle, last = (float(x[s].mean()) * scale for s in windows(x))
    return {"first_10pc": round(first, 3), "middle_10pc": round(middle, 3), "last_10pc": round(last, 3),
            "last_over_middle": round(last / middle, 3) if middle > 0 else None}


def summary(cpu: np.ndarray, detections: list[int]) -> dict[str, float]:
    """Means of the first, middle and last 10 %, their ratios, and the least-squares slope at fixed detections."""
    first, middle, last = (float(cpu[s].mean()) for s in windows(cpu))
    n = len(cpu)
    A = np.column_stack([np.ones(n), detections, np.arange(n)])
    base, per_detection, per_keyframe = np.linalg.lstsq(A, 1e3 * cpu, rcond=None)[0]
    # the same fit on the second half: the map is built, the laps go on
    h = n // 2
    slope_late = np.linalg.lstsq(A[h:], 1e3 * cpu[h:], rcond=None)[0][2]
    return {
        "median_ms": round(1e3 * float(np.median(cpu)), 3),
        "first_10pc_ms": round(1e3 * first, 3), "middle_10pc_ms": round(1e3 * middle, 3), "last_10pc_ms": round(1e3 * last, 3),
        "last_over_middle": round(last / middle, 3), "last_over_first": round(last / first, 3),
        "ms_base": round(float(base), 3), "ms_per_detection": round(float(per_detection), 3),
        "ms_per_100_keyframes": round(100 * float(per_keyframe), 3),
        "ms_per_100_keyframes_second_half": round(100 * float(slope_late), 3),
        "detections_per_keyframe": round(float(np.mean(detections)), 3),
    }


def medians(runs: dict[str, dict]) -> dict[str, dict]:
    """Per detections setting and variant: medians over the repeats, and whether every repeat gave the same result."""
    groups: dict[str, list[dict]] = {}
    for name, r in runs.items():
        groups.setdefault(name.rsplit("/", 1)[0], []).append(r)
    med = lambda rs, f: round(float(np.median([f(r) for r in rs])), 3)  # noqa: E731
    return {
        g: {
            "median_ms": med(rs, lambda r: r["cpu"]["median_ms"]),
            "first_middle_last_10pc_ms": [med(rs, lambda r, k=k: r["cpu"][k]) for k in ("first_10pc_ms", "middle_10pc_ms", "last_10pc_ms")],
            "last_over_middle": med(rs, lambda r: r["cpu"]["last_over_middle"]),
            "ms_per_100_keyframes": med(rs, lambda r: r["cpu"]["ms_per_100_keyframes"]),
            "ms_per_100_keyframes_second_half": med(rs, lambda r: r["cpu"]["ms_per_100_keyframes_second_half"]),
            "parts_last_over_middle": {p: med(rs, lambda r, p=p: r["cpu_parts_ms"][p]["last_over_middle"]) for p in rs[0]["cpu_parts_ms"]},
            "ape_unaligned_m": rs[0]["ape_unaligned_m"], "da_precision": rs[0]["da_precision"], "da_recall": rs[0]["da_recall"],
            "trajectory_sha1": rs[0]["trajectory_sha1"],
            "repeats_identical": len({r["trajectory_sha1"] + r["map_sha1"] for r in rs}) == 1,
        }
        for g, rs in groups.items()
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--keyframes", type=int, default=1000)
    ap.add_argument("--laps", type=int, default=10)
    ap.add_argument("--seed", type=int, default=8151)
    ap.add_argument("--spurious", type=int, nargs="*", default=[0, 2], help="spurious detections per keyframe, one run each")
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--front-end", nargs=2, type=Path, metavar=("DETECTIONS", "GROUNDTRUTH"),
                    help="instead of the oracle: a real front end's detections.jsonl and its world's groundtruth.txt, tiled")
    ap.add_argument("--tiles", type=int, default=10)
    ap.add_argument("--set", nargs="*", default=[], help="[slam] overrides KEY=VALUE for every run (e.g. relinearize_skip=10)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()
    if args.quick:
        args.keyframes, args.laps = 300, 3
    cfg = SlamConfig()
    for kv in args.set:
        key, value = kv.split("=", 1)
        cfg = dataclasses.replace(cfg, **{key: type(getattr(cfg, key))(value)})
    info = machine_info()
    runs: dict[str, dict] = {}
    settings = [(f"front_end_x{args.tiles}", *tiled_front_end(*args.front_end, args.tiles))] if args.front_end else [
        (f"oracle+{sp}_spurious", *world_inputs(args.seed, args.keyframes, args.laps, sp), None) for sp in args.spurious]
    for label, frames, gt, K, header in settings:
        for rep in range(args.repeats):  # interleaved, so that a change of load hits every variant alike
            for variant in args.variants:
                overrides, isam = VARIANTS[variant]
                name = f"{label}/{variant}/run{rep + 1}"
                runs[name] = run(frames, gt, K, dataclasses.replace(cfg, **overrides), args.seed, isam, header)
                c = runs[name]["cpu"]
                print(f"{name}: median {c['median_ms']} ms, last/middle {c['last_over_middle']}, "
                      f"{c['ms_per_100_keyframes']} ms/100 kf (2nd half {c['ms_per_100_keyframes_second_half']}), "
                      f"APE {runs[name]['ape_unaligned_m']:.5f}, {runs[name]['trajectory_sha1']}", flush=True)
    info["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
    out = {
        "benchmark": "back end per-keyframe CPU time over a long run (issue 15)",
        "machine": info,
        "front_end": {"detections": str(args.front_end[0]), "groundtruth": str(args.front_end[1]), "tiles": args.tiles,
                      "detections_sha256": hashlib.sha256(args.front_end[0].read_bytes()).hexdigest(),
                      "keyframes": runs[next(iter(runs))]["keyframes"]} if args.front_end else None,
        "world": None if args.front_end else {"seed": args.seed, "objects": 20, "keyframes": args.keyframes, "laps": args.laps, "rate_hz": 5.0,
                  "image": [WIDTH, HEIGHT], "odometry": f"noisy-gt x{MULTIPLIER}", "backend": cfg.backend},
        "slam_overrides": args.set,
        "summary": medians(runs),
        "runs": runs,
    }
    write_text_atomic(args.out, json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
