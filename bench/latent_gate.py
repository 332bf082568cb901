"""Latent and point statistics of the real front end, per encoder, for the back end's gates
(bench/results/latent_gate.json; the numbers go into each encoder's description, see docs/slam.md).

    python bench/latent_gate.py                       # calibration worlds 4101, 4102; classic and tiny_dino
    python bench/latent_gate.py --work /tmp/fem       # reuse bench/front_end_map.py's worlds and run folders
    python bench/latent_gate.py --seeds 4101 4102:photo --encoders classic --write-manifest   # into models/classic.json
    python bench/latent_gate.py --seeds 4101 4102 --encoders classic --preset fast --write-manifest  # fast's block

Worlds of the sample's shape (bench/front_end_map.py's WORLD), seeds no test, default, training or benchmark
uses; the front end at its defaults or `--preset`'s; each detection labelled with its ground-truth object
(front_end_map.py).
- cosine similarity, as the latent gate sees it: a detection's latent against the mean latent of the other
  detections of its own object (re-observation) and of every other object (different objects: split into
  other-looking, i.e. another appearance, and look-alikes, the sim's repeated textures); and against the mean
  of its object's earlier detections only (what a landmark holds when the detection arrives), by how many
  those are (`re_observation_by_detections`: 1, 2, 3 or more);
- alpha at a false-match rate FMR: the cosine that FMR of the other-looking pairs within the search radius
  (the candidates the gate sees) exceed, and the share of re-observations it keeps; the encoder's `alpha` is
  the lower of the threshold at FMR 0.05 and the one that keeps 90 % of re-observations against the mean of
  their object's earlier detections (what the gate compares: a landmark's running mean when the detection
  arrives; the leave-one-out mean of all the others, the rule's statistic before 2026-12-17, knows the
  detections still to come and agrees more): a latent false match still has to pass the Mahalanobis gate, a
  missed re-observation always makes a new landmark;
- point noise about each object's mean detected point (what a landmark converges to): bearing deviation
  (rad; per axis, the Rayleigh sigma whose 95 % quantile is the angles' 95 % quantile) and range deviation
  (m: per range quartile the normal sigma whose central 95 % holds 95 % of the deviations, fitted as
  a + b r^2). 95 %, not the median: the deviations have heavy tails (partial masks, parts of objects).
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import norm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from front_end_map import WORLD, front_end, label_detections, make_world, world_name  # noqa: E402

from loss_slam_cli.atomic import write_text_atomic  # noqa: E402
from loss_slam_cli.config import SlamConfig  # noqa: E402
from loss_slam_cli.detections import read_detections  # noqa: E402
from loss_slam_cli.encoder.gate_statistics import stored_blocks  # noqa: E402
from loss_slam_cli.trajectory import read_tum  # noqa: E402

CALIBRATION_SEEDS = (4101, 4102)
FALSE_MATCH_RATES = (0.01, 0.05, 0.1)
FALSE_MATCH_RATE, MISS_RATE = 0.05, 0.1  # the stated rule: alpha = min(threshold at FMR, threshold at miss rate)
SEARCH_RADIUS = SlamConfig().search_radius
# point noise: the normal that covers this share of the deviations (not the robust core's: partial masks and
# parts give heavy tails, and a sigma fitted to the core made EM worse on dev worlds 4401-4402, docs/slam.md)
COVERED = 0.95
QUANTILES = (0.01, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95, 0.99)


def _collect(world: Path, frames, seed: int) -> list[dict[str, Any]]:
    """Per labelled detection: object, appearance, latent, world point, camera pose, bearing, range."""
    objects = {o["id"]: o for o in json.loads((world / "objects.json").read_text())["objects"]}
    gt = read_tum(world / "groundtruth.txt")
    index = {round(t, 6): k for k, t in enumerate(gt.timestamps)}
    poses = gt.poses()
    out = []
    for f in frames:
        T = poses[index[round(f.timestamp, 6)]]
        for d in f.objects:
            if d.gt_object_id is not None:
                out.append({"object": (seed, d.gt_object_id), "appearance": objects[d.gt_object_id]["appearance_id"],
                            "center": np.asarray(objects[d.gt_object_id]["center"]),
                            "latent": d.latent, "world": T[:3, :3] @ d.point + T[:3, 3], "T": T,
                            "bearing": d.bearing, "range": d.range})
    return out


def cosines(dets: list[dict[str, Any]], radius: float) -> dict[str, np.ndarray]:
    """Detection vs leave-one-out mean of its own object, and vs the mean of every other object (those within
    `radius` of it, the candidates the gate sees, apart)."""
    ids = sorted({d["object"] for d in dets})
    sums = {o: np.sum([d["latent"] for d in dets if d["object"] == o], axis=0) for o in ids}
    app = {d["object"]: d["appearance"] for d in dets}
    center = {d["object"]: d["center"] for d in dets}
    same, other, alike, near = [], [], [], []
    unit = lambda v: v / max(np.linalg.norm(v), 1e-12)  # noqa: E731
    for d in dets:
        own = sums[d["object"]] - d["latent"]
        if np.linalg.norm(own) > 1e-9:
            same.append(float(d["latent"] @ unit(own)))
        for o in ids:
            if o != d["object"]:
                cos = float(d["latent"] @ unit(sums[o]))
                (alike if app[o] == d["appearance"] else other).append(cos)
                if app[o] != d["appearance"] and np.linalg.norm(center[o] - d["center"]) <= radius:
                    near.append(cos)
    return {"same_object": np.array(same), "other_looking": np.array(other), "other_looking_nearby": np.array(near),
            "look_alikes": np.array(alike)}


def by_detections(dets: list[dict[str, Any]], buckets: int = 3) -> dict[str, np.ndarray]:
    """Detection vs the mean latent of its object's earlier detections (in time), by their number (1, 2, ...,
    the last bucket: that many or more)."""
    sums: dict[Any, np.ndarray] = {}
    count: dict[Any, int] = {}
    out: dict[str, list[float]] = {str(n): [] for n in range(1, buckets + 1)}
    for d in dets:  # in time order (front_end_map.label_detections keeps the file's order)
        o = d["object"]
        if o in sums and np.linalg.norm(sums[o]) > 1e-9:
            out[str(min(count[o], buckets))].append(float(d["latent"] @ (sums[o] / np.linalg.norm(sums[o]))))
        sums[o] = sums.get(o, 0.0) + d["latent"]
        count[o] = count.get(o, 0) + 1
    return {k: np.asarray(v) for k, v in out.items()}


def point_noise(dets: list[dict[str, Any]]) -> dict[str, float]:
    """Spread of detections about their object's mean detected point, in bearing and range."""
    means = {o: np.mean([d["world"] for d in dets if d["object"] == o], axis=0) for o in {d["object"] for d in dets}}
    angles, dr, ranges = [], [], []
    for d in dets:
        T = d["T"]
        p = T[:3, :3].T @ (means[d["object"]] - T[:3, 3])
        angles.append(float(np.arccos(np.clip(d["bearing"] @ p / np.linalg.norm(p), -1.0, 1.0))))
        dr.append(float(d["range"] - np.linalg.norm(p)))
        ranges.append(float(np.linalg.norm(p)))
    a, b = _range_model(np.asarray(ranges), np.asarray(dr))
    return {
        "bearing_sigma_rad": round(float(np.quantile(angles, COVERED) / np.sqrt(-2 * np.log(1 - COVERED))), 5),
        "range_sigma_m": round(a, 4),
        "range_sigma_quadratic": round(b, 5),
        "detections": len(dets),
    }


def _covering_std(x: np.ndarray) -> float:
    """The std of the normal whose central COVERED interval holds that share of x about its median."""
    return float(np.quantile(np.abs(x - np.median(x)), COVERED) / norm.ppf(0.5 + COVERED / 2))


def _range_model(ranges: np.ndarray, errors: np.ndarray, bins: int = 4) -> tuple[float, float]:
    """sigma(r) = a + b r^2 (a, b >= 0) fitted to the robust std of the range deviation in range quartiles."""
    edges = np.quantile(ranges, np.linspace(0, 1, bins + 1))
    r2, sd = [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (ranges >= lo) & (ranges <= hi)
        if sel.sum() >= 10:
            r2.append(float(np.median(ranges[sel]) ** 2))
            sd.append(_covering_std(errors[sel]))
    if len(r2) >= 2:
        b, a = np.polyfit(r2, sd, 1)
        if b >= 0 and a >= 0:
            return float(a), float(b)
    return _covering_std(errors), 0.0


def gate_statistics(c: dict[str, np.ndarray], by_count: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
    q = lambda x: {f"q{int(p * 100):02d}": round(float(np.quantile(x, p)), 4) for p in QUANTILES} if len(x) else {}  # noqa: E731
    thresholds = {}
    for fmr in FALSE_MATCH_RATES:
        alpha = float(np.quantile(c["other_looking_nearby"], 1.0 - fmr))
        thresholds[str(fmr)] = {"alpha": round(alpha, 4), "re_observations_kept": round(float((c["same_object"] > alpha).mean()), 4),
                                "re_observations_kept_gate_view": round(float((c["same_object_earlier"] > alpha).mean()), 4),
                                "look_alikes_passed": round(float((c["look_alikes"] > alpha).mean()), 4) if len(c["look_alikes"]) else None}
    at_fmr = float(np.quantile(c["other_looking_nearby"], 1.0 - FALSE_MATCH_RATE))
    at_miss = float(np.quantile(c["same_object_earlier"], MISS_RATE))
    alpha = min(at_fmr, at_miss)
    extra = {}
    if by_count:
        extra["re_observation_by_detections"] = {
            n: {"pairs": int(len(v)), "miss_rate_threshold": round(float(np.quantile(v, MISS_RATE)), 4), **q(v)}
            for n, v in by_count.items() if len(v)}
    return {
        "alpha": round(alpha, 3),
        "rule": f"min(cosine exceeded by {FALSE_MATCH_RATE:g} of other-looking neighbours = {at_fmr:.3f}, "
                f"cosine keeping {1 - MISS_RATE:g} of re-observations against their earlier detections = {at_miss:.3f})",
        "false_match_rate_at_alpha": round(float((c["other_looking_nearby"] > alpha).mean()), 4),
        "re_observations_kept_at_alpha": round(float((c["same_object_earlier"] > alpha).mean()), 4),
        "pairs": {k: int(len(v)) for k, v in c.items()},
        "quantiles": {k: q(v) for k, v in c.items()},
        "at_false_match_rate": thresholds,
        **extra,
    }


def manifest_block(encoder: str, stats: dict[str, Any], noise: dict[str, float], settings: dict[str, Any],
                   seeds: list[str]) -> dict[str, Any]:
    """The `gate_statistics` an encoder's manifest holds (encoder/gate_statistics.py reads it)."""
    q = stats["quantiles"]
    latent = {
        "alpha": stats["alpha"], "rule": stats["rule"], "false_match_rate_at_alpha": stats["false_match_rate_at_alpha"],
        "re_observation_cosine": {k: q["same_object_earlier"][k] for k in ("q05", "q10", "q25", "q50", "q90")},
        "other_looking_neighbour_cosine": {k: q["other_looking_nearby"][k] for k in ("q10", "q50", "q75", "q90", "q95")},
    }
    return {
        "encoder": encoder,
        "measured_with": {k: settings[k] for k in ("load_size", "stride")},
        "measured_on": f"sim worlds {', '.join(seeds)} (84 keyframes at 5 Hz, 3 laps, 20 objects, 320x240), "
                       f"{noise['detections']} detections; bench/latent_gate.py, {datetime.date.today().isoformat()}",
        "latent": latent,
        "point_noise": {k: noise[k] for k in ("bearing_sigma_rad", "range_sigma_m", "range_sigma_quadratic")},
    }


def write_manifest(encoder: str, block: dict[str, Any]) -> Path:
    """block into models/ENCODER.json's gate_statistics, in place of the block measured with the same settings
    (the others kept; the file is made for an encoder without weights)."""
    path = ROOT / "loss_slam_cli" / "models" / f"{encoder}.json"
    text = path.read_text(encoding="utf-8") if path.is_file() else ""
    doc = json.loads(text) if text else {"name": encoder}
    kept = [b for b in stored_blocks(doc) if b.get("measured_with") != block["measured_with"]]
    doc["gate_statistics"] = kept + [block]
    indent = 2 if text.startswith('{\n  "') else 1  # the file's own (a shipped model's manifest: train-encoder's)
    write_text_atomic(path, json.dumps(doc, indent=indent) + "\n")
    return path


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", nargs="+", default=[str(s) for s in CALIBRATION_SEEDS], help="world seeds, N or N:photo")
    ap.add_argument("--encoders", nargs="+", default=["classic", "tiny_dino"])
    ap.add_argument("--preset", default="paper", help="the front end's preset (slam --preset): paper | fast")
    ap.add_argument("--work", type=Path, default=Path("/tmp/loss-slam-front-end-map"))
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "latent_gate.json")
    ap.add_argument("--write-manifest", action="store_true", help="store the statistics in loss_slam_cli/models/ENCODER.json")
    args = ap.parse_args(argv)
    from machine_info import machine_info

    per_encoder = {}
    for encoder in args.encoders:
        dets_all: list[dict[str, Any]] = []
        cos_all: dict[str, list[float]] = {"same_object": [], "same_object_earlier": [], "other_looking": [],
                                           "other_looking_nearby": [], "look_alikes": []}
        count_all: dict[str, list[float]] = {}
        for spec in args.seeds:
            world = make_world(args.work, spec)
            path, _ = front_end(args.work, world, encoder, args.preset, None)
            detections = read_detections(path)
            dets = _collect(world, label_detections(world, detections), world_name(spec)[0])
            dets_all.extend(dets)
            for k, v in cosines(dets, SEARCH_RADIUS).items():
                cos_all[k].extend(v.tolist())
            for k, v in by_detections(dets).items():
                count_all.setdefault(k, []).extend(v.tolist())
                cos_all["same_object_earlier"].extend(v.tolist())
        stats = gate_statistics({k: np.asarray(v) for k, v in cos_all.items()}, {k: np.asarray(v) for k, v in count_all.items()})
        noise = point_noise(dets_all)
        per_encoder[encoder] = {"latent": stats, "point_noise": noise, "settings": detections.header.get("encoder")}
        print(encoder, stats["rule"], json.dumps(stats.get("re_observation_by_detections")), json.dumps(noise), flush=True)
        if args.write_manifest:
            block = manifest_block(encoder, stats, noise, detections.header["encoder"], args.seeds)
            print("wrote", write_manifest(encoder, block))
    doc = {"bench": "latent_gate", "date": datetime.datetime.now().isoformat(timespec="seconds"), "machine": machine_info(),
           "settings": {"world": WORLD, "seeds": args.seeds, "front_end": f"loss-slam slam --preset {args.preset}"},
           "encoders": per_encoder}
    write_text_atomic(args.out, json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
