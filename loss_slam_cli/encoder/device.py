"""`--device`: the torch device an encoder runs on; asking for CUDA where there is none is an error, never a
silent CPU run."""

from __future__ import annotations

from loss_slam_cli.errors import UsageError


def resolve_device(device: str) -> str:
    """"cpu", or a CUDA device that exists here; a one-line UsageError otherwise."""
    if device == "cpu":
        return "cpu"
    if device == "cuda" or device.startswith("cuda:"):
        import torch

        if not torch.cuda.is_available():
            raise UsageError(f"--device {device}: CUDA is not available here (torch {torch.__version__}"
                             f"{', a CPU-only build' if torch.version.cuda is None else ''}); use --device cpu")
        index = device.partition(":")[2]
        if index and (not index.isdigit() or int(index) >= torch.cuda.device_count()):
            raise UsageError(f"--device {device}: no such GPU (this machine has {torch.cuda.device_count()})")
        return device
    raise UsageError(f"--device {device}: unknown device (cpu | cuda | cuda:N)")
