"""Benchmark: `segment` speed (s/frame) and object recall / precision on sim worlds.

    python bench/segment.py                                    # oracle features, writes bench/results/segment.json
    python bench/segment.py --encoder classic --room-texture plain,photo   # the offline default, photo rooms too
    python bench/segment.py --encoder dino_vits8 --weights W   # any registered encoder (loss_slam_cli.encoder.registry)

Frames: sim worlds (`loss_slam_cli.sim`: make_world, loop_trajectory, render) at 640x480, the TUM size, so
the paper's geometry holds (smaller side resized to 350 -> 350x467 load size, stride 4, patch 8: an
86x115 grid). Features: the oracle (segment/oracle_features.py: one code per ground-truth appearance +
Gaussian noise, saliency high on objects) at one or more noise levels, or a real encoder.

Speed: wall time of `segment_frame` (k-means + saliency vote + GrabCut + components + lifting) per frame,
median over all frames, single process, and its CPU time (process_time, all threads: the presets run the
k-means restarts on 2 threads, so an idle 2-core machine's wall time is below it); the k-means part alone is
timed (wall and CPU) on the same features. The load average is recorded: on a shared machine wall times grow
with it, CPU times much less. `against_reference`: per preset, the frames whose elbow chose the reference
preset's k (`--reference`, default paper), whose clusters (labels) and whose instance masks are the same.
Quality: a detection is a true positive when its mask (at image resolution) has IoU >= 0.5 with a
ground-truth object's visible mask (one-to-one, greedy by IoU). Recall counts the ground-truth objects the
method is meant to find: visible area >= min_area (scaled to the load size, segment/size_rules.py) and not
touching the image border. `background_detections`: detections whose mask is mostly room (floor, wall,
rug): what a textured room turns into false objects. `recall_losses`: for every eligible object missed,
the first step that lost it: "not salient" (under half of it in salient clusters), "split" (no salient
cluster and no component of the salient union is >= 0.5 IoU with it: k-means mixed it with other things),
"refine" (a cluster or the salient union had it, GrabCut / the filters / duplicate removal lost it).
Worlds: seeds that no test, default or training uses (tuning was done on 201-203; report on 301-303).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import Counter
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from loss_slam_cli.atomic import write_text_atomic
from machine_info import machine_info
from loss_slam_cli.config import ExtractConfig, SegmentConfig
from loss_slam_cli.feature_store import FrameFeatures
from loss_slam_cli.segment.cluster import cluster_descriptors
from loss_slam_cli.segment.open_set import segment_frame
from loss_slam_cli.segment.oracle_features import load_shape_for, oracle_features
from loss_slam_cli.segment.presets import apply_preset, region_rules
from loss_slam_cli.segment.resample import resize_nearest
from loss_slam_cli.segment.size_rules import size_rules
from loss_slam_cli.sim.path import loop_trajectory
from loss_slam_cli.sim.render import default_intrinsics, render
from loss_slam_cli.sim.world import make_world

IOU_MATCH = 0.5




def sim_frames(world_seeds: list[int], frames_per_world: int, width: int, height: int, room_texture: str = "plain"):
    """(world seed, rgb, depth, ids, appearance-id image, K) for evenly spaced views of each world."""
    K = default_intrinsics(width, height)
    for seed in world_seeds:
        world = make_world(seed, room_texture=room_texture)
        trajectory = loop_trajectory(frames_per_world * 3, loops=1, weave_phase=0.3 * seed)
        appearance = np.zeros(max(o.id for o in world.objects) + 1, np.int64)
        for o in world.objects:
            appearance[o.id] = 1000 + o.appearance_id
        poses = trajectory.poses()
        rng = np.random.default_rng(seed)
        for i in range(0, frames_per_world * 3, 3):
            rgb, depth, ids = render(world, poses[i], K, width, height, rng)
            yield seed, rgb, depth, ids.astype(np.int64), appearance[ids], K


def make_features(encoder, name: str, rgb: np.ndarray, regions: np.ndarray, noise: float, index: int) -> FrameFeatures:
    if name == "oracle":
        load = load_shape_for(rgb.shape[:2], 350)
        return oracle_features(regions, frame_index=index, load_shape=load, descriptor_noise=noise, seed=index)
    dense = encoder.features(rgb)
    return FrameFeatures(index, 0.0, dense.descriptors, dense.saliency, dense.load_shape, dense.patch_size, dense.stride)


def match(pred_masks: list[np.ndarray], ids: np.ndarray, eligible: set[int]) -> tuple[int, int, int, list[float]]:
    """(true positives, eligible ground truth found, detections, IoUs of the matches)."""
    pairs = []
    for p, mask in enumerate(pred_masks):
        inside = ids[mask]
        for g in np.unique(inside[inside > 0]):
            inter = np.count_nonzero(inside == g)
            union = np.count_nonzero(mask) + np.count_nonzero(ids == g) - inter
            pairs.append((inter / union, p, int(g)))
    used_p, used_g, ious = set(), set(), []
    for iou, p, g in sorted(pairs, reverse=True):
        if iou < IOU_MATCH:
            break
        if p in used_p or g in used_g:
            continue
        used_p.add(p)
        used_g.add(g)
        ious.append(iou)
    return len(used_p), len(used_g & eligible), len(pred_masks), ious


def eligible_objects(ids: np.ndarray, load_shape: tuple[int, int], min_area: int) -> set[int]:
    """Objects off the border with >= min_area px (paper's load size) once scaled to this load size."""
    min_area = size_rules(load_shape, min_area, 1, 0, 0).min_area
    scale = load_shape[0] * load_shape[1] / ids.size
    out = set()
    for g in np.unique(ids):
        if g <= 0:
            continue
        m = ids == g
        if m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any():
            continue
        if m.sum() * scale >= min_area:
            out.add(int(g))
    return out


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.count_nonzero(a & b) / max(np.count_nonzero(a | b), 1))


def recall_losses(debug, ids: np.ndarray, eligible: set[int], masks: list[np.ndarray]) -> Counter:
    """Per eligible ground-truth object: found, or the first step that lost it (module docstring)."""
    import cv2

    labels = debug.label_image
    salient = np.isin(labels, debug.salient)
    _, union = cv2.connectedComponents(salient.astype(np.uint8), connectivity=4)
    at_load = resize_nearest(ids, labels.shape)
    out: Counter = Counter()
    for g in eligible:
        truth = ids == g
        if any(_iou(m, truth) >= IOU_MATCH for m in masks):
            out["found"] += 1
            continue
        t = at_load == g
        if salient[t].mean() < 0.5:
            out["not salient"] += 1
            continue
        whole = [_iou(labels == c, t) for c in debug.salient] + [_iou(union == c, t) for c in np.unique(union[t]) if c > 0]
        out["refine" if max(whole) >= IOU_MATCH else "split"] += 1
    return out


def background_detections(masks: list[np.ndarray], ids: np.ndarray) -> int:
    """Detections whose mask is mostly room (floor, walls, rug)."""
    return sum(int(np.count_nonzero(ids[m] == 0) > 0.5 * np.count_nonzero(m)) for m in masks)


def run_preset(frames, features, cfg: SegmentConfig, reference: list | None = None) -> tuple[dict, list]:
    """The preset's figures on these frames, and per frame (clustering, instance masks) for `reference`:
    another preset's, against which the chosen k, the clusters and the instances are compared."""
    seconds, cpu_seconds, kmeans_seconds, kmeans_cpu, ks = [], [], [], [], []
    tp = found = n_det = n_eligible = n_background = 0
    ious: list[float] = []
    losses: Counter = Counter()
    kept = []
    for (seed, rgb, depth, ids, _, K), feats in zip(frames, features):
        t0, c0 = time.perf_counter(), time.process_time()
        dets, debug = segment_frame(rgb, depth, K, feats, cfg)
        seconds.append(time.perf_counter() - t0)
        cpu_seconds.append(time.process_time() - c0)
        gh, gw = feats.grid_shape
        t0, c0 = time.perf_counter(), time.process_time()
        cluster_descriptors(feats.descriptors.reshape(gh * gw, -1), k_max=cfg.k_max, elbow_ratio=cfg.elbow_ratio,
                            elbow_pick=cfg.elbow_pick, train_every=cfg.train_every, train_min=cfg.train_min,
                            niter=cfg.niter, nredo=cfg.nredo, seed=cfg.seed, threads=cfg.threads)
        kmeans_seconds.append(time.perf_counter() - t0)
        kmeans_cpu.append(time.process_time() - c0)
        ks.append(debug.clustering.k)
        kept.append((debug.clustering, [inst.mask for inst in debug.instances]))
        masks = [resize_nearest(inst.mask, ids.shape) for inst, ok in zip(debug.instances, debug.lifted) if ok]
        eligible = eligible_objects(ids, feats.load_shape, cfg.min_area)
        a, b, c, i = match(masks, ids, eligible)
        tp, found, n_det, n_eligible = tp + a, found + b, n_det + c, n_eligible + len(eligible)
        ious += i
        n_background += background_detections(masks, ids)
        losses += recall_losses(debug, ids, eligible, masks)
    out = {
        "seconds_per_frame_median": round(float(np.median(seconds)), 4),
        "seconds_per_frame_p90": round(float(np.percentile(seconds, 90)), 4),
        "cpu_seconds_per_frame_median": round(float(np.median(cpu_seconds)), 4),
        "kmeans_seconds_median": round(float(np.median(kmeans_seconds)), 4),
        "kmeans_cpu_seconds_median": round(float(np.median(kmeans_cpu)), 4),
        "rest_seconds_median (GrabCut, components, lifting)": round(float(np.median(np.subtract(seconds, kmeans_seconds))), 4),
        "rest_cpu_seconds_median (GrabCut, components, lifting)": round(float(np.median(np.subtract(cpu_seconds, kmeans_cpu))), 4),
        "k_median": float(np.median(ks)),
        "detections": n_det,
        "eligible_ground_truth": n_eligible,
        "precision": round(tp / n_det, 4) if n_det else None,
        "recall": round(found / n_eligible, 4) if n_eligible else None,
        "mean_iou_of_matches": round(float(np.mean(ious)), 4) if ious else None,
        "background_detections": n_background,
        "recall_losses": dict(sorted(losses.items())),
    }
    if reference is not None:
        out["against_reference"] = same_as(reference, kept)
    return out, kept


def same_as(reference: list, kept: list) -> dict:
    """Frames whose elbow chose the reference's k, whose clusters (labels) and whose instances are the same."""
    same_k = sum(a.k == b.k for (a, _), (b, _) in zip(reference, kept))
    same_labels = sum(a.k == b.k and np.array_equal(a.labels, b.labels) for (a, _), (b, _) in zip(reference, kept))
    same_instances = sum(len(ma) == len(mb) and all(np.array_equal(x, y) for x, y in zip(ma, mb))
                         for (_, ma), (_, mb) in zip(reference, kept))
    return {"frames": len(kept), "same_k": same_k, "same_clusters": same_labels, "same_instances": same_instances}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--encoder", default="oracle", help="oracle, or a registered encoder name")
    ap.add_argument("--weights", default="", help="weights file for a real encoder")
    ap.add_argument("--encoder-preset", default="paper", help="the encoder's extract preset")
    ap.add_argument("--oracle-noise", default="0.3,1.0", help="oracle descriptor noise levels (comma-separated)")
    ap.add_argument("--worlds", default="301,302,303", help="sim world seeds (comma-separated)")
    ap.add_argument("--room-texture", default="plain", help="plain and/or photo (comma-separated): one block each")
    ap.add_argument("--frames", type=int, default=6, help="views per world")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--presets", default="authors,paper,fast")
    ap.add_argument("--variants", default="",
                    help="extra configurations over the paper defaults, ';'-separated FIELD=VALUE lists ('' for none)")
    ap.add_argument("--reference", default="paper",
                    help="preset run first whose k, clusters and instances the others are compared with")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "segment.json"))
    args = ap.parse_args(argv)

    info = machine_info()
    worlds = [int(s) for s in args.worlds.split(",")]
    encoder = None
    levels = [float(x) for x in args.oracle_noise.split(",")] if args.encoder == "oracle" else [None]
    if args.encoder != "oracle":
        from loss_slam_cli.encoder.registry import build_encoder

        encoder = build_encoder(ExtractConfig(encoder=args.encoder, weights=args.weights, preset=args.encoder_preset))

    names = [p for p in args.presets.split(",") if p]
    names.sort(key=lambda p: p != args.reference)  # the reference first
    configs = {p: apply_preset(SegmentConfig(preset=p)) for p in names}
    for spec in filter(None, args.variants.split(";")):
        fields = dict(kv.split("=", 1) for kv in spec.split(","))
        typed = {k: type(getattr(SegmentConfig(), k))(v) for k, v in fields.items()}
        configs[spec] = apply_preset(replace(SegmentConfig(), **typed))

    results = {}
    for texture in filter(None, args.room_texture.split(",")):
        frames = list(sim_frames(worlds, args.frames, args.width, args.height, texture))
        frames_info = {"count": len(frames), "size": [args.width, args.height], "worlds": args.worlds,
                       "room_texture": texture}
        for level in levels:
            label = args.encoder if level is None else f"oracle(descriptor_noise={level})"
            label += "" if texture == "plain" else f", {texture} room"
            t0 = time.perf_counter()
            features = [make_features(encoder, args.encoder, f[1], f[4], level or 0.0, i) for i, f in enumerate(frames)]
            feature_seconds = (time.perf_counter() - t0) / len(frames)
            f0 = features[0]
            results[label] = {
                "frames": {**frames_info, "load_shape": list(f0.load_shape),
                           "grid": f"{f0.grid_shape[0]}x{f0.grid_shape[1]}, stride {f0.stride}, patch {f0.patch_size}"},
                "feature_seconds_per_frame": round(feature_seconds, 4),
                "load_average_at_start": list(os.getloadavg()),
            }
            kept: dict[str, list] = {}
            for name, cfg in configs.items():
                ref = kept.get(args.reference) if name != args.reference else None
                results[label][name], kept[name] = run_preset(frames, features, cfg, ref)
                if ref is not None:
                    results[label][name]["against_reference"]["reference"] = args.reference
                print(label, name, json.dumps(results[label][name]), flush=True)
    info["load_average_at_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    for r in results.values():
        r["machine"] = info

    # one file for every encoder benchmarked: a run replaces its own entries and keeps the others
    out = Path(args.out)
    try:
        previous = json.loads(out.read_text(encoding="utf-8")).get("results", {})
    except (OSError, ValueError):
        previous = {}
    merged = {**previous, **results}
    doc = {
        "benchmark": "segment",
        "goal": "<= 0.3 s/frame at the paper preset on 2 cores, k-means + GrabCut included",
        "quality": f"recall / precision at IoU >= {IOU_MATCH} against the sim's ground-truth masks",
        "configs": {name: asdict(cfg) for name, cfg in configs.items()},
        "region_rules": {name: asdict(region_rules(cfg.preset)) for name, cfg in configs.items()},  # GrabCut's size, ...
        "results": merged,
    }
    write_text_atomic(out, json.dumps(doc, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
