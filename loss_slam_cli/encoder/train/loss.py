"""DINO's loss: the teacher's output is centred (momentum mean) and sharpened (low temperature),
the student's is softened (0.1); cross-entropy summed over every (teacher view, student view) pair of
different views, averaged over pairs and samples (eqs. 1-3 of the paper)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass
class LossStats:
    """Collapse diagnostics of one step: `teacher_entropy` -> ln K means uniform collapse;
    `batch_entropy` (entropy of the mean teacher distribution) -> 0 means one-dimension collapse;
    their difference -> 0 means the teacher gives every image the same distribution (either collapse)."""

    loss: float
    teacher_entropy: float
    batch_entropy: float
    ln_k: float

    @property
    def information(self) -> float:
        """I(image; prototype) of the teacher = H(mean p) - mean H(p): ~0 when it says the same for every image."""
        return self.batch_entropy - self.teacher_entropy


class DINOLoss(nn.Module):
    def __init__(self, out_dim: int, student_temp: float = 0.1, center_momentum: float = 0.9):
        super().__init__()
        self.out_dim = out_dim
        self.student_temp = student_temp
        self.center_momentum = center_momentum
        self.register_buffer("center", torch.zeros(1, out_dim))

    def teacher_probabilities(self, teacher_out: torch.Tensor, teacher_temp: float) -> torch.Tensor:
        return F.softmax((teacher_out - self.center) / teacher_temp, dim=-1)

    def forward(
        self, student_out: list[torch.Tensor], teacher_out: list[torch.Tensor], teacher_temp: float
    ) -> tuple[torch.Tensor, LossStats]:
        """student_out: one (B, K) tensor per view (globals first); teacher_out: one per global view.
        Updates the centre (after computing the loss) from this step's teacher outputs."""
        teacher_p = [self.teacher_probabilities(t, teacher_temp).detach() for t in teacher_out]
        student_logp = [F.log_softmax(s / self.student_temp, dim=-1) for s in student_out]
        total, pairs = 0.0, 0
        for i, q in enumerate(teacher_p):
            for v, logp in enumerate(student_logp):
                if v == i:  # the same view
                    continue
                total = total + torch.sum(-q * logp, dim=-1).mean()
                pairs += 1
        loss = total / pairs
        with torch.no_grad():
            p = torch.cat(teacher_p)
            entropy = float(-(p * torch.log(p.clamp_min(1e-12))).sum(-1).mean())
            mean_p = p.mean(0)
            batch_entropy = float(-(mean_p * torch.log(mean_p.clamp_min(1e-12))).sum())
            self.update_center(torch.cat(teacher_out))
        return loss, LossStats(float(loss.detach()), entropy, batch_entropy, math.log(self.out_dim))

    @torch.no_grad()
    def update_center(self, teacher_out: torch.Tensor) -> None:
        """c <- m c + (1 - m) mean_batch(g_t(x))."""
        batch_center = teacher_out.mean(dim=0, keepdim=True)
        self.center.mul_(self.center_momentum).add_(batch_center, alpha=1.0 - self.center_momentum)


def koleo_loss(x: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Kozachenko-Leonenko entropy regulariser (Sablayrolles et al. 2019; DINOv2 uses it against collapse):
    -mean_i log(min_{j != i} |x_i - x_j|) over L2-normalised rows; large when rows bunch together."""
    x = F.normalize(x, dim=-1, eps=eps)
    with torch.no_grad():
        sim = x @ x.t()
        sim.fill_diagonal_(-2.0)
        nearest = sim.argmax(dim=1)
    distance = (x - x[nearest]).norm(dim=-1)
    return -torch.log(distance + eps).mean()
