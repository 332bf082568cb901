"""Benchmark: DINO ViT-S/8 feature extraction speed, bfloat16 accuracy and peak memory on this machine.

    python bench/extract.py                 # writes bench/results/extract.json
    python bench/extract.py --device cuda   # the same on a GPU (writes bench/results/extract_cuda.json)

A randomly initialised ViT-S/8 (seed 0, DINO's init; no official weights are available offline) goes through
the real path: checkpoint file -> registry -> encoder. One real 640x480 TUM frame (synthetic if absent).
Measured in one run, interleaved so that a shared machine's load hits all of them alike (medians):
- bare fp32: `VisionTransformer.forward` (all 12 blocks) at the paper's grid (350 x 466, stride 4);
- the paper preset (`dtype auto`: bfloat16 where the CPU has it) and the fast preset, full `features()` calls
  (resize, both passes, saliency) per image;
- descriptor cosine and saliency difference, bfloat16 against float32, and whether the segment stage
  (segment/open_set.py: k-means + elbow, saliency vote, GrabCut) gives the same clusters and instances;
- the same accuracy check on a "peaky" random ViT (linear weights x4: attention far from uniform, activations
  larger), a harder case for bfloat16 than the near-uniform attention of a fresh init;
- peak resident memory of a fresh process extracting one image with each preset;
- a bare forward at 240 x 320, stride 8 (float32 and bfloat16), the setting of the issue's reference numbers,
  interleaved with the fast preset.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from loss_slam_cli.atomic import write_text_atomic
from loss_slam_cli.config import ExtractConfig
from loss_slam_cli.encoder.dino import native_bfloat16
from loss_slam_cli.encoder.preprocess import load_shape, normalize, resize_rgb
from loss_slam_cli.encoder.registry import build_encoder
from loss_slam_cli.encoder.vit import vit_small

REAL_FRAME = Path("/work/shared/data/tum/open3d_other_formats/TUM_color.png")
RESULTS = Path(__file__).parent / "results"


def test_image() -> tuple[np.ndarray, str]:
    import cv2

    if REAL_FRAME.is_file():
        return cv2.cvtColor(cv2.imread(str(REAL_FRAME)), cv2.COLOR_BGR2RGB), "TUM RGB-D frame (Open3D test data)"
    rng = np.random.default_rng(0)
    small = rng.random((30, 40, 3)).astype(np.float32)
    return (cv2.resize(small, (640, 480), interpolation=cv2.INTER_CUBIC) * 255).astype(np.uint8), "synthetic"


def random_vits8(path: Path, weight_scale: float = 1.0) -> Path:
    torch.manual_seed(0)
    model = vit_small(8)
    if weight_scale != 1.0:
        with torch.no_grad():
            for name, p in model.named_parameters():
                if p.ndim == 2 and name.startswith("blocks."):
                    p.mul_(weight_scale)
    torch.save(model.state_dict(), path)
    return path


def encoder(weights: Path, device: str, **kw):
    return build_encoder(ExtractConfig(weights=str(weights), device=device, **kw))


def timed(fn) -> tuple[float, float]:
    if torch.cuda.is_available():
        torch.cuda.synchronize()
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    if torch.cuda.is_available():
        torch.cuda.synchronize()
    return time.perf_counter() - wall, time.process_time() - cpu


def summary(samples: list[tuple[float, float]]) -> dict:
    walls = [w for w, _ in samples]
    return {
        "s_per_img_median": round(statistics.median(walls), 4),
        "s_per_img_min": round(min(walls), 4),
        "cpu_s_per_img_median": round(statistics.median(c for _, c in samples), 4),
        "runs": len(samples),
    }


def cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a, b = a.reshape(-1, a.shape[-1]).astype(np.float64), b.reshape(-1, b.shape[-1]).astype(np.float64)
    return (a * b).sum(1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)


def same_segmentation(rgb: np.ndarray, exact, approx) -> dict:
    """The segment stage (k-means + elbow, saliency vote, GrabCut, components) on both feature sets, as stored
    (float16 descriptors): chosen k, salient clusters, instances and their mask IoU; and the share of bfloat16
    descriptors that fall in the same cluster as their float32 twins under the float32 centroids."""
    from loss_slam_cli.config import SegmentConfig
    from loss_slam_cli.feature_store import FrameFeatures
    from loss_slam_cli.segment.cluster import l2_normalise
    from loss_slam_cli.segment.open_set import segment_frame

    depth = np.full(rgb.shape[:2], 2.0, np.float32)
    K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])

    def segment(f):
        stored = FrameFeatures(0, 0.0, f.descriptors.astype(np.float16), f.saliency, f.load_shape, f.patch_size, f.stride)
        return segment_frame(rgb, depth, K, stored, SegmentConfig())[1]

    a, b = segment(exact), segment(approx)
    d = exact.descriptors.shape[-1]
    assigned = (l2_normalise(approx.descriptors.reshape(-1, d)) @ a.clustering.centroids.T).argmax(1)
    ious = []
    for inst in a.instances:
        best = 0.0
        for other in b.instances:
            union = np.count_nonzero(inst.mask | other.mask)
            best = max(best, np.count_nonzero(inst.mask & other.mask) / union if union else 0.0)
        ious.append(best)
    return {
        "k_float32": a.clustering.k,
        "k_bfloat16": b.clustering.k,
        "salient_float32": a.salient,
        "salient_bfloat16": b.salient,
        "instances_float32": len(a.instances),
        "instances_bfloat16": len(b.instances),
        "instance_best_iou_min": round(min(ious), 4) if ious else None,
        "instance_best_iou_mean": round(float(np.mean(ious)), 4) if ious else None,
        "assignment_agreement_under_float32_centroids": round(float((assigned == a.clustering.labels).mean()), 5),
    }


def accuracy(weights: Path, rgb: np.ndarray, device: str) -> dict:
    exact = encoder(weights, device, dtype="float32").features(rgb)
    approx = encoder(weights, device, dtype="bfloat16").features(rgb)
    c = cosine(exact.descriptors, approx.descriptors)
    return {
        "descriptor_cosine_min": round(float(c.min()), 6),
        "descriptor_cosine_p01": round(float(np.percentile(c, 1)), 6),
        "descriptor_cosine_mean": round(float(c.mean()), 6),
        "saliency_max_abs_diff": round(float(np.abs(exact.saliency - approx.saliency).max()), 5),
        "saliency_mean_abs_diff": round(float(np.abs(exact.saliency - approx.saliency).mean()), 6),
        "segmentation": same_segmentation(rgb, exact, approx),
    }


def peak_memory_mb(weights: Path, preset: str, device: str) -> float:
    """Peak RSS of a fresh process that builds the encoder and extracts one image."""
    code = (
        "import sys; sys.path.insert(0, %r); import extract as b; rgb, _ = b.test_image(); "
        "b.encoder(__import__('pathlib').Path(%r), %r, preset=%r).features(rgb); "
        "print(b.peak_rss_kb())"
    ) % (str(Path(__file__).parent), str(weights), device, preset)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return round(int(out.strip().splitlines()[-1]) / 1024, 1)


def peak_rss_kb() -> int:
    """This process's peak resident set (VmHWM; ru_maxrss would carry over the parent's peak across exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=3, help="paper-setting runs (each ~5-15 s on 2 cores)")
    parser.add_argument("--fast-repeats", type=int, default=15)
    args = parser.parse_args()
    device = args.device
    rgb, image_source = test_image()
    results: dict = {
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "native_bfloat16": native_bfloat16(device),
            "device": device if device == "cpu" else torch.cuda.get_device_name(0),
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "load_average_at_start": os.getloadavg()[0],
        },
        "image": {"source": image_source, "shape": list(rgb.shape)},
        "model": "ViT-S/8, random weights (seed 0, DINO init), loaded through --weights",
    }
    with tempfile.TemporaryDirectory() as tmp:
        weights = random_vits8(Path(tmp) / "vits8.pth")
        paper = encoder(weights, device)  # dtype auto
        fast = encoder(weights, device, preset="fast")
        bare = encoder(weights, device, dtype="float32").model  # the same ViT, float32 weights
        shape = load_shape(rgb.shape[:2], 350)
        x = torch.from_numpy(normalize(resize_rgb(rgb, shape))[None]).to(device)

        def bare_forward():
            bare.set_stride(4)
            with torch.inference_mode():
                bare(x)

        paper.features(rgb), fast.features(rgb)  # warm-up (one-time kernel selection)
        bare_samples, paper_samples = [], []
        for _ in range(args.repeats):
            bare_samples.append(timed(bare_forward))
            paper_samples.append(timed(lambda: paper.features(rgb)))
        # The reference numbers for the fast setting were taken with a bare ViT-S/8 at 240 x 320,
        # stride 8: measure the same here, so the fast preset can be scaled to another machine's load.
        small = torch.from_numpy(normalize(resize_rgb(rgb, (240, 320)))[None]).to(device)
        bare_bf16 = paper.model  # bfloat16 Linear weights (the encoder casts them once)

        def bare_small(model, bf16: bool):
            model.set_stride(8)
            with torch.inference_mode(), torch.autocast(device.split(":")[0], dtype=torch.bfloat16, enabled=bf16):
                model(small)

        fast_samples, small_fp32, small_bf16 = [], [], []
        for _ in range(args.fast_repeats):
            fast_samples.append(timed(lambda: fast.features(rgb)))
            small_fp32.append(timed(lambda: bare_small(bare, False)))
            small_bf16.append(timed(lambda: bare_small(bare_bf16, True)))
        f_paper, f_fast = paper.features(rgb), fast.features(rgb)

        results["bare_fp32_forward"] = {"load_shape": list(shape), "stride": 4, "grid": list(f_paper.saliency.shape), **summary(bare_samples)}
        results["paper_preset"] = {
            "settings": paper.describe(),
            "load_shape": list(f_paper.load_shape),
            "grid": list(f_paper.saliency.shape),
            **summary(paper_samples),
        }
        ratio = results["paper_preset"]["s_per_img_median"] / results["bare_fp32_forward"]["s_per_img_median"]
        results["paper_to_bare_fp32_ratio"] = round(ratio, 3)
        results["paper_to_bare_fp32_goal"] = 0.3
        fast_summary = summary(fast_samples)
        results["fast_preset"] = {
            "settings": fast.describe(),
            "load_shape": list(f_fast.load_shape),
            "grid": list(f_fast.saliency.shape),
            **fast_summary,
            "img_per_s": round(1.0 / fast_summary["s_per_img_median"], 2),
            "goal_img_per_s": 5.0,
        }
        results["bare_forward_240x320_stride8"] = {"float32": summary(small_fp32), "bfloat16": summary(small_bf16)}
        results["fast_to_bare_bf16_240x320_ratio"] = round(
            fast_summary["s_per_img_median"] / results["bare_forward_240x320_stride8"]["bfloat16"]["s_per_img_median"], 3
        )
        results["bf16_accuracy_paper"] = accuracy(weights, rgb, device)
        results["bf16_accuracy_paper"]["goal_cosine"] = 0.995
        peaky = random_vits8(Path(tmp) / "vits8_peaky.pth", weight_scale=4.0)
        results["bf16_accuracy_paper_peaky_random_vit"] = accuracy(peaky, rgb, device)
        results["bf16_accuracy_fast"] = accuracy_fast(weights, rgb, device)
        results["peak_rss_mb"] = {p: peak_memory_mb(weights, p, device) for p in ("paper", "fast")}
    results["machine"]["load_average_at_end"] = os.getloadavg()[0]
    results["bench_process_peak_rss_mb"] = round(peak_rss_kb() / 1024, 1)
    name = "extract.json" if device == "cpu" else "extract_cuda.json"
    write_text_atomic(RESULTS / name, json.dumps(results, indent=2) + "\n")
    print(json.dumps({k: results[k] for k in ("paper_to_bare_fp32_ratio", "bf16_accuracy_paper", "peak_rss_mb")}, indent=1))
    print("paper", results["paper_preset"]["s_per_img_median"], "bare", results["bare_fp32_forward"]["s_per_img_median"],
          "fast img/s", results["fast_preset"]["img_per_s"])


def accuracy_fast(weights: Path, rgb: np.ndarray, device: str) -> dict:
    exact = encoder(weights, device, preset="fast", dtype="float32").features(rgb)
    approx = encoder(weights, device, preset="fast", dtype="bfloat16").features(rgb)
    c = cosine(exact.descriptors, approx.descriptors)
    return {"descriptor_cosine_min": round(float(c.min()), 6), "descriptor_cosine_mean": round(float(c.mean()), 6)}


if __name__ == "__main__":
    main()
