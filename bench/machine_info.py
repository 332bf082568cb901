"""What every benchmark records about the machine it ran on (the machine is shared: load average included).

Benchmarks run as scripts (`python bench/NAME.py`), so this folder is on sys.path and they `import machine_info`.
"""

from __future__ import annotations

import datetime
import os
import platform
import sys
from typing import Any


def _version(module: str) -> str | None:
    try:
        return getattr(__import__(module), "__version__", "unknown")
    except ImportError:
        return None


def machine_info() -> dict[str, Any]:
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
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
