"""The DINO training loop: student and teacher ViTs (the same architecture), multi-crop views, the
centred/sharpened loss, AdamW with cosine lr / weight-decay schedules, the EMA teacher with a cosine
momentum schedule, per-parameter gradient clipping and a frozen last layer at first.

Seeded and resumable: every random choice of step s comes from `numpy.random.default_rng([seed, s, ...])`,
and a checkpoint (written atomically every `checkpoint_every` steps) holds everything that changes
(student, teacher, heads, optimiser, centre, step), so an interrupted run resumed from its checkpoint ends
with exactly the parameters of an uninterrupted one.
"""

from __future__ import annotations

import hashlib
import io
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch import nn

from loss_slam_cli.atomic import write_bytes_atomic
from loss_slam_cli.config import TrainConfig
from loss_slam_cli.encoder.train.head import DINOHead
from loss_slam_cli.encoder.train.loss import DINOLoss, LossStats, koleo_loss
from loss_slam_cli.encoder.train.multicrop import MultiCrop
from loss_slam_cli.encoder.train.schedules import CosineSchedule, LinearWarmup
from loss_slam_cli.encoder.vit import VisionTransformer
from loss_slam_cli.encoder.weights import Checkpoint, load_into, load_torch_file
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.formats.train_checkpoint import TrainCheckpoint
from loss_slam_cli.formats.validation import parse

CHECKPOINT_FORMAT = "loss-slam/dino-train-checkpoint"
CHECKPOINT_VERSION = 1


@dataclass
class StepRecord:
    step: int
    loss: float
    teacher_entropy: float
    batch_entropy: float
    ln_k: float
    koleo: float
    lr: float
    weight_decay: float
    momentum: float
    teacher_temp: float
    seconds: float


@dataclass
class TrainResult:
    teacher_backbone: dict[str, torch.Tensor]
    history: list[StepRecord] = field(default_factory=list)
    resumed_from: int = 0

    @property
    def final(self) -> StepRecord | None:
        return self.history[-1] if self.history else None


def build_backbone(cfg: TrainConfig, init: Checkpoint | None = None) -> VisionTransformer:
    """The ViT `extract` runs (encoder/vit.py), random or with `init`'s weights (its position embedding may
    be of another length: it is interpolated to every crop's grid anyway)."""
    model = VisionTransformer(
        img_size=cfg.global_size, patch_size=cfg.patch_size, embed_dim=cfg.embed_dim, depth=cfg.depth,
        num_heads=cfg.num_heads, mlp_ratio=cfg.mlp_ratio, qkv_bias=True,
    )
    if init is not None:
        load_into(model, init, "the architecture asked for")
    return model


def build_head(cfg: TrainConfig) -> DINOHead:
    return DINOHead(cfg.embed_dim, cfg.out_dim, cfg.head_hidden_dim, cfg.head_bottleneck_dim,
                    use_bn=cfg.head_batchnorm, norm_last_layer=cfg.norm_last_layer)


def architecture(model: VisionTransformer) -> dict[str, Any]:
    """The ViTArch of `model` as a dict, img_size from its (possibly replaced) position embedding."""
    side = int(round((model.pos_embed.shape[1] - 1) ** 0.5))
    return {**model.arch.to_dict(), "img_size": side * model.patch_size}


def parameter_groups(*modules: nn.Module) -> list[dict[str, Any]]:
    """Official DINO's split: biases and 1-D (norm) parameters get no weight decay."""
    regularized, plain = [], []
    for module in modules:
        for name, p in module.named_parameters():
            if not p.requires_grad:
                continue
            (plain if name.endswith(".bias") or p.ndim == 1 else regularized).append(p)
    return [{"params": regularized}, {"params": plain, "weight_decay": 0.0}]


@torch.no_grad()
def ema_update(teacher: nn.Module, student: nn.Module, momentum: float) -> None:
    """theta_t <- m theta_t + (1 - m) theta_s, parameter by parameter."""
    for pt, ps in zip(teacher.parameters(), student.parameters()):
        pt.mul_(momentum).add_(ps.detach(), alpha=1.0 - momentum)


def clip_gradients(module: nn.Module, clip: float) -> None:
    """Per-parameter gradient-norm clipping, as official DINO's `clip_gradients`."""
    for p in module.parameters():
        if p.grad is not None:
            norm = p.grad.norm(2)
            factor = clip / (norm + 1e-6)
            if factor < 1:
                p.grad.mul_(factor)


def data_fingerprint(images: list[np.ndarray]) -> str:
    h = hashlib.sha256()
    for im in images:
        h.update(np.asarray(im.shape, dtype=np.int64).tobytes())
        h.update(im[:: max(1, im.shape[0] // 16), :: max(1, im.shape[1] // 16)].tobytes())
    return h.hexdigest()


class DINOTrainer:
    def __init__(self, cfg: TrainConfig, images: list[np.ndarray], init: Checkpoint | None = None):
        if not images:
            raise UsageError("no training images")
        if cfg.steps < 1 or cfg.batch_size < 2:
            raise UsageError("train-encoder needs steps >= 1 and batch size >= 2")
        self.cfg = cfg
        self.images = images
        self.fingerprint = data_fingerprint(images)
        torch.manual_seed(cfg.seed)
        self.init_sha256 = init.sha256 if init is not None else ""
        self.student = build_backbone(cfg, init)
        self.teacher = build_backbone(cfg, init)
        self.student_head = build_head(cfg)
        self.teacher_head = build_head(cfg)
        self.teacher.load_state_dict(self.student.state_dict())
        self.teacher_head.load_state_dict(self.student_head.state_dict())
        for p in list(self.teacher.parameters()) + list(self.teacher_head.parameters()):
            p.requires_grad_(False)
        self.loss = DINOLoss(cfg.out_dim, cfg.student_temp, cfg.center_momentum)
        self.crops = MultiCrop(cfg.global_size, cfg.local_size, cfg.n_local,
                               tuple(cfg.global_scale), tuple(cfg.local_scale))  # type: ignore[arg-type]
        self.optimizer = torch.optim.AdamW(parameter_groups(self.student, self.student_head), lr=0.0)
        warm = min(cfg.warmup_steps, cfg.steps)
        self.lr = CosineSchedule(cfg.lr, cfg.min_lr, cfg.steps, warm)
        self.wd = CosineSchedule(cfg.weight_decay, cfg.weight_decay_end, cfg.steps)
        self.momentum = CosineSchedule(cfg.teacher_momentum, 1.0, cfg.steps)
        self.teacher_temp = LinearWarmup(cfg.warmup_teacher_temp, cfg.teacher_temp, cfg.warmup_teacher_temp_steps)
        self.step = 0
        self.history: list[StepRecord] = []
        self.resumed_from = 0

    # ---- one step -----------------------------------------------------------------------------------
    def batch(self, step: int) -> list[torch.Tensor]:
        rng = np.random.default_rng([self.cfg.seed, step])
        picks = rng.integers(0, len(self.images), size=self.cfg.batch_size)
        rngs = [np.random.default_rng([self.cfg.seed, step, i]) for i in range(self.cfg.batch_size)]
        return self.crops.batch([self.images[int(k)] for k in picks], rngs)

    def forward(self, views: list[torch.Tensor], teacher_temp: float) -> tuple[torch.Tensor, LossStats, float]:
        """DINO loss (+ KoLeo when asked), its diagnostics, and the KoLeo term (0.0 when off)."""
        globals_ = torch.cat(views[:2])
        with torch.no_grad():
            teacher_out = self.teacher_head(self.teacher(globals_)).chunk(2)
        cls = [self.student(globals_)]
        if len(views) > 2:
            cls.append(self.student(torch.cat(views[2:])))
        student_out = self.student_head(torch.cat(cls)).chunk(len(views))
        loss, stats = self.loss(list(student_out), list(teacher_out), teacher_temp)
        koleo = 0.0
        if self.cfg.koleo_weight > 0:
            term = sum(koleo_loss(c) for c in cls[0].chunk(2)) / 2
            koleo = float(term.detach())
            loss = loss + self.cfg.koleo_weight * term
        return loss, stats, koleo

    def train_step(self, views: list[torch.Tensor] | None = None) -> StepRecord:
        cfg, s = self.cfg, self.step
        t0 = time.perf_counter()
        lr, wd, m, temp = self.lr(s), self.wd(s), self.momentum(s), self.teacher_temp(s)
        groups = self.optimizer.param_groups
        for g in groups:
            g["lr"] = lr
        groups[0]["weight_decay"] = wd
        self.student.train()
        self.student_head.train()
        loss, stats, koleo = self.forward(self.batch(s) if views is None else views, temp)
        if not math.isfinite(stats.loss):
            raise UsageError(f"training diverged at step {s} (loss {stats.loss}); lower --lr")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.clip_grad > 0:
            clip_gradients(self.student, cfg.clip_grad)
            clip_gradients(self.student_head, cfg.clip_grad)
        if s < cfg.freeze_last_layer_steps:
            self.student_head.last_layer_v.grad = None
            self.student_head.last_layer_g.grad = None
        self.optimizer.step()
        ema_update(self.teacher, self.student, m)
        ema_update(self.teacher_head, self.student_head, m)
        self.step += 1
        rec = StepRecord(s, stats.loss, stats.teacher_entropy, stats.batch_entropy, stats.ln_k, koleo,
                         lr, wd, m, temp, time.perf_counter() - t0)
        self.history.append(rec)
        return rec

    # ---- checkpoints ---------------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "config": asdict(self.cfg),
            "data_fingerprint": self.fingerprint,
            "init_sha256": self.init_sha256,
            "step": self.step,
            "student": self.student.state_dict(),
            "teacher": self.teacher.state_dict(),
            "student_head": self.student_head.state_dict(),
            "teacher_head": self.teacher_head.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "center": self.loss.center.clone(),
            "history": [asdict(r) for r in self.history],
        }

    def save_checkpoint(self, path: str | Path) -> None:
        buf = io.BytesIO()
        torch.save(self.state(), buf)
        write_bytes_atomic(path, buf.getvalue())

    def load_checkpoint(self, path: str | Path) -> None:
        """Resume from a checkpoint (loaded with weights_only=True: a planted pickle is refused, not run)."""
        path = Path(path)
        st = load_torch_file(path, "train-encoder checkpoint")
        if not isinstance(st, dict) or st.get("format") != CHECKPOINT_FORMAT:
            raise InputError(path, "not a train-encoder checkpoint (pass another --checkpoint, or --restart)")
        parse(TrainCheckpoint, st, path)
        mine = asdict(self.cfg)
        theirs = st["config"]
        # steps may be raised to train longer; anything else must match
        diff = sorted(k for k in mine if k not in ("steps", "checkpoint_every") and theirs.get(k) != mine[k])
        if diff:
            raise UsageError(f"{path}: the checkpoint was made with other settings ({', '.join(diff)}); "
                             "use the same options, or --restart")
        if st.get("init_sha256", "") != self.init_sha256:
            raise UsageError(f"{path}: the checkpoint started from other --init weights; use the same, or --restart")
        if st["data_fingerprint"] != self.fingerprint:
            raise UsageError(f"{path}: the checkpoint was trained on other data; use the same DATA, or --restart")
        try:
            self.student.load_state_dict(st["student"])
            self.teacher.load_state_dict(st["teacher"])
            self.student_head.load_state_dict(st["student_head"])
            self.teacher_head.load_state_dict(st["teacher_head"])
            self.optimizer.load_state_dict(st["optimizer"])
            self.loss.center.copy_(st["center"])
            self.history = [StepRecord(**r) for r in st["history"]]
        except (RuntimeError, ValueError, TypeError, KeyError) as exc:
            raise InputError(path, f"damaged train-encoder checkpoint ({type(exc).__name__}: "
                                   f"{str(exc).strip().splitlines()[0][:100]}); pass --restart") from None
        self.step = int(st["step"])
        self.resumed_from = self.step

    # ---- the loop ------------------------------------------------------------------------------------
    def run(
        self,
        checkpoint: str | Path | None = None,
        on_step: Callable[[StepRecord], None] | None = None,
    ) -> TrainResult:
        """Train to `cfg.steps`, resuming from `checkpoint` when it exists and saving to it as it goes."""
        if checkpoint is not None and Path(checkpoint).exists():
            self.load_checkpoint(checkpoint)
        while self.step < self.cfg.steps:
            rec = self.train_step()
            if on_step is not None:
                on_step(rec)
            if checkpoint is not None and (self.step % self.cfg.checkpoint_every == 0 or self.step == self.cfg.steps):
                self.save_checkpoint(checkpoint)
        return TrainResult({k: v.detach().clone() for k, v in self.teacher.state_dict().items()},
                           list(self.history), self.resumed_from)
