"""Where a ViT-S/8 forward spends its CPU on a machine without native bfloat16, and what int8 buys there
(bench/results/vit_cpu_cost.json).

    python bench/vit_cpu_cost.py

Issue 16 asks, for CPUs with neither AMX nor AVX512-BF16 (where the paper preset runs at ~1x a bare fp32
forward), what else buys speed. Per setting (the paper's 350 x 466 at stride 4 = 86 x 115 tokens; the fast
preset's 240 x 320 at stride 8 = 30 x 40 tokens), in one process: CPU seconds of a bare fp32 forward (random
DINO-initialised weights: the cost does not depend on their values), of the same forward with the attention
core (softmax(QK^T)V, fused SDPA) replaced by its value input, so that what is left is every Linear,
LayerNorm and GELU, and of the forward with every Linear as torch's dynamic int8 (fbgemm) with the output's
cosine to fp32. CPU time (rusage) is the figure to read: the machine is shared and wall clock follows its load.
"""

from __future__ import annotations

import json
import resource
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from machine_info import machine_info  # noqa: E402

from loss_slam_cli.encoder.vit import vit_small  # noqa: E402

SETTINGS = {"paper_350x466_stride4": (350, 466, 4), "fast_240x320_stride8": (240, 320, 8)}


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _timed(fn, repeats: int) -> dict[str, float]:
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), _cpu()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(_cpu() - c0)
    return {"wall_s_median": round(float(np.median(wall)), 3), "cpu_s_median": round(float(np.median(cpu)), 3),
            "runs": repeats}


def _without_attention_core(model: torch.nn.Module, x: torch.Tensor, repeats: int) -> dict[str, float]:
    original = F.scaled_dot_product_attention
    F.scaled_dot_product_attention = lambda q, k, v, scale=None: v  # same shapes, no T x T work
    try:
        return _timed(lambda: model(x), repeats)
    finally:
        F.scaled_dot_product_attention = original


def measure(height: int, width: int, stride: int, repeats: int) -> dict:
    torch.manual_seed(0)
    model = vit_small(patch_size=8).eval()
    model.set_stride(stride)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.ao.quantization's deprecation notice
        int8 = torch.ao.quantization.quantize_dynamic(model, {torch.nn.Linear}, dtype=torch.qint8)
    x = torch.randn(1, 3, height, width)
    with torch.inference_mode():
        reference = model(x)
        fp32 = _timed(lambda: model(x), repeats)
        rest = _without_attention_core(model, x, repeats)
        quantised = int8(x)
        int8_time = _timed(lambda: int8(x), repeats)
    return {
        "tokens": list(model.grid_shape(height, width)),
        "fp32": fp32,
        "fp32_without_attention_core": rest,
        "attention_core_share_of_cpu": round(1 - rest["cpu_s_median"] / fp32["cpu_s_median"], 3),
        "int8_dynamic_linear": int8_time,
        "int8_over_fp32_cpu": round(int8_time["cpu_s_median"] / fp32["cpu_s_median"], 3),
        "int8_output_cosine_to_fp32": round(F.cosine_similarity(reference.flatten(1), quantised.flatten(1)).item(), 5),
    }


def main() -> None:
    torch.set_num_threads(2)
    info = machine_info()
    flags = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    info["cpu_flags"] = {f: f in flags.split() for f in ("avx2", "avx512f", "avx512_vnni", "avx512_bf16", "amx_bf16")}
    doc: dict = {"benchmark": "vit_cpu_cost", "machine": info, "results": {}}
    for name, (h, w, stride) in SETTINGS.items():
        doc["results"][name] = measure(h, w, stride, repeats=1 if stride == 4 else 3)
        print(name, json.dumps(doc["results"][name]), flush=True)
    import os

    info["load_average_at_end"] = list(os.getloadavg())
    out = ROOT / "bench" / "results" / "vit_cpu_cost.json"
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
