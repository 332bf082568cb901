"""`train-encoder` end to end: read the data, train (resuming a checkpoint), show progress, save the model."""

from __future__ import annotations

import dataclasses
import datetime
import os
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import torch

from loss_slam_cli.config import TrainConfig
from loss_slam_cli.encoder.train.export import save_model
from loss_slam_cli.encoder.train.trainer import DINOTrainer, StepRecord, TrainResult, architecture
from loss_slam_cli.errors import InputError, UsageError

CURVE_POINTS = 200


def default_checkpoint(out: Path) -> Path:
    return out.with_name(out.name + ".ckpt")


def config_for_init(cfg: TrainConfig, init_path: Path):
    """Read --init weights and take the architecture from them."""
    from loss_slam_cli.encoder.weights import arch_from_state_dict, read_checkpoint

    ckpt = read_checkpoint(init_path)
    try:
        arch = ckpt.arch or arch_from_state_dict(ckpt.state_dict)
    except (ValueError, IndexError, TypeError) as exc:
        raise InputError(init_path, f"not the weights of a ViT ({exc}); --init takes a ViT backbone state dict") from None
    cfg = dataclasses.replace(cfg, embed_dim=arch.embed_dim, depth=arch.depth, num_heads=arch.num_heads,
                              patch_size=arch.patch_size, mlp_ratio=arch.mlp_ratio)
    return cfg, ckpt


def summarize(history: list[StepRecord], last: int = 20) -> dict[str, float]:
    """Means over the last `last` steps (one step's loss is noisy)."""
    tail = history[-last:]
    n = max(len(tail), 1)
    return {
        "loss": sum(r.loss for r in tail) / n,
        "teacher_entropy": sum(r.teacher_entropy for r in tail) / n,
        "batch_entropy": sum(r.batch_entropy for r in tail) / n,
        "information": sum(r.batch_entropy - r.teacher_entropy for r in tail) / n,
        "koleo": sum(r.koleo for r in tail) / n,
        "ln_k": tail[-1].ln_k if tail else 0.0,
        "over_last_steps": len(tail),
    }


def curve(history: list[StepRecord]) -> list[dict[str, float]]:
    every = max(1, len(history) // CURVE_POINTS)
    return [{"step": r.step, "loss": round(r.loss, 4), "teacher_entropy": round(r.teacher_entropy, 4),
             "batch_entropy": round(r.batch_entropy, 4), "koleo": round(r.koleo, 4)} for r in history[::every]]


def machine() -> dict[str, Any]:
    return {"platform": platform.platform(), "processor": platform.processor(), "cpu_count": os.cpu_count(),
            "torch_threads": torch.get_num_threads(), "torch": torch.__version__}


def train_and_save(
    cfg: TrainConfig,
    data: Any,  # pipeline.training_images.TrainingImages: .images (RGB uint8) and .sources (manifest)
    out: Path,
    init: Path | None = None,
    checkpoint: Path | None = None,
    restart: bool = False,
    threads: int = 0,
    progress: bool = True,
) -> dict[str, Any]:
    if threads < 0:
        raise UsageError("--threads must be >= 0")
    if threads:
        torch.set_num_threads(threads)
    out = Path(out)
    init_ckpt = None
    if init is not None:
        cfg, init_ckpt = config_for_init(cfg, init)
    trainer = DINOTrainer(cfg, data.images, init_ckpt)
    ckpt_path = Path(checkpoint) if checkpoint else default_checkpoint(out)
    if restart and ckpt_path.exists():
        ckpt_path.unlink()
    t0 = time.time()
    result = _run_with_progress(trainer, ckpt_path, progress)
    wall = time.time() - t0
    manifest = {
        "name": out.stem,
        "arch": architecture(trainer.teacher),
        "descriptor": {"layer": -1, "facet": "key"},
        "training": {
            "method": "DINO self-distillation (Caron et al. 2021), teacher backbone",
            "command": "loss-slam " + shlex.join(sys.argv[1:]) if sys.argv and "loss" in Path(sys.argv[0]).name
            else "",
            "data": data.sources,
            "images": len(data.images),
            "init": {"path": str(init), "sha256": init_ckpt.sha256} if init_ckpt else None,
            "seed": cfg.seed,
            "steps": trainer.step,
            "final": summarize(result.history),
            "config": dataclasses.asdict(cfg),
            "resumed_from_step": result.resumed_from,
            "wall_seconds_this_run": round(wall, 1),
            "seconds_per_step": round(sum(r.seconds for r in result.history) / max(len(result.history), 1), 3),
            "machine": machine(),
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        },
        "curve": curve(result.history),
    }
    written = save_model(out, result.teacher_backbone, manifest)
    if progress:
        _report(out, written)
    return written


def _run_with_progress(trainer: DINOTrainer, ckpt_path: Path, progress: bool) -> TrainResult:
    if not progress:
        return trainer.run(ckpt_path)
    from loss_slam_cli.progress import StageProgress

    with StageProgress("train DINO", total=trainer.cfg.steps, unit="steps") as bar:

        def on_step(r: StepRecord) -> None:
            bar.advance(r.step + 1 - bar.done,
                        note=f"loss {r.loss:.3f}  ln K {r.ln_k:.2f}  H(teacher) {r.teacher_entropy:.2f}"
                             f"  I {r.batch_entropy - r.teacher_entropy:.2f}  lr {r.lr:.1e}")

        return trainer.run(ckpt_path, on_step=on_step)


def _report(out: Path, manifest: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    fin = manifest["training"]["final"]
    t = Table(title=f"train-encoder -> {out}")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    t.add_row("steps", str(manifest["training"]["steps"]))
    t.add_row(f"loss (mean of last {fin['over_last_steps']})", f"{fin['loss']:.4f}")
    t.add_row("teacher entropy (ln K = uniform collapse)", f"{fin['teacher_entropy']:.3f} / {fin['ln_k']:.3f}")
    t.add_row("entropy of the mean teacher output (0 = one-dim collapse)", f"{fin['batch_entropy']:.3f}")
    t.add_row("I(image; prototype) = the two's difference (0 = collapsed)", f"{fin['information']:.3f}")
    t.add_row("weights", f"{manifest['weights_bytes'] / 1e6:.2f} MB, sha256 {manifest['weights_sha256'][:12]}")
    Console(stderr=True).print(t)
