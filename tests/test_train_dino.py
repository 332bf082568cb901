"""DINO training: the loss, centre, EMA and schedule formulas, one step of learning, and exact resume."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from loss_slam_cli.config import TrainConfig
from loss_slam_cli.encoder.train.head import DINOHead
from loss_slam_cli.encoder.train.loss import DINOLoss
from loss_slam_cli.encoder.train.multicrop import MultiCrop
from loss_slam_cli.encoder.train.schedules import CosineSchedule, LinearWarmup
from loss_slam_cli.encoder.train.trainer import DINOTrainer, ema_update
from loss_slam_cli.errors import UsageError

TINY = TrainConfig(
    embed_dim=32, depth=1, num_heads=2, patch_size=8, out_dim=64, head_hidden_dim=64, head_bottleneck_dim=16,
    global_size=32, local_size=16, n_local=2, batch_size=4, steps=6, warmup_steps=2, lr=1e-3,
    freeze_last_layer_steps=1, checkpoint_every=1, seed=3,
)


def tiny_images(n: int = 6, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        im = np.zeros((48, 64, 3), np.uint8)
        im[:] = rng.integers(0, 255, 3)
        y, x = rng.integers(0, 24), rng.integers(0, 32)
        im[y : y + 20, x : x + 28] = rng.integers(0, 255, 3)
        out.append(im)
    return out


def test_dino_loss_matches_the_formula_over_all_pairs_of_different_views():
    torch.manual_seed(0)
    K, B = 10, 3
    loss_fn = DINOLoss(K, student_temp=0.1, center_momentum=0.9)
    loss_fn.center.copy_(torch.randn(1, K))
    center = loss_fn.center.clone()
    student = [torch.randn(B, K) for _ in range(4)]  # 2 global + 2 local
    teacher = [torch.randn(B, K) for _ in range(2)]
    loss, stats = loss_fn(student, teacher, teacher_temp=0.04)
    expected, pairs = 0.0, 0
    for i in range(2):
        p = F.softmax((teacher[i] - center) / 0.04, dim=-1)
        for v in range(4):
            if v != i:
                expected += (-(p * F.log_softmax(student[v] / 0.1, dim=-1)).sum(-1)).mean()
                pairs += 1
    assert pairs == 6
    assert torch.allclose(loss, expected / pairs, atol=1e-6)
    assert stats.ln_k == pytest.approx(math.log(K))
    assert 0 < stats.teacher_entropy < math.log(K)


def test_centre_update_is_the_momentum_mean_of_teacher_outputs():
    loss_fn = DINOLoss(5, center_momentum=0.8)
    c0 = torch.arange(5.0).view(1, 5)
    loss_fn.center.copy_(c0)
    out = torch.randn(7, 5)
    loss_fn.update_center(out)
    assert torch.allclose(loss_fn.center, 0.8 * c0 + 0.2 * out.mean(0, keepdim=True), atol=1e-6)
    # the loss call itself updates the centre from both global views' teacher outputs, after using the old one
    t = [torch.randn(3, 5), torch.randn(3, 5)]
    before = loss_fn.center.clone()
    loss_fn([torch.randn(3, 5)] * 3, t, 0.04)
    assert torch.allclose(loss_fn.center, 0.8 * before + 0.2 * torch.cat(t).mean(0, keepdim=True), atol=1e-6)


def test_ema_update_matches_its_formula():
    torch.manual_seed(1)
    student, teacher = torch.nn.Linear(4, 3), torch.nn.Linear(4, 3)
    old = [p.detach().clone() for p in teacher.parameters()]
    ema_update(teacher, student, 0.99)
    for t_new, t_old, s in zip(teacher.parameters(), old, student.parameters()):
        assert torch.allclose(t_new, 0.99 * t_old + 0.01 * s, atol=1e-7)


def test_schedules_match_their_formulas():
    s = CosineSchedule(base=1.0, final=0.1, total_steps=110, warmup_steps=10, warmup_start=0.0)
    assert s(0) == 0.0
    assert s(5) == pytest.approx(0.5)
    assert s(10) == pytest.approx(1.0)
    assert s(60) == pytest.approx(0.1 + 0.45 * (1 + math.cos(math.pi * 0.5)))
    assert s(110) == pytest.approx(0.1)
    assert s(500) == pytest.approx(0.1)  # clamped past the end
    m = CosineSchedule(0.996, 1.0, 100)
    assert m(0) == pytest.approx(0.996) and m(100) == pytest.approx(1.0)
    assert all(m(i) <= m(i + 1) for i in range(100))
    t = LinearWarmup(0.04, 0.07, 30)
    assert t(0) == pytest.approx(0.04) and t(15) == pytest.approx(0.055) and t(30) == t(99) == pytest.approx(0.07)


def test_head_last_layer_is_weight_normalised():
    head = DINOHead(8, 12, hidden_dim=16, bottleneck_dim=4, norm_last_layer=True)
    assert not head.last_layer_g.requires_grad
    logits = head(torch.randn(5, 8))
    assert logits.shape == (5, 12)
    assert logits.abs().max() <= 1.0 + 1e-5  # unit bottleneck . unit prototypes = cosines
    free = DINOHead(8, 12, hidden_dim=16, bottleneck_dim=4, norm_last_layer=False)
    assert free.last_layer_g.requires_grad


def test_multicrop_views_are_seeded_and_shaped():
    mc = MultiCrop(global_size=32, local_size=16, n_local=3)
    im = tiny_images(1)[0]
    a = mc(im, np.random.default_rng(5))
    b = mc(im, np.random.default_rng(5))
    c = mc(im, np.random.default_rng(6))
    assert [v.shape for v in a] == [(3, 32, 32)] * 2 + [(3, 16, 16)] * 3
    assert all(torch.equal(x, y) for x, y in zip(a, b))
    assert not all(torch.equal(x, y) for x, y in zip(a, c))


def test_one_training_step_lowers_the_loss_on_a_fixed_batch():
    # teacher frozen (momentum 1) so the target stays put; the last layer is free from the start
    cfg = dataclasses.replace(TINY, teacher_momentum=1.0, freeze_last_layer_steps=0, warmup_steps=0, lr=1e-5)
    tr = DINOTrainer(cfg, tiny_images())
    views = tr.batch(0)

    def loss_now() -> float:
        center = tr.loss.center.clone()
        with torch.no_grad():
            loss, _, _ = tr.forward(views, cfg.teacher_temp)
        tr.loss.center.copy_(center)
        return float(loss)

    before = loss_now()
    center = tr.loss.center.clone()
    tr.train_step(views)
    tr.loss.center.copy_(center)
    after = loss_now()
    assert after < before - 1e-4


def test_resume_after_an_interruption_gives_identical_parameters(tmp_path):
    images = tiny_images()
    straight = DINOTrainer(TINY, images).run(checkpoint=tmp_path / "a.ckpt")

    class Stop(Exception):
        pass

    def interrupt(rec):
        if rec.step == 2:
            raise Stop

    first = DINOTrainer(TINY, images)
    with pytest.raises(Stop):
        first.run(checkpoint=tmp_path / "b.ckpt", on_step=interrupt)
    resumed_trainer = DINOTrainer(TINY, images)
    resumed = resumed_trainer.run(checkpoint=tmp_path / "b.ckpt")
    assert resumed.resumed_from == 2  # step 2 ran but was not saved: redone
    assert straight.teacher_backbone.keys() == resumed.teacher_backbone.keys()
    for k in straight.teacher_backbone:
        assert torch.equal(straight.teacher_backbone[k], resumed.teacher_backbone[k]), k
    assert [r.loss for r in resumed.history] == [r.loss for r in straight.history]


def test_resume_refuses_a_checkpoint_made_with_other_settings(tmp_path):
    images = tiny_images()
    cfg = dataclasses.replace(TINY, steps=1)
    DINOTrainer(cfg, images).run(checkpoint=tmp_path / "c.ckpt")
    other = dataclasses.replace(cfg, lr=5e-3)
    with pytest.raises(UsageError, match="lr"):
        DINOTrainer(other, images).run(checkpoint=tmp_path / "c.ckpt")
    with pytest.raises(UsageError, match="other data"):
        DINOTrainer(cfg, tiny_images(seed=9)).run(checkpoint=tmp_path / "c.ckpt")


def test_koleo_is_the_mean_negative_log_nearest_neighbour_distance():
    from loss_slam_cli.encoder.train.loss import koleo_loss

    x = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    d01 = math.sqrt(2.0)
    # nearest neighbours: 0 -> 1, 1 -> 0 (or 2, the same distance), 2 -> 1
    assert float(koleo_loss(x)) == pytest.approx(-math.log(d01), abs=1e-6)
    bunched = torch.tensor([[1.0, 0.0], [1.0, 0.01], [1.0, -0.01]])
    assert float(koleo_loss(bunched)) > float(koleo_loss(x)) + 3.0


def test_koleo_weight_adds_the_term_to_the_training_loss():
    cfg = dataclasses.replace(TINY, koleo_weight=0.5)
    tr = DINOTrainer(cfg, tiny_images())
    rec = tr.train_step()
    assert rec.koleo != 0.0 and math.isfinite(rec.koleo)
    assert DINOTrainer(TINY, tiny_images()).train_step().koleo == 0.0
