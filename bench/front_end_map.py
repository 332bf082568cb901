"""Front end to map on unseen sim worlds, per encoder (bench/results/front_end_map.json).

    python bench/front_end_map.py                                  # worlds 4301 (plain), 4302 (photo), both encoders
    python bench/front_end_map.py --seeds 4301 --encoders classic  # quicker; 4303:photo = world 4303, photo rooms
    python bench/front_end_map.py --encoders classic tiny_dino --skip-missing   # only the worlds whose front end ran
    python bench/front_end_map.py --work /tmp/fem                  # keep (and reuse) worlds and run folders
    python bench/front_end_map.py --preset fast                    # the `fast` front end (slam --preset fast)
    python bench/front_end_map.py --preset fast --config seg.toml  # with [segment] options (loss-slam --config)

For each world (the sample's shape: 84 keyframes at 5 Hz, 3 laps, 20 objects, 320x240, `loss-slam sim`) and
encoder, `loss-slam slam` runs the front end (extract + segment, `--preset`, default paper) into a run folder;
then the back end runs in-process on its detections, each detection labelled with the ground-truth object under
its centroid in the sim's instance mask (None when the centroid is on the room, or the object under it covers
< 30 % of the detection's area inside its box):
- detection recall: the (keyframe, object) pairs of the oracle's detections (objects fully in view, >= 100 px)
  that got a detection; precision: the share of detections that carry an object;
- 3-D point error: |detection point - object centre| in the world (ground-truth pose), bearing error in
  pixels, range error (m, detection - true range to the centre);
- the map (report.json's fields): association precision/recall, objects mapped, landmarks per object,
  spurious landmarks, merges;
- APE (unaligned translation RMSE) of EM and of EM geometric-only against noisy-gt odometry x3
  (odometry seeds 1-3, medians), and the per-keyframe CPU time of the last 10 % over the first 10 % (the
  first keyframes have no map yet) and over the middle 10 %, and a least-squares fit of it to
  base + a * detections + b * keyframe index (b: the growth at a fixed number of detections);
each with the [slam] defaults and with the back end as it was before issue 15 (BEFORE), and with the
defaults on the same detections with their points moved to the objects' estimated centres ([segment]
centre_points, segment/lift.py object_centre; from the run's segment cache, parts joined).
Worlds 4301-4302 are used by no test, default or training run, nor by an earlier bench (bench/latent_gate.py
calibrates on 4101-4102; 4201-4202 were this bench's worlds before the part joining of segment/object_parts.py,
and the worlds it was developed on). A seed "N:photo" makes world N with photographed room surfaces.
bench/results/front_end_map.json also holds 4501 and 4502:photo, fresh worlds for the point noise and
centre-point change, which was developed on 4401 and 4402:photo (4101: the point noise's calibration).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from loss_slam_cli.atomic import write_text_atomic  # noqa: E402
from loss_slam_cli.config import SlamConfig  # noqa: E402
from loss_slam_cli.detections import Detection, DetectionsFile, FrameDetections, read_detections  # noqa: E402
from loss_slam_cli.segment.lift import frame_centres  # noqa: E402
from loss_slam_cli.segment.object_parts import PartRules, join_parts  # noqa: E402
from loss_slam_cli.pipeline.accuracy import ape_rmse  # noqa: E402
from loss_slam_cli.pipeline.backend_loop import run_backend  # noqa: E402
from loss_slam_cli.pipeline.slam_run import focal_length, slam_params  # noqa: E402
from loss_slam_cli.slam.da_quality import association_quality, map_completeness  # noqa: E402
from loss_slam_cli.odometry.keyframes import OdometrySpec, keyframe_odometry  # noqa: E402
from loss_slam_cli.trajectory import read_tum  # noqa: E402

BENCH_SEEDS = ("4301", "4302:photo")
ENCODERS = ("classic", "tiny_dino")
WORLD = {"frames": 84, "loops": 3, "objects": 20, "width": 320, "height": 240}
ODOMETRY_SEEDS = (1, 2, 3)
# the back end as it was before issue 15: no lifecycle, no merging, alpha 0.8, 2 px, 0.02 m + 0.01 r^2
BEFORE = {"confirm_observations": 1, "merge": False, "alpha": 0.8, "pixel_sigma": 2.0, "range_sigma": 0.02}
MIN_COVER = 0.3


def cli(*args: Any) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "loss_slam_cli", *map(str, args)], capture_output=True, text=True, env=env)
    if r.returncode:
        raise SystemExit(f"loss-slam {' '.join(map(str, args))}: {r.stderr.strip()}")


def world_name(spec: str) -> tuple[int, str, str]:
    """"4302:photo" -> (4302, "photo", "s4302-photo"); "4301" -> (4301, "plain", "s4301")."""
    seed, _, texture = spec.partition(":")
    texture = texture or "plain"
    return int(seed), texture, f"s{seed}" + ("" if texture == "plain" else f"-{texture}")


def make_world(work: Path, spec: str) -> Path:
    seed, texture, name = world_name(spec)
    out = work / "worlds" / name
    if not (out / "rgb.txt").is_file():
        cli("sim", out, "--seed", seed, *(x for k, v in WORLD.items() for x in (f"--{k}", v)),
            "--room-texture", texture, "--force")
    return out


def run_folder(work: Path, world: Path, encoder: str, preset: str, config: Path | None) -> Path:
    """The run folder of this world, encoder, front-end preset and config file (`paper` with none keeps the name it
    had before presets)."""
    suffix = ("" if preset == "paper" else f"-{preset}") + ("" if config is None else f"-{config.stem}")
    return work / "runs" / f"{world.name}-{encoder}{suffix}"


def front_end(work: Path, world: Path, encoder: str, preset: str, config: Path | None) -> tuple[Path, float | None]:
    """RUN/detections.jsonl of this world, encoder, preset and config (made when missing; resumable), and its wall
    time."""
    run = run_folder(work, world, encoder, preset, config)
    if (run / "detections.jsonl").is_file():
        return run / "detections.jsonl", None
    t0 = time.perf_counter()
    cli(*(() if config is None else ("--config", config)), "slam", world, "--encoder", encoder, "--preset", preset,
        "--run", run, "--odometry", "noisy-gt:3:1", "--no-progress", "--no-map-png")
    return run / "detections.jsonl", time.perf_counter() - t0


def _masks(world: Path) -> dict[float, Path]:
    out = {}
    for line in (world / "masks.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            stamp, name = line.split()
            out[round(float(stamp), 6)] = world / name
    return out


def label_detections(world: Path, detections: DetectionsFile) -> list[FrameDetections]:
    """The detections with gt_object_id from the instance mask (see the module docstring)."""
    masks = _masks(world)
    frames = []
    for f in detections.frames:
        ids = cv2.imread(str(masks[round(f.timestamp, 6)]), cv2.IMREAD_UNCHANGED)
        objs = []
        for d in f.objects:
            u = min(max(int(round(d.pixel[0])), 0), ids.shape[1] - 1)
            v = min(max(int(round(d.pixel[1])), 0), ids.shape[0] - 1)
            oid = int(ids[v, u])
            x0, y0, x1, y1 = d.bbox
            cover = float((ids[y0:y1, x0:x1] == oid).sum()) / max(d.area, 1)
            objs.append(dataclasses.replace(d, gt_object_id=oid if oid > 0 and cover >= MIN_COVER else None))
        frames.append(FrameDetections(f.frame_index, f.timestamp, objs, f.image_size, f.dropped_no_depth))
    return frames


def surface_frames(run: Path, detections: DetectionsFile) -> list[FrameDetections] | None:
    """The run's detections with each point on the visible surface (segment's default, [segment]
    centre_points off): its per-frame cache, parts joined (None without the cache)."""
    cache = run / "segments" / "open-set"
    out = []
    for f in detections.frames:
        path = cache / f"frame_{f.frame_index:06d}.json"
        if not path.is_file():
            return None
        d = json.loads(path.read_text())["frame"]
        objs = [Detection.from_json(o) for o in d["objects"]]
        out.append(join_parts(FrameDetections(f.frame_index, f.timestamp, objs, f.image_size, f.dropped_no_depth), PartRules())[0])
    return out


def detection_quality(world: Path, frames: list[FrameDetections]) -> dict[str, Any]:
    oracle = read_detections(world / "detections_oracle.jsonl")
    visible = {(round(f.timestamp, 6), d.gt_object_id) for f in oracle.frames for d in f.objects}
    found = {(round(f.timestamp, 6), d.gt_object_id) for f in frames for d in f.objects if d.gt_object_id is not None}
    n = sum(len(f.objects) for f in frames)
    labelled = sum(1 for f in frames for d in f.objects if d.gt_object_id is not None)
    return {
        "detections": n,
        "recall": len(visible & found) / len(visible) if visible else None,
        "precision": labelled / n if n else None,
    }


def point_errors(world: Path, frames: list[FrameDetections], fx: float) -> dict[str, Any]:
    """|detection point - object centre| and its parts: along the ray to the centre (signed: < 0 in front of
    it) and across it; by object size (bounding radius tertiles); the view directions one object is seen from
    (horizontal angle span) and the spread of its detections' world points about their mean (what a landmark
    cannot absorb: a constant offset moves the landmark, a viewpoint-dependent one pulls the poses)."""
    doc = json.loads((world / "objects.json").read_text())["objects"]
    objects = {o["id"]: np.asarray(o["center"]) for o in doc}
    radius = {o["id"]: float(np.linalg.norm(o["size"])) / 2 for o in doc}
    gt = read_tum(world / "groundtruth.txt")
    index = {round(t, 6): k for k, t in enumerate(gt.timestamps)}
    poses = gt.poses()
    err3, bearing_px, range_err, ranges, along, across, sizes = [], [], [], [], [], [], []
    world_points: dict[int, list[np.ndarray]] = {}
    views: dict[int, list[float]] = {}
    for f in frames:
        T = poses[index[round(f.timestamp, 6)]]
        for d in f.objects:
            if d.gt_object_id is None:
                continue
            c_cam = T[:3, :3].T @ (objects[d.gt_object_id] - T[:3, 3])
            e = np.asarray(d.point) - c_cam
            u = c_cam / np.linalg.norm(c_cam)
            err3.append(float(np.linalg.norm(e)))
            along.append(float(e @ u))
            across.append(float(np.linalg.norm(e - (e @ u) * u)))
            sizes.append(radius[d.gt_object_id])
            cos = float(np.clip(d.bearing @ c_cam / np.linalg.norm(c_cam), -1.0, 1.0))
            bearing_px.append(float(np.arccos(cos)) * fx)
            range_err.append(float(d.range - np.linalg.norm(c_cam)))
            ranges.append(float(np.linalg.norm(c_cam)))
            world_points.setdefault(d.gt_object_id, []).append(T[:3, :3] @ np.asarray(d.point) + T[:3, 3])
            to_cam = T[:2, 3] - objects[d.gt_object_id][:2]
            views.setdefault(d.gt_object_id, []).append(float(np.degrees(np.arctan2(to_cam[1], to_cam[0]))))
    e = np.asarray(range_err)
    med = lambda x: float(np.median(x)) if len(x) else None  # noqa: E731
    spread = [float(np.linalg.norm(p - np.mean(ps, axis=0))) for ps in world_points.values() for p in ps]
    by_size = {}
    if sizes:
        edges = np.quantile(sizes, [0, 1 / 3, 2 / 3, 1])
        for k, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
            sel = [i for i, r in enumerate(sizes) if lo <= r <= hi]
            by_size[f"tertile_{k + 1}"] = {"bounding_radius_m": [round(float(lo), 3), round(float(hi), 3)],
                                           "median_3d_error_m": med([err3[i] for i in sel]),
                                           "along_ray_median_m": med([along[i] for i in sel])}
    return {
        "median_3d_error_m": med(err3),
        "p90_3d_error_m": float(np.percentile(err3, 90)) if err3 else None,
        "along_ray_median_m": med(along),
        "across_ray_median_m": med(across),
        "by_object_size": by_size,
        "view_span_deg_median": med([_span(v) for v in views.values()]),
        "spread_about_object_mean_median_m": med(spread),
        "spread_about_object_mean_p90_m": float(np.percentile(spread, 90)) if spread else None,
        "bearing_rms_px": float(np.sqrt(np.mean(np.square(bearing_px)))) if bearing_px else None,
        "range_error_median_m": med(e),
        "range_error_robust_std_m": float(1.4826 * np.median(np.abs(e - np.median(e)))) if len(e) else None,
        "samples": {"bearing_px": bearing_px, "range_error_m": range_err, "range_m": ranges},
    }


def _span(angles_deg: list[float]) -> float:
    """The smallest arc (degrees) that holds every direction."""
    a = np.sort(np.mod(angles_deg, 360.0))
    gaps = np.diff(np.append(a, a[0] + 360.0))
    return float(360.0 - gaps.max())


def world_K(world: Path) -> np.ndarray:
    fx, fy, cx, cy = read_detections(world / "detections_oracle.jsonl").header["intrinsics"]
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def back_end(world: Path, detections: DetectionsFile, frames: list[FrameDetections], overrides: dict[str, Any]) -> dict[str, Any]:
    gt = read_tum(world / "groundtruth.txt")
    K = world_K(world)
    stamps = np.array([f.timestamp for f in frames])
    runs = []
    for seed in ODOMETRY_SEEDS:
        cfg = dataclasses.replace(SlamConfig(), **overrides)
        odometry = keyframe_odometry(
            OdometrySpec("noisy-gt", multiplier=3, seed=seed), stamps, dataset_odometry=None, groundtruth=gt,
            sigma_rotation=0.0, sigma_translation=0.0, noisy_gt_base_std=cfg.noisy_gt_base_std, max_gap=1.0,
        )
        row: dict[str, Any] = {"odometry_ape_m": ape_rmse(gt, odometry.trajectory(), align=False)}
        for name, geometric in (("em", False), ("em_geometric_only", True)):
            params = slam_params(dataclasses.replace(cfg, geometric_only=geometric), focal_length(cfg, detections, K), detections.header)
            result = run_backend(frames, odometry, params, detections.latent_dim)
            row[f"{name}_ape_m"] = ape_rmse(gt, result.trajectory, align=False)
            if not geometric:
                on_map = result.map_ids
                row["da_quality"] = association_quality((o.landmark, o.gt_object_id) for o in result.observations if o.landmark in on_map)
                row["map"] = map_completeness(((o.landmark, o.gt_object_id) for o in result.observations), result.landmark_status, result.merges)
                row["lifecycle"] = result.lifecycle
                row["alpha"] = params.gates.alpha
                row["alpha_unambiguous"] = params.gates.alpha_unambiguous
                row["accepted_unambiguous"] = result.gate_counts.accepted_unambiguous
                cpu = result.keyframe_cpu_seconds
                n = max(1, len(cpu) // 10)
                row["per_keyframe_cpu_last_over_first"] = float(cpu[-n:].mean() / cpu[:n].mean())
                mid = len(cpu) // 2 - n // 2  # the middle 10 %: the map is built, the laps go on
                row["per_keyframe_cpu_last_over_middle"] = float(cpu[-n:].mean() / cpu[mid:mid + n].mean())
                row["per_keyframe_cpu_ms"] = {"first_10pc": round(1e3 * float(cpu[:n].mean()), 3),
                                              "middle_10pc": round(1e3 * float(cpu[mid:mid + n].mean()), 3),
                                              "last_10pc": round(1e3 * float(cpu[-n:].mean()), 3)}
                row["stage_seconds"] = {k: round(v, 4) for k, v in result.stage_seconds.items()}
                per_frame = {f.frame_index: len(f.objects) for f in frames}
                row["per_keyframe_cpu_fit"] = _cpu_fit(cpu, [per_frame[i] for i in result.keyframe_frame_indices])
        runs.append(row)
    return {"per_odometry_seed": runs, **_medians(runs)}


def _cpu_fit(cpu: np.ndarray, detections: list[int]) -> dict[str, float]:
    """Least squares CPU ms = base + a * detections + b * keyframe index: the growth with time at a fixed
    number of detections (the last 10 % / first 10 % ratio also moves with how many detections those hold)."""
    n = len(cpu)
    A = np.column_stack([np.ones(n), detections, np.arange(n)])
    base, per_detection, per_keyframe = np.linalg.lstsq(A, 1e3 * np.asarray(cpu), rcond=None)[0]
    share = lambda sl: float(np.mean(detections[sl]))  # noqa: E731
    return {"ms_base": round(float(base), 3), "ms_per_detection": round(float(per_detection), 3),
            "ms_per_100_keyframes": round(100 * float(per_keyframe), 3),
            "detections_first_10pc": share(slice(0, max(1, n // 10))), "detections_last_10pc": share(slice(n - max(1, n // 10), n))}


def _medians(runs: list[dict[str, Any]]) -> dict[str, Any]:
    med = lambda f: float(np.median([f(r) for r in runs]))  # noqa: E731
    return {
        "odometry_ape_m": med(lambda r: r["odometry_ape_m"]),
        "em_ape_m": med(lambda r: r["em_ape_m"]),
        "em_geometric_only_ape_m": med(lambda r: r["em_geometric_only_ape_m"]),
        "em_over_odometry": med(lambda r: r["em_ape_m"] / r["odometry_ape_m"]),
        "association_precision": med(lambda r: r["da_quality"]["precision"]),
        "association_recall": med(lambda r: r["da_quality"]["recall"]),
        "objects_mapped_fraction": med(lambda r: r["map"]["objects_mapped_fraction"]),
        "duplicate_landmarks_per_object": med(lambda r: r["map"]["duplicate_landmarks_per_object"]),
        "spurious_fraction": med(lambda r: r["map"]["spurious_fraction"]),
        "map_landmarks": med(lambda r: r["map"]["map_landmarks"]),
        "per_keyframe_cpu_last_over_first": med(lambda r: r["per_keyframe_cpu_last_over_first"]),
        "per_keyframe_cpu_last_over_middle": med(lambda r: r["per_keyframe_cpu_last_over_middle"]),
        "per_keyframe_cpu_ms_per_100_keyframes": med(lambda r: r["per_keyframe_cpu_fit"]["ms_per_100_keyframes"]),
        "per_keyframe_cpu_ms_per_detection": med(lambda r: r["per_keyframe_cpu_fit"]["ms_per_detection"]),
    }


def _summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per encoder, medians over its worlds."""
    summary: dict[str, Any] = {}
    for encoder in {r["encoder"] for r in results}:
        mine = [r for r in results if r["encoder"] == encoder]
        median = lambda rows, k: float(np.median([r[k] for r in rows]))  # noqa: E731
        keys = [k for k, v in mine[0]["slam"].items() if isinstance(v, float)]
        summary[encoder] = {
            "worlds": [r["world"] for r in mine],
            "detection_precision": median([r["detection"] for r in mine], "precision"),
            "detection_recall": median([r["detection"] for r in mine], "recall"),
            "median_3d_error_m": median([r["points"] for r in mine], "median_3d_error_m"),
            "defaults": {k: median([r["slam"] for r in mine], k) for k in keys},
        }
        if all("slam_before_issue_15" in r for r in mine):
            summary[encoder]["before_issue_15"] = {k: median([r["slam_before_issue_15"] for r in mine], k) for k in keys}
        if all("slam_centre_points" in r for r in mine):
            summary[encoder]["median_3d_error_m_centre_points"] = median([r["points_centre"] for r in mine], "median_3d_error_m")
            summary[encoder]["centre_points"] = {k: median([r["slam_centre_points"] for r in mine], k) for k in keys}
    return summary


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", nargs="+", default=list(BENCH_SEEDS), help="world seeds, N or N:photo")
    ap.add_argument("--encoders", nargs="+", default=list(ENCODERS))
    ap.add_argument("--work", type=Path, default=Path("/tmp/loss-slam-front-end-map"))
    ap.add_argument("--preset", default="paper", help="the front end's preset (slam --preset): paper | fast")
    ap.add_argument("--config", type=Path, help="a loss-slam config file for the front end (e.g. [segment] options)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="[slam] overrides, e.g. confirm_observations=3")
    ap.add_argument("--defaults-only", action="store_true",
                    help="only the [slam] defaults (with --set): no BEFORE, no centre points (a quick back-end comparison)")
    ap.add_argument("--skip-missing", action="store_true",
                    help="skip a world and encoder whose front end has not made detections yet (listed as skipped)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "front_end_map.json")
    ap.add_argument("--merge", type=Path, nargs="+", metavar="JSON",
                    help="write one document from these outputs of earlier runs (e.g. one world each, run side by side)")
    args = ap.parse_args(argv)
    if args.merge:
        return _merge(args.merge, args.out)
    overrides = {k: json.loads(v) if v[:1].isdigit() or v in ("true", "false") else v for k, v in (s.split("=", 1) for s in args.set)}
    from machine_info import machine_info

    results, skipped = [], []
    for seed in args.seeds:
        world = make_world(args.work, seed)
        for encoder in args.encoders:
            run = run_folder(args.work, world, encoder, args.preset, args.config)
            if args.skip_missing and not (run / "detections.jsonl").is_file():
                skipped.append(f"{seed} {encoder}")
                continue
            path, seconds = front_end(args.work, world, encoder, args.preset, args.config)
            detections = read_detections(path)
            frames = label_detections(world, detections)
            fx = float(world_K(world)[0, 0])
            points = point_errors(world, frames, fx)
            entry = {
                "world": seed, "encoder": encoder, "preset": args.preset, "front_end_seconds": seconds,
                "detection": detection_quality(world, frames),
                "points": {k: v for k, v in points.items() if k != "samples"},
                "slam": back_end(world, detections, frames, overrides),
            }
            if not args.defaults_only:
                entry["slam_before_issue_15"] = back_end(world, detections, frames, {**overrides, **BEFORE})
            surface = None if args.defaults_only else surface_frames(path.parent, detections)
            if surface is not None:  # the same detections with [segment] centre_points (segment/lift.py)
                centred = [frame_centres(f, fx) for f in surface]
                labelled = label_detections(world, DetectionsFile(detections.header, centred))
                entry["points_centre"] = {k: v for k, v in point_errors(world, labelled, fx).items() if k != "samples"}
                entry["slam_centre_points"] = back_end(world, detections, labelled, overrides)
            results.append(entry)
            s = entry["slam"]
            print(f"{world.name} {encoder} {args.preset}: det P/R {entry['detection']['precision']:.2f}/{entry['detection']['recall']:.2f} "
                  f"point err {points['median_3d_error_m']:.3f} m, assoc P/R {s['association_precision']:.3f}/{s['association_recall']:.3f}, "
                  f"mapped {s['objects_mapped_fraction']:.2f}, dup/obj {s['duplicate_landmarks_per_object']:.2f}, "
                  f"spurious {s['spurious_fraction']:.2f}, APE odo {s['odometry_ape_m']:.3f} EM {s['em_ape_m']:.3f} "
                  f"geo {s['em_geometric_only_ape_m']:.3f}", flush=True)
    summary = _summary(results)
    doc = {
        "bench": "front_end_map", "date": datetime.datetime.now().isoformat(timespec="seconds"), "machine": machine_info(),
        "settings": {"world": WORLD, "seeds": args.seeds, "odometry": "noisy-gt x3, seeds " + ", ".join(map(str, ODOMETRY_SEEDS)),
                     "slam_overrides": overrides, "front_end": f"loss-slam slam --preset {args.preset}",
                     "front_end_config": None if args.config is None else args.config.read_text(), "min_cover": MIN_COVER},
        "summary": summary, "skipped": skipped, "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, json.dumps(doc, indent=1) + "\n")
    print(json.dumps(summary, indent=1))


def _merge(paths: list[Path], out: Path) -> None:
    docs = [json.loads(p.read_text()) for p in paths]
    results = [r for d in docs for r in d["results"]]
    settings = dict(docs[0]["settings"], seeds=[r for d in docs for r in d["settings"]["seeds"]],
                    merged_from=[{"seeds": d["settings"]["seeds"], "date": d["date"], "machine": d["machine"]} for d in docs])
    doc = {"bench": "front_end_map", "date": max(d["date"] for d in docs), "machine": docs[0]["machine"], "settings": settings,
           "summary": _summary(results), "skipped": [x for d in docs for x in d["skipped"]], "results": results}
    write_text_atomic(out, json.dumps(doc, indent=1) + "\n")
    print(json.dumps(doc["summary"], indent=1))


if __name__ == "__main__":
    main()
