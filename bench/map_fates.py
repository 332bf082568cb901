"""What happened to each object, spurious landmark and duplicate of bench/front_end_map.py's maps
(bench/results/map_fates.json; docs/slam.md "Why objects go unmapped").

    python bench/map_fates.py --work /tmp/fem --seeds 4301 4302:photo      # the worlds front_end_map.py made
    python bench/map_fates.py --work /tmp/fem --set confirm_window=6       # with [slam] overrides

For each world (its cached run folder: the front end is not rerun) and noisy-gt x3 odometry seed, the back end
runs in-process at the [slam] defaults on the labelled detections (front_end_map.py label_detections), and
each ground-truth object that some detection came from gets one fate:
- mapped: a map landmark stands for it (its detections' majority);
- detected_once: one detection in the whole run;
- absorbed: its detections sit mostly on a map landmark of another object (or of nothing);
- merged_away: a landmark of it was merged into another object's;
- never_confirmed: every landmark of it was discarded unconfirmed; `why` says, for each of its detections
  after its first that made a new landmark instead of re-observing its earlier one: expired (the earlier
  landmark's window had passed: the two detections were more than confirm_window apart), latent or
  mahalanobis (the gate that stopped the earlier landmark), same_frame (another detection took it),
  out_of_radius (the earlier landmark was not within the search radius);
and the gaps between its consecutive detections (s). Each spurious map landmark (its majority label is no
object) gets what lies in its detections' boxes in the instance mask: room (mostly room surface), objects
(>= 2 objects each covering >= 15 % of the box), or partial (one object, under front_end_map.MIN_COVER of the
detection). Each duplicate (a mapped object's second landmark) gets the merge tests' view of the pair at the end:
co-observed share, cosine, distance, D^2 of the position gate, the two landmarks' sizes (median width of their
detections, m: what merge_coincident_share scales with) and a kind: side_by_side (seen with the main landmark
in some keyframe: a part the front end did not join), close (< 0.25 m, never seen with it: another look) or far.
`wrong_merges`: the back end's merges whose two sides stood for different ground-truth objects (or one for none).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from front_end_map import ODOMETRY_SEEDS, _masks, label_detections, make_world, world_K  # noqa: E402

from loss_slam_cli.atomic import write_text_atomic  # noqa: E402
from loss_slam_cli.config import SlamConfig  # noqa: E402
from loss_slam_cli.detections import read_detections  # noqa: E402
from loss_slam_cli.odometry.keyframes import OdometrySpec, keyframe_odometry  # noqa: E402
from loss_slam_cli.pipeline.backend_loop import odometry_noise  # noqa: E402
from loss_slam_cli.pipeline.slam_run import focal_length, slam_params  # noqa: E402
from loss_slam_cli.slam.backend import Backend  # noqa: E402
from loss_slam_cli.slam.graph import landmark_key  # noqa: E402
from loss_slam_cli.trajectory import read_tum  # noqa: E402


def run(world: Path, detections, frames, overrides: dict[str, Any], seed: int) -> tuple[Backend, Any]:
    gt = read_tum(world / "groundtruth.txt")
    cfg = dataclasses.replace(SlamConfig(), **overrides)
    stamps = np.array([f.timestamp for f in frames])
    odometry = keyframe_odometry(OdometrySpec("noisy-gt", multiplier=3, seed=seed), stamps, dataset_odometry=None,
                                 groundtruth=gt, sigma_rotation=0.0, sigma_translation=0.0,
                                 noisy_gt_base_std=cfg.noisy_gt_base_std, max_gap=1.0)
    params = slam_params(cfg, focal_length(cfg, detections, world_K(world)), detections.header)
    backend = Backend(params, detections.latent_dim, odometry_noise(odometry))
    for f, frame in enumerate(frames):
        if odometry.valid[f]:
            backend.add_keyframe(frame.timestamp, odometry.poses[f], frame.objects, frame.frame_index)
    return backend, backend.finish()


def _alive(rec, keyframe: int) -> bool:
    return rec.first_seen <= keyframe and (rec.retired_at is None or keyframe < rec.retired_at)


def object_fates(backend: Backend, result) -> list[dict[str, Any]]:
    records = backend._map.records
    assoc = result.associations
    stands: dict[int, Counter] = {}
    for a in assoc:
        stands.setdefault(a.landmark, Counter())[a.gt_object_id] += 1
    majority = {l: min(c, key=lambda g: (-c[g], g is None, g or 0)) for l, c in stands.items()}
    on_map = {l for l in stands if records[l].status == "confirmed"}
    merged_into = {m["merged"]: m for m in result.merges}
    out = []
    for o in sorted({a.gt_object_id for a in assoc if a.gt_object_id is not None}):
        mine = [a for a in assoc if a.gt_object_id == o]
        stamps = [a.timestamp for a in mine]
        entry: dict[str, Any] = {"object": o, "detections": len(mine), "keyframes": len({a.keyframe for a in mine}),
                                 "gaps_s": [round(b - a, 2) for a, b in zip(stamps, stamps[1:]) if b - a > 1e-6],
                                 "landmarks": sorted({a.landmark for a in mine})}
        homes = Counter(a.landmark for a in mine)
        if any(l in on_map and majority[l] == o for l in homes):
            entry["fate"] = "mapped"
        elif len(mine) == 1:
            entry["fate"] = "detected_once"
        elif any(merged_into.get(a.decided_landmark, {}).get("gt_object_kept") not in (None, o) for a in mine):
            entry["fate"] = "merged_away"
        elif any(l in on_map for l in homes):
            entry["fate"] = "absorbed"
            entry["absorbed_by"] = [majority[l] for l in homes if l in on_map]
        else:
            entry["fate"] = "never_confirmed"
            entry["why"] = _why_new(mine, records)
        out.append(entry)
    return out


def _why_new(mine, records) -> list[str]:
    """For each detection after the object's first that made a new landmark: what became of its earlier one."""
    why = []
    earlier: list[int] = []
    for a in mine:
        if a.decision == "new_landmark" and earlier:
            live = [j for j in earlier if _alive(records[j], a.keyframe)]
            if not live:
                why.append("expired")
            else:
                seen = {c.decided_landmark: c.outcome for c in a.candidates}
                outcomes = [seen[j] for j in live if j in seen]
                why.append(outcomes[0] if outcomes else "out_of_radius")
        earlier.append(a.decided_landmark)
    return why


def spurious(world: Path, frames, backend: Backend, result, min_cover: float = 0.3) -> list[dict[str, Any]]:
    records = backend._map.records
    masks = _masks(world)
    by_frame = {f.frame_index: f for f in frames}
    groups: dict[int, list] = {}
    for a in result.associations:
        groups.setdefault(a.landmark, []).append(a)
    out = []
    for l, dets in sorted(groups.items()):
        labels = Counter(a.gt_object_id for a in dets)
        if records[l].status != "confirmed" or min(labels, key=lambda g: (-labels[g], g is None, g or 0)) is not None:
            continue
        kinds = Counter()
        for a in dets:
            if a.gt_object_id is not None:
                continue
            f = by_frame[a.frame_index]
            d = f.objects[a.detection]
            ids = cv2.imread(str(masks[round(f.timestamp, 6)]), cv2.IMREAD_UNCHANGED)
            x0, y0, x1, y1 = d.bbox
            box = ids[y0:y1, x0:x1]
            share = {int(k): float((box == k).mean()) for k in np.unique(box)}
            objs = [k for k, s in share.items() if k > 0 and s >= 0.15]
            kinds["objects" if len(objs) >= 2 else "partial" if objs else "room"] += 1
        out.append({"landmark": l, "detections": len(dets), "labels": {str(k): v for k, v in labels.items()}, "boxes": dict(kinds)})
    return out


def duplicates(backend: Backend, result, fates: list[dict[str, Any]]) -> list[dict[str, Any]]:
    records, graph, lmap = backend._map.records, backend._graph, backend._map
    stands: dict[int, Counter] = {}
    for a in result.associations:
        stands.setdefault(a.landmark, Counter())[a.gt_object_id] += 1
    out = []
    for f in fates:
        if f["fate"] != "mapped":
            continue
        mine = [l for l in f["landmarks"] if records[l].status == "confirmed"
                and min(stands[l], key=lambda g: (-stands[l][g], g is None, g or 0)) == f["object"]]
        if len(mine) < 2:
            continue
        mine.sort(key=lambda l: -stands[l][f["object"]])
        main = mine[0]
        for l in mine[1:]:
            ka, kb = records[main].keyframes, records[l].keyframes
            marginal = graph.joint_marginal([landmark_key(main), landmark_key(l)])
            A, B = landmark_key(main), landmark_key(l)
            S = marginal.at(A, A) + marginal.at(B, B) - marginal.at(A, B) - marginal.at(B, A)
            d = graph.point(main) - graph.point(l)
            out.append({"object": f["object"], "main": main, "duplicate": l, "detections": [stands[main][f["object"]], stands[l][f["object"]]],
                        "co_observed_share": round(len(ka & kb) / min(len(ka), len(kb)), 3),
                        "cosine": round(float(lmap.latent(main) @ lmap.latent(l)), 3),
                        "distance_m": round(float(np.linalg.norm(d)), 3), "d2": round(float(d @ np.linalg.solve(S, d)), 2),
                        "sizes_m": [round(lmap.size(main), 3), round(lmap.size(l), 3)],
                        "kind": _duplicate_kind(len(ka & kb), float(np.linalg.norm(d)))})
    return out


def _duplicate_kind(shared: int, distance: float) -> str:
    """side_by_side: a part the front end did not join (seen with its sibling); else another look within a
    part's reach of the main landmark (close, < 0.25 m) or one far off it (far: its points miss the object)."""
    return "side_by_side" if shared else "close" if distance < 0.25 else "far"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", nargs="+", default=["4301", "4302:photo"])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--encoder", default="classic")
    ap.add_argument("--odometry-seeds", type=int, nargs="+", default=list(ODOMETRY_SEEDS))
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "map_fates.json")
    args = ap.parse_args(argv)
    overrides = {k: json.loads(v) if v[:1].isdigit() or v in ("true", "false") else v for k, v in (s.split("=", 1) for s in args.set)}
    worlds = []
    totals: Counter = Counter()
    for spec in args.seeds:
        world = make_world(args.work, spec)
        detections = read_detections(args.work / "runs" / f"{world.name}-{args.encoder}" / "detections.jsonl")
        frames = label_detections(world, detections)
        for seed in args.odometry_seeds:
            backend, result = run(world, detections, frames, overrides, seed)
            fates = object_fates(backend, result)
            entry = {"world": spec, "odometry_seed": seed, "objects": fates, "spurious": spurious(world, frames, backend, result),
                     "duplicates": duplicates(backend, result, fates),
                     "wrong_merges": [m for m in result.merges if m["gt_object_kept"] != m["gt_object_merged"]]}
            worlds.append(entry)
            counts = Counter(f["fate"] for f in fates)
            whys = Counter(w for f in fates for w in f.get("why", []))
            boxes = Counter()
            for s in entry["spurious"]:
                boxes.update(s["boxes"])
            totals.update(counts)
            kinds = Counter(d["kind"] for d in entry["duplicates"])
            print(f"{spec} seed {seed}: {dict(counts)}; never-confirmed why {dict(whys)}; spurious {len(entry['spurious'])} "
                  f"(boxes {dict(boxes)}); duplicates {len(entry['duplicates'])} {dict(kinds)}; "
                  f"wrong merges {len(entry['wrong_merges'])}", flush=True)
    doc = {"bench": "map_fates", "settings": {"seeds": args.seeds, "encoder": args.encoder, "odometry_seeds": args.odometry_seeds,
                                             "slam_overrides": overrides}, "totals": dict(totals), "worlds": worlds}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
