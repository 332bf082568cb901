"""The `classic` encoder: shapes, determinism, and that its descriptors tell textures apart."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from loss_slam_cli.config import ExtractConfig
from loss_slam_cli.encoder.classic import ClassicEncoder, ClassicParams, spectral_residual
from loss_slam_cli.encoder.registry import build_encoder, encoder_names
from loss_slam_cli.errors import UsageError


def stripes(h: int, w: int, period: int, c0, c1, vertical: bool = False) -> np.ndarray:
    idx = np.arange(w if vertical else h) // (period // 2) % 2
    line = np.where(idx[:, None] == 1, np.array(c1, np.uint8), np.array(c0, np.uint8))
    img = np.broadcast_to(line[None, :, :], (h, w, 3)) if vertical else np.broadcast_to(line[:, None, :], (h, w, 3))
    return np.ascontiguousarray(img)


def checker(h: int, w: int, period: int, c0, c1) -> np.ndarray:
    yy, xx = np.indices((h, w))
    sel = ((yy // period + xx // period) % 2).astype(bool)
    return np.where(sel[..., None], np.array(c1, np.uint8), np.array(c0, np.uint8))


def mean_descriptor(enc: ClassicEncoder, rgb: np.ndarray) -> np.ndarray:
    d = enc.features(rgb).descriptors
    m = d.reshape(-1, d.shape[-1]).mean(0)
    return m / np.linalg.norm(m)


@pytest.mark.parametrize("shape,stride", [((120, 160), 4), ((96, 200), 8), ((64, 64), 2)])
def test_shapes_follow_the_load_size_patch_and_stride(shape, stride):
    enc = ClassicEncoder(ClassicParams(load_size=min(shape), stride=stride))
    rng = np.random.default_rng(0)
    f = enc.features(rng.integers(0, 255, shape + (3,), dtype=np.uint8))
    gh, gw = 1 + (shape[0] - 8) // stride, 1 + (shape[1] - 8) // stride
    assert f.descriptors.shape[:2] == (gh, gw) and f.saliency.shape == (gh, gw)
    assert f.load_shape == shape and f.patch_size == 8 and f.stride == stride
    assert f.descriptors.dtype == np.float32
    assert np.allclose(np.linalg.norm(f.descriptors, axis=-1), 1.0, atol=1e-5)
    assert 0.0 <= f.saliency.min() and f.saliency.max() <= 1.0


def test_resizes_the_smaller_side_to_the_load_size():
    f = ClassicEncoder(ClassicParams(load_size=60, stride=4)).features(np.zeros((120, 200, 3), np.uint8))
    assert f.load_shape == (60, 100)


def test_deterministic():
    rgb = np.random.default_rng(1).integers(0, 255, (90, 120, 3), dtype=np.uint8)
    a, b = ClassicEncoder().features(rgb), ClassicEncoder().features(rgb)
    assert np.array_equal(a.descriptors, b.descriptors) and np.array_equal(a.saliency, b.saliency)


def test_two_crops_of_one_texture_are_closer_than_two_different_textures():
    enc = ClassicEncoder(ClassicParams(load_size=96, stride=4))
    red_green = checker(192, 256, 12, (200, 30, 30), (30, 180, 40))
    blue_yellow_stripes = stripes(192, 256, 10, (30, 40, 200), (220, 210, 40))
    same_a = mean_descriptor(enc, red_green[:96, :128])
    same_b = mean_descriptor(enc, red_green[90:, 120:])
    other = mean_descriptor(enc, blue_yellow_stripes[:96, :128])
    same = float(same_a @ same_b)
    different = max(float(same_a @ other), float(same_b @ other))
    assert same > 0.98
    assert same - different > 0.2


def test_the_same_colours_in_another_texture_are_told_apart_by_the_gradients():
    enc = ClassicEncoder(ClassicParams(load_size=96, stride=4))
    c0, c1 = (200, 30, 30), (30, 180, 40)
    horizontal = mean_descriptor(enc, stripes(96, 128, 12, c0, c1))
    vertical = mean_descriptor(enc, stripes(96, 128, 12, c0, c1, vertical=True))
    again = mean_descriptor(enc, stripes(96, 128, 12, c0, c1)[:, ::-1].copy())
    assert float(horizontal @ again) > float(horizontal @ vertical) + 0.02


def test_saliency_marks_an_object_that_differs_from_the_border():
    img = np.full((120, 160, 3), 128, np.uint8)
    img[40:80, 60:100] = (220, 40, 40)
    f = ClassicEncoder(ClassicParams(load_size=120, stride=4)).features(img)
    gh, gw = f.saliency.shape
    inside = f.saliency[gh * 45 // 120 : gh * 75 // 120, gw * 65 // 160 : gw * 95 // 160].mean()
    outside = np.concatenate([f.saliency[:3].ravel(), f.saliency[-3:].ravel()]).mean()
    assert inside > 0.5 > 0.1 > outside


def test_spectral_residual_is_finite_and_sized():
    gray = np.random.default_rng(2).random((50, 70)).astype(np.float32)
    s = spectral_residual(gray, (12, 17))
    assert s.shape == (12, 17) and np.isfinite(s).all()


def test_registered_for_extract_with_presets():
    assert "classic" in encoder_names()
    enc = build_encoder(ExtractConfig(encoder="classic", preset="fast"))
    assert enc.describe()["stride"] == 8
    enc = build_encoder(ExtractConfig(encoder="classic", preset="paper", stride=2, load_size=100))
    assert enc.describe()["stride"] == 2 and enc.describe()["load_size"] == 100
    with pytest.raises(UsageError):
        build_encoder(ExtractConfig(encoder="classic", stride=9))


def test_border_contrast_is_the_plain_formula():
    # the saliency's border contrast is computed channel by channel; it must equal the direct expression
    from loss_slam_cli.encoder.classic import minmax, spectral_residual

    import cv2

    rgb = (np.random.default_rng(4).random((140, 190, 3)) * 255).astype(np.uint8)
    enc = ClassicEncoder()
    colour = np.random.default_rng(5).random((30, 41, 3)).astype(np.float32)
    border = np.concatenate([colour[0], colour[-1], colour[1:-1, 0], colour[1:-1, -1]])
    d2 = ((colour.reshape(-1, 3)[:, None, :] - border[None, ::2, :]) ** 2).sum(-1)
    contrast = np.sqrt(np.percentile(d2, enc.params.border_percentile, axis=1)).reshape(30, 41)
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
    w = enc.params.spectral_weight
    expected = minmax((1.0 - w) * minmax(contrast) + w * minmax(spectral_residual(gray, (30, 41))))
    np.testing.assert_array_equal(enc.saliency(rgb, colour, (30, 41)), expected)


def test_orientation_shares_are_the_soft_histogram():
    from loss_slam_cli.encoder.classic import ORIENTATION_BINS, pixel_channels

    rgb = (np.random.default_rng(6).random((60, 80, 3)) * 255).astype(np.uint8)
    lab, grad = pixel_channels(rgb, 2.0)
    L = lab[:, :, 0]
    import cv2

    gx, gy = cv2.Sobel(L, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(L, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.sqrt(gx * gx + gy * gy)
    theta = np.mod(np.arctan2(gy, gx), np.pi) / np.pi * ORIENTATION_BINS
    lo = np.floor(theta).astype(np.int64) % ORIENTATION_BINS
    frac = (theta - np.floor(theta)).astype(np.float32)
    expected = np.zeros(L.shape + (ORIENTATION_BINS + 1,), np.float32)
    rows, cols = np.indices(L.shape)
    np.add.at(expected, (rows, cols, lo), mag * (1 - frac))
    np.add.at(expected, (rows, cols, (lo + 1) % ORIENTATION_BINS), mag * frac)
    expected[:, :, ORIENTATION_BINS] = mag
    np.testing.assert_array_equal(grad, expected)


@pytest.mark.parametrize("n", [1, 2, 7, 200])
@pytest.mark.parametrize("percentile", [0.0, 30.0, 50.0, 62.5, 99.99, 100.0])
def test_border_contrast_is_numpys_percentile_to_the_bit(n, percentile):
    from loss_slam_cli.encoder.classic import border_contrast

    rng = np.random.default_rng(n)
    cells = rng.random((2500, 3)).astype(np.float32)
    cells[:50] = 0.25  # ties
    border = rng.random((n, 3)).astype(np.float32)
    border[: n // 2] = 0.25
    d2 = np.square(cells[:, 0:1] - border[:, 0]) + np.square(cells[:, 1:2] - border[:, 1])
    d2 += np.square(cells[:, 2:3] - border[:, 2])
    expected = np.percentile(d2, percentile, axis=1)
    got = border_contrast(cells, border, percentile, chunk=700)  # chunks of cells, one shorter
    assert got.dtype == expected.dtype == np.float32
    assert np.array_equal(got.view(np.uint32), expected.view(np.uint32))


def test_unsigned_angle_is_numpys_mod_to_the_bit():
    from loss_slam_cli.encoder.classic import unsigned_angle

    pi = np.float32(np.pi)
    edges = [pi, -pi, 0.0, -0.0, np.nextafter(pi, 0), np.nextafter(-pi, 0), np.float32(1e-45), np.float32(-1e-45),
             np.float32(-1e-8), np.float32(-pi / 2), np.float32(pi / 2)]
    rng = np.random.default_rng(7)
    gy, gx = (rng.standard_normal(200_000).astype(np.float32) for _ in range(2))
    gy[:1000], gx[:1000] = 0.0, -1.0  # arctan2 of (+-0, negative) is +-pi
    gy[:500] = -0.0
    theta = np.concatenate([np.array(edges, np.float32), np.arctan2(gy, gx), rng.uniform(-pi, pi, 200_000).astype(np.float32)])
    expected = np.mod(theta, np.pi)
    assert np.array_equal(unsigned_angle(theta.copy()).view(np.uint32), expected.view(np.uint32))


def test_descriptors_are_the_plain_formula():
    # features() writes each scale's block in place; it must equal concatenating the parts and scaling them
    import cv2

    from loss_slam_cli.encoder.classic import ORIENTATION_BINS, pixel_channels

    rgb = (np.random.default_rng(8).random((100, 130, 3)) * 255).astype(np.uint8)
    p = ClassicParams(load_size=100, stride=4, scale_weights=(1.0, 0.7, 1.3), std_weight=0.8)
    lab, grad = pixel_channels(rgb, p.chroma_weight)
    gh, gw = 1 + (100 - 8) // 4, 1 + (130 - 8) // 4
    rows = np.ix_(np.arange(gh) * 4 + 4, np.arange(gw) * 4 + 4)

    def means(maps, win):
        return cv2.boxFilter(maps, -1, (win, win), normalize=True, borderType=cv2.BORDER_REFLECT)[rows]

    blocks = []
    for scale, weight in zip(p.scales, p.scale_weights):
        mean, g = means(lab, 8 * scale), means(grad, 8 * scale)
        var = np.maximum(means(lab * lab, 8 * scale) - mean * mean, 0.0)
        hist = g[:, :, :ORIENTATION_BINS] / np.maximum(g[:, :, :ORIENTATION_BINS].sum(-1, keepdims=True), 1e-6) - 1.0 / ORIENTATION_BINS
        energy = g[:, :, ORIENTATION_BINS:]
        block = np.concatenate([mean - np.array([0.5, 0.0, 0.0], np.float32), p.std_weight * np.sqrt(var),
                                p.gradient_weight * hist * np.minimum(energy * 4.0, 1.0), p.gradient_weight * energy], axis=-1)
        blocks.append(weight * block)
    desc = np.concatenate(blocks, axis=-1).astype(np.float32)
    desc /= np.maximum(np.linalg.norm(desc, axis=-1, keepdims=True), 1e-8)
    np.testing.assert_array_equal(ClassicEncoder(p).features(rgb).descriptors, desc)


def test_the_offline_encoder_runs_without_importing_torch(tmp_path):
    """`auto` without DINO weights is the classic encoder, which needs no torch: choosing it and extracting with it
    must not pay torch's import (seconds of CPU)."""
    import subprocess
    import sys

    sample = Path(__file__).resolve().parents[1] / "sample_data" / "sim_room"
    script = (
        "import sys\n"
        "from loss_slam_cli.cli import main\n"
        f"sys.argv = ['loss-slam', 'extract', {str(sample)!r}, '--run', {str(tmp_path / 'run')!r}, '--every', '40']\n"
        "try:\n    main()\nexcept SystemExit as exc:\n    assert not exc.code, exc.code\n"
        "print('torch imported' if 'torch' in sys.modules else 'no torch')\n"
    )
    env = {**__import__("os").environ, "TORCH_HOME": str(tmp_path / "empty_torch_home")}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "no torch"
    assert (tmp_path / "run" / "features" / "frame_000000.npz").is_file()


def test_the_hub_cache_folder_follows_torchs_rules_without_torch(monkeypatch, tmp_path):
    import sys

    import torch

    from loss_slam_cli.encoder import official

    for env in ({"TORCH_HOME": str(tmp_path / "th")}, {"XDG_CACHE_HOME": str(tmp_path / "xdg")}, {}):
        monkeypatch.delenv("TORCH_HOME", raising=False)
        monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
        for key, value in env.items():
            monkeypatch.setenv(key, value)
        with_torch = official.hub_checkpoint_dir()
        monkeypatch.delitem(sys.modules, "torch")
        assert official.hub_checkpoint_dir() == with_torch == Path(torch.hub.get_dir()) / "checkpoints"
        monkeypatch.setitem(sys.modules, "torch", torch)
