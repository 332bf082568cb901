"""Encoders side by side on sim worlds none of them was trained on (bench/results/encoder.json).

    python bench/encoder.py                      # the shipped tiny_dino, classic, a random ViT, raw patches
    python bench/encoder.py --tiny my_vit.pth    # another train-encoder model in the tiny_dino slot
    python bench/encoder.py --worlds 3 --frames 3 --presets fast   # quicker

Frames are rendered at 640x480 from worlds of seeds BENCH_SEEDS (train-encoder's model saw seeds 1000+),
evenly along two laps of the robot's loop, so that each place (and its objects) is seen twice.
Per encoder and preset:
(a) recall: the share of ground-truth objects with >= 2,000 visible pixels that `segment` (paper settings)
    returns as a detection with IoU >= 0.5 at load size; precision: the share of detections that match one;
(b) ROC AUC of cosine similarity between object embeddings, pairs from different frames of one world,
    positive when both objects have the same appearance (texture): (b1) the mean descriptor inside each
    ground-truth mask (segmentation-independent, as the issue measured); (b2) the pipeline's latent (the
    k-means centroid of the detection's cluster) of each matched detection.
(c) end to end: a sim world of the sample's shape (seed 77, 84 keyframes, 3 loops, 320x240), extract +
    segment with tiny_dino and classic at their chosen presets, then `loss-slam experiment noise-sweep`
    (odometry noise x1..5, unaligned translation APE of noisy odometry, geometric-only and open-set ML/MM/EM).
`raw_patches` (8x8 RGB patches, ImageNet-normalised) has no saliency of its own: it borrows classic's.
`oracle` (ground-truth region codes, segment/oracle_features.py) is segment's own ceiling on these frames
(its codes are per object, not per appearance, so its AUC says nothing):
segment drops components touching the image border and those under min_area at load size, so (a) is also
given over the objects that do not touch the border.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from loss_slam_cli.atomic import write_text_atomic  # noqa: E402
from loss_slam_cli.config import ExtractConfig, SegmentConfig  # noqa: E402
from loss_slam_cli.encoder.base import DenseFeatures  # noqa: E402
from loss_slam_cli.encoder.classic import (  # noqa: E402
    CLASSIC_PRESETS, ClassicEncoder, ClassicParams, grid_shape, resize_to_load_size,
)
from loss_slam_cli.encoder.dino import DenseSettings, ViTDenseEncoder  # noqa: E402
from loss_slam_cli.encoder.presets import apply_preset  # noqa: E402
from loss_slam_cli.encoder.shipped import build_tiny_dino, tiny_dino_presets  # noqa: E402
from loss_slam_cli.feature_store import FrameFeatures  # noqa: E402
from loss_slam_cli.encoder.vit import VisionTransformer  # noqa: E402
from loss_slam_cli.segment.open_set import segment_frame  # noqa: E402
from loss_slam_cli.segment.presets import apply_preset as segment_preset  # noqa: E402
from loss_slam_cli.sim.path import loop_trajectory  # noqa: E402
from loss_slam_cli.sim.render import default_intrinsics, render  # noqa: E402
from loss_slam_cli.sim.world import make_world  # noqa: E402

BENCH_SEEDS = (11, 22, 33, 44, 55, 66)
WIDTH, HEIGHT = 640, 480
MIN_VISIBLE_PX = 2000
IOU_MATCH = 0.5


@dataclass
class BenchFrame:
    world: int
    index: int
    rgb: np.ndarray
    depth: np.ndarray
    ids: np.ndarray
    K: np.ndarray
    appearance: dict[int, int]  # object id -> appearance id


def render_frames(seeds: tuple[int, ...], per_world: int) -> list[BenchFrame]:
    K = default_intrinsics(WIDTH, HEIGHT)
    out = []
    for seed in seeds:
        world = make_world(seed)
        app = {o.id: o.appearance_id for o in world.objects}
        # two laps: every place is seen twice (as a SLAM revisit), from a slightly different viewpoint
        poses = loop_trajectory(max(per_world, 2), loops=2).poses()[:per_world]
        for i, T in enumerate(poses):
            rgb, depth, ids = render(world, T, K, WIDTH, HEIGHT, np.random.default_rng([seed, i]))
            out.append(BenchFrame(seed, i, rgb, depth, ids, K, app))
    return out


class RawPatchEncoder:
    """The plainest descriptor: a patch's own pixels (8x8x3, ImageNet-normalised), with classic's saliency."""

    def __init__(self, load_size: int, stride: int, patch: int = 8):
        self.name = "raw_patches"
        self.load_size, self.stride, self.patch = load_size, stride, patch
        self._saliency = ClassicEncoder(ClassicParams(load_size=load_size, stride=stride))

    def describe(self) -> dict[str, Any]:
        return {"encoder": self.name, "load_size": self.load_size, "stride": self.stride, "patch_size": self.patch}

    def features(self, rgb: np.ndarray) -> DenseFeatures:
        img = resize_to_load_size(rgb, self.load_size).astype(np.float32) / 255.0
        img = (img - np.array([0.485, 0.456, 0.406], np.float32)) / np.array([0.229, 0.224, 0.225], np.float32)
        t = torch.from_numpy(img).permute(2, 0, 1)[None]
        cols = torch.nn.functional.unfold(t, self.patch, stride=self.stride)[0].T  # (cells, 3 * p * p)
        gh, gw = grid_shape(img.shape[0], img.shape[1], self.patch, self.stride)
        desc = cols.reshape(gh, gw, -1).numpy().astype(np.float32)
        sal = self._saliency.features(rgb).saliency
        return DenseFeatures(desc, sal, img.shape[:2], self.patch, self.stride)


def tiny_config(preset: str, weights: str) -> ExtractConfig:
    cfg = ExtractConfig(encoder="tiny_dino", preset=preset, weights=weights, dtype="float32")
    return apply_preset(cfg, tiny_dino_presets(cfg))


def random_vit_like(tiny: ViTDenseEncoder, cfg: ExtractConfig) -> ViTDenseEncoder:
    torch.manual_seed(0)
    arch = tiny.model.arch
    model = VisionTransformer.from_arch(arch)
    return ViTDenseEncoder("random_vit", model, DenseSettings.from_config(cfg, model), None)


def encoders(presets: list[str], tiny_weights: str) -> dict[tuple[str, str], Callable[[], Any]]:
    out: dict[tuple[str, str], Callable[[], Any]] = {}
    for p in presets:
        out[("tiny_dino", p)] = lambda p=p: build_tiny_dino(tiny_config(p, tiny_weights))
        out[("classic", p)] = lambda p=p: ClassicEncoder(ClassicParams(**CLASSIC_PRESETS[p]))
        out[("random_vit", p)] = lambda p=p: random_vit_like(build_tiny_dino(tiny_config(p, tiny_weights)),
                                                              tiny_config(p, tiny_weights))
        out[("raw_patches", p)] = lambda p=p: RawPatchEncoder(**CLASSIC_PRESETS[p])
        out[("oracle", p)] = lambda p=p: OracleEncoder(**CLASSIC_PRESETS[p])
    return out


def resize_ids(ids: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    import cv2

    return cv2.resize(ids, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)


def roc_auc(scores: np.ndarray, positive: np.ndarray) -> float:
    """Mann-Whitney U / (n+ n-), ties counted half."""
    from scipy.stats import rankdata

    pos = positive.astype(bool)
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(scores)
    return float((ranks[pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def pair_auc(items: list[tuple[int, int, int, np.ndarray]]) -> dict[str, float]:
    """items: (world, frame, appearance, unit vector). Pairs within a world, from different frames."""
    scores, labels = [], []
    for i in range(len(items)):
        wi, fi, ai, vi = items[i]
        for j in range(i + 1, len(items)):
            wj, fj, aj, vj = items[j]
            if wi != wj or fi == fj:
                continue
            scores.append(float(vi @ vj))
            labels.append(ai == aj)
    s, lab = np.array(scores), np.array(labels, dtype=bool)
    return {"auc": roc_auc(s, lab), "pairs": int(len(s)), "positive_pairs": int(lab.sum()),
            "mean_cos_same": float(s[lab].mean()) if lab.any() else float("nan"),
            "mean_cos_different": float(s[~lab].mean()) if (~lab).any() else float("nan")}


def unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return v / max(float(np.linalg.norm(v)), 1e-12)


class OracleEncoder:
    """The ceiling: segment/oracle_features.py's ground-truth region codes and object saliency, at a load size
    and stride like the others' (needs the frame's instance ids, so it is told the frame first)."""

    name = "oracle"

    def __init__(self, load_size: int, stride: int):
        self.load_size, self.stride = load_size, stride
        self.frame: BenchFrame | None = None

    def describe(self) -> dict[str, Any]:
        return {"encoder": self.name, "load_size": self.load_size, "stride": self.stride}

    def features(self, rgb: np.ndarray) -> DenseFeatures:
        from loss_slam_cli.segment.oracle_features import load_shape_for, oracle_features

        assert self.frame is not None and self.frame.rgb is rgb
        # one code per object id in every frame (seed 0); only the noise differs from frame to frame
        ff = oracle_features(self.frame.ids, load_shape=load_shape_for(self.frame.ids.shape, self.load_size),
                             stride=self.stride, rng=np.random.default_rng([self.frame.world, self.frame.index]))
        return DenseFeatures(ff.descriptors.astype(np.float32), ff.saliency, ff.load_shape, ff.patch_size, ff.stride)


def touches_border(mask: np.ndarray) -> bool:
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


@dataclass
class Tally:
    objects: int = 0
    recovered: int = 0
    inner_objects: int = 0  # not touching the image border (segment drops border components by design)
    inner_recovered: int = 0
    detections: int = 0
    matched_detections: int = 0
    encode_s: list[float] = field(default_factory=list)
    segment_s: list[float] = field(default_factory=list)
    gt_items: list = field(default_factory=list)
    latent_items: list = field(default_factory=list)


def evaluate(make: Callable[[], Any], frames: list[BenchFrame], seg_cfg: SegmentConfig) -> dict[str, Any]:
    enc = make()
    t = Tally()
    for fr in frames:
        if isinstance(enc, OracleEncoder):
            enc.frame = fr
        t0 = time.perf_counter()
        f = enc.features(fr.rgb)
        t.encode_s.append(time.perf_counter() - t0)
        ff = FrameFeatures(fr.index, float(fr.index), f.descriptors.astype(np.float16), f.saliency,
                           f.load_shape, f.patch_size, f.stride)
        t0 = time.perf_counter()
        dets, dbg = segment_frame(fr.rgb, fr.depth, fr.K, ff, seg_cfg)
        t.segment_s.append(time.perf_counter() - t0)
        ids_load = resize_ids(fr.ids, f.load_shape)
        counts = np.bincount(fr.ids.ravel())
        visible = [int(o) for o in np.nonzero(counts >= MIN_VISIBLE_PX)[0] if o != 0]
        kept = [inst for inst, lifted in zip(dbg.instances, dbg.lifted) if lifted]
        latents = [d.latent for d in dets]
        t.detections += len(kept)
        # descriptors as segment sees them: L2-normalised float16 -> float32
        desc = ff.descriptors.astype(np.float32)
        desc /= np.maximum(np.linalg.norm(desc, axis=-1, keepdims=True), 1e-12)
        gh, gw = f.descriptors.shape[:2]
        cy = np.minimum(np.arange(gh) * f.stride + f.patch_size // 2, f.load_shape[0] - 1)
        cx = np.minimum(np.arange(gw) * f.stride + f.patch_size // 2, f.load_shape[1] - 1)
        ids_grid = ids_load[np.ix_(cy, cx)]
        matched_det = set()
        for obj in visible:
            gt = ids_load == obj
            best, best_k = 0.0, -1
            for k, inst in enumerate(kept):
                inter = np.logical_and(gt, inst.mask).sum()
                iou = inter / max(np.logical_or(gt, inst.mask).sum(), 1)
                if iou > best:
                    best, best_k = iou, k
            t.objects += 1
            inner = not touches_border(gt)
            t.inner_objects += inner
            if best >= IOU_MATCH:
                t.recovered += 1
                t.inner_recovered += inner
                matched_det.add(best_k)
                t.latent_items.append((fr.world, fr.index, fr.appearance[obj], unit(latents[best_k])))
            cells = ids_grid == obj
            if cells.any():
                t.gt_items.append((fr.world, fr.index, fr.appearance[obj], unit(desc[cells].mean(0))))
        t.matched_detections += len(matched_det)
    return {
        "describe": _jsonable(enc.describe()),
        "objects": t.objects,
        "recall": t.recovered / max(t.objects, 1),
        "inner_objects": t.inner_objects,
        "recall_not_touching_border": t.inner_recovered / max(t.inner_objects, 1),
        "detections": t.detections,
        "precision": t.matched_detections / max(t.detections, 1),
        "auc_mean_descriptor": pair_auc(t.gt_items),
        "auc_latent": pair_auc(t.latent_items),
        "encode_s_median": float(np.median(t.encode_s)),
        "segment_s_median": float(np.median(t.segment_s)),
    }


def _jsonable(d: Any) -> Any:
    return json.loads(json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def machine() -> dict[str, Any]:
    return {"platform": platform.platform(), "processor": platform.processor(), "cpu_count": os.cpu_count(),
            "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
            "load_average_1min": os.getloadavg()[0],
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}


def choose(results: dict[str, dict[str, dict[str, Any]]]) -> dict[str, Any]:
    """Per encoder the preset with the best recall (then AUC); overall, the encoder best on recall x AUC."""
    best = {}
    for name, per_preset in results.items():
        preset, r = max(per_preset.items(), key=lambda kv: (round(kv[1]["recall"], 3), kv[1]["auc_mean_descriptor"]["auc"]))
        best[name] = {"preset": preset, "recall": r["recall"], "auc_mean_descriptor": r["auc_mean_descriptor"]["auc"],
                      "auc_latent": r["auc_latent"]["auc"], "precision": r["precision"],
                      "encode_s_median": r["encode_s_median"]}
    shippable = {k: v for k, v in best.items() if k in ("tiny_dino", "classic")}
    if "oracle" in best:
        for v in best.values():
            v["recall_over_oracle"] = v["recall"] / max(best["oracle"]["recall"], 1e-9)
    default = max(shippable, key=lambda k: shippable[k]["recall"] * np.nan_to_num(shippable[k]["auc_latent"]))
    return {"per_encoder": best, "offline_default": default,
            "rule": "offline default = the shippable encoder (tiny_dino | classic) with the larger recall x latent AUC"}


SWEEP_WORLD = dict(seed=77, frames=84, loops=3, width=320, height=240, objects=20)  # the sample's shape, unseen seed


def cli(*args: str) -> None:
    import subprocess

    res = subprocess.run([sys.executable, "-m", "loss_slam_cli", *args], capture_output=True, text=True, cwd=ROOT)
    if res.returncode != 0:
        raise RuntimeError(f"loss-slam {' '.join(args)} failed: {res.stderr.strip()[-500:]}")


def noise_sweep(encoders: dict[str, str], tiny_weights: str, workdir: Path, seeds: int) -> dict[str, Any]:
    """(c) extract + segment with each encoder (at its chosen preset), then `experiment noise-sweep`."""
    world = workdir / "world"
    w = SWEEP_WORLD
    cli("sim", str(world), "--seed", str(w["seed"]), "--frames", str(w["frames"]), "--loops", str(w["loops"]),
        "--width", str(w["width"]), "--height", str(w["height"]), "--objects", str(w["objects"]), "--force")
    out: dict[str, Any] = {"world": dict(w)}
    for name, preset in encoders.items():
        cfg = workdir / f"{name}.toml"
        weights = f'weights = "{tiny_weights}"\n' if name == "tiny_dino" and tiny_weights else ""
        cfg.write_text(f'[extract]\nencoder = "{name}"\npreset = "{preset}"\n{weights}')
        run = workdir / f"run_{name}"
        t0 = time.time()
        cli("--config", str(cfg), "experiment", "noise-sweep", str(world), "--out", str(run), "--multipliers", "1..5",
            "--seeds", str(seeds), "--no-progress")
        doc = json.loads((run / "noise_sweep.json").read_text())
        summary = doc["summary"]
        table = {}
        for m in summary["odometry"]:
            row = {v: summary[v][m]["ape_unaligned_mean_m"] for v in summary if m in summary[v]}
            row["em_da_precision"] = summary.get("em", {}).get(m, {}).get("da_precision")
            row["em_da_recall"] = summary.get("em", {}).get(m, {}).get("da_recall")
            table[m] = row
        out[name] = {
            "preset": preset,
            "keyframes": doc["keyframes"],
            "ape_unaligned_m": table,
            "em_beats_odometry_at_every_multiplier": all(r["em"] < r["odometry"] for r in table.values()),
            "em_beats_geometric_at_every_multiplier": all(r["em"] < r["geometric"] for r in table.values()),
            "wall_seconds": round(time.time() - t0, 1),
        }
        print(f"sweep {name}: " + "  ".join(f"x{m}: odo {r['odometry']:.3f} geo {r['geometric']:.3f} em {r['em']:.3f}"
                                            for m, r in table.items()), flush=True)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worlds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=6, help="frames per world (even: half per lap)")
    ap.add_argument("--presets", default="paper,fast")
    ap.add_argument("--encoders", default="tiny_dino,classic,random_vit,raw_patches,oracle")
    ap.add_argument("--tiny", default="", help="weights for the tiny_dino slot (default: the shipped model)")
    ap.add_argument("--segment-preset", default="paper")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "encoder.json"))
    ap.add_argument("--sweep-seeds", type=int, default=2, help="(c) odometry seeds per multiplier; 0 = skip (c)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    seeds = BENCH_SEEDS[: args.worlds]
    t0 = time.time()
    started = machine()
    frames = render_frames(seeds, args.frames)
    seg_cfg = segment_preset(SegmentConfig(preset=args.segment_preset))
    wanted = args.encoders.split(",")
    results: dict[str, dict[str, dict[str, Any]]] = {}
    for (name, preset), make in encoders(args.presets.split(","), args.tiny).items():
        if name not in wanted:
            continue
        r = evaluate(make, frames, seg_cfg)
        results.setdefault(name, {})[preset] = r
        print(f"{name:12s} {preset:6s} recall {r['recall']:.3f} (inner {r['recall_not_touching_border']:.3f})  precision {r['precision']:.3f}  "
              f"AUC(mean desc) {r['auc_mean_descriptor']['auc']:.3f}  AUC(latent) {r['auc_latent']['auc']:.3f}  "
              f"encode {r['encode_s_median']:.2f}s  segment {r['segment_s_median']:.2f}s", flush=True)
    choice = choose(results) if {"tiny_dino", "classic"} <= set(results) else None
    sweep: Any = "skipped (--sweep-seeds 0)"
    if args.sweep_seeds > 0 and choice is not None:
        import tempfile

        with tempfile.TemporaryDirectory(prefix="bench_encoder_") as tmp:
            chosen = {k: choice["per_encoder"][k]["preset"] for k in ("tiny_dino", "classic")}
            sweep = noise_sweep(chosen, args.tiny, Path(tmp), args.sweep_seeds)
    report = {
        "bench": "encoder",
        "machine": started,
        "load_average_1min_at_end": os.getloadavg()[0],
        "setup": {"world_seeds": list(seeds), "frames_per_world": args.frames, "image": [WIDTH, HEIGHT],
                  "min_visible_px": MIN_VISIBLE_PX, "iou_match": IOU_MATCH, "segment_preset": args.segment_preset,
                  "tiny_weights": args.tiny or "shipped loss_slam_cli/models/tiny_dino.pth",
                  "goals": {"recall": 0.8, "auc": 0.95}},
        "results": results,
        "choice": choice,
        "end_to_end_noise_sweep": sweep,
        "wall_seconds": round(time.time() - t0, 1),
    }
    write_text_atomic(args.out, json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
