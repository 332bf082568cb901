"""What every benchmark records about the machine it ran on (the machine is shared: load average included).

Benchmarks run as scripts (`python bench/NAME.py`), so this folder is on sys.path and they `import machine_info`.
"""

from __future__ import annotations

import datetime
import os
import platform
import sys
from pathlib import Path
from typing import Any


def _version(module: str) -> str | None:
    try:
        return getattr(__import__(module), "__version__", "unknown")
    except ImportError:
        return None


# CPU features that change what the encoder and k-means cost: bfloat16 / int8 matrix units, AVX-512 width.
_FLAGS_OF_NOTE = ("avx2", "avx512f", "avx512_bf16", "avx512_vnni", "amx_bf16", "amx_tile")


def _cpu_model() -> tuple[str | None, list[str]]:
    """The CPU's model name and which of _FLAGS_OF_NOTE it has, from /proc/cpuinfo (Linux; None elsewhere)."""
    try:
        text = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
    except OSError:
        return None, []
    fields = dict(line.split(":", 1) for line in text.splitlines()[:40] if ":" in line)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    flags = set(fields.get("flags", "").split())
    return fields.get("model name"), [f for f in _FLAGS_OF_NOTE if f in flags]


def machine_info() -> dict[str, Any]:
    model, flags = _cpu_model()
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_model": model,
        "cpu_flags_of_note": flags,
        "python": sys.version.split()[0],
        "cpu_count": os.cpu_count(),
        "cpus_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "load_average_1min_at_start": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
    }
    for module in ("numpy", "torch", "gtsam", "faiss", "cv2"):
        info[module] = _version(module)
    if info["torch"]:
        import torch

        info["torch_threads"] = torch.get_num_threads()
    if info["cv2"]:
        import cv2

        info["opencv_threads"] = cv2.getNumThreads()
    return info
