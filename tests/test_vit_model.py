"""The ViT: official DINO key layout, stride change, position-embedding interpolation, facets vs a reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from extract_helpers import TINY, tiny_vit
from loss_slam_cli.encoder.vit import VisionTransformer, ViTArch, vit_base, vit_small, vit_tiny


def official_keys(depth: int) -> set[str]:
    keys = {"cls_token", "pos_embed", "patch_embed.proj.weight", "patch_embed.proj.bias", "norm.weight", "norm.bias"}
    for n in range(depth):
        for part in ("norm1", "attn.qkv", "attn.proj", "norm2", "mlp.fc1", "mlp.fc2"):
            keys |= {f"blocks.{n}.{part}.weight", f"blocks.{n}.{part}.bias"}
    return keys


def test_vit_small_8_has_the_official_keys_and_shapes():
    with torch.device("meta"):  # shapes only: no time spent on random init
        model, base, tiny = vit_small(8), vit_base(16), vit_tiny(16)
    state = model.state_dict()
    assert set(state) == official_keys(12)
    assert state["pos_embed"].shape == (1, 785, 384)  # 224 / 8 = 28; 28^2 + CLS
    assert state["patch_embed.proj.weight"].shape == (384, 3, 8, 8)
    assert state["blocks.11.attn.qkv.weight"].shape == (1152, 384)
    assert state["blocks.0.mlp.fc1.weight"].shape == (1536, 384)
    assert base.state_dict()["pos_embed"].shape == (1, 197, 768) and base.num_heads == 12
    assert tiny.num_heads == 3 and tiny.embed_dim == 192
    assert all(m.eps == 1e-6 for m in model.modules() if isinstance(m, torch.nn.LayerNorm))


def test_arch_roundtrip_and_validation():
    arch = ViTArch(patch_size=8, embed_dim=32, depth=3, num_heads=4, img_size=32)
    assert ViTArch.from_dict(arch.to_dict()) == arch
    assert VisionTransformer.from_arch(arch).arch == arch
    with pytest.raises(ValueError, match="divisible"):
        ViTArch(embed_dim=30, num_heads=4)


def test_stride_and_grid():
    model = tiny_vit()
    assert model.stride == 8 and model.grid_shape(48, 64) == (6, 8)
    model.set_stride(4)
    assert model.grid_shape(48, 64) == (11, 15)
    assert model.grid_shape(50, 67) == (11, 15)  # the remainder that no patch covers is dropped
    with pytest.raises(ValueError):
        model.set_stride(9)
    with pytest.raises(ValueError):
        model.grid_shape(7, 64)
    with pytest.raises(ValueError, match="3 blocks"):
        model.layer_index(3)
    assert model.layer_index(-1) == 2


def test_pos_embed_interpolation_keeps_native_grid_and_resizes_bicubically():
    model = tiny_vit()
    assert model.interpolate_pos_encoding(4, 4) is model.pos_embed
    out = model.interpolate_pos_encoding(7, 9)
    assert out.shape == (1, 1 + 63, TINY["embed_dim"])
    assert torch.equal(out[:, 0], model.pos_embed[:, 0])  # the CLS position is not interpolated
    # A field that is linear in the grid position stays (nearly) linear under bicubic resizing.
    with torch.no_grad():
        rows, cols = torch.meshgrid(torch.arange(4.0), torch.arange(4.0), indexing="ij")
        model.pos_embed[0, 1:, 0] = (rows + cols).flatten()
    field = model.interpolate_pos_encoding(8, 8)[0, 1:, 0].reshape(8, 8).detach()
    assert torch.all(field[:, 1:] > field[:, :-1]) and torch.all(field[1:] > field[:-1])


# ---- a straightforward reference: loops over patches, explicit softmax attention, float64 ------------------------


def _layer_norm(x, w, b, eps=1e-6):
    mu = x.mean(-1, keepdims=True)
    var = ((x - mu) ** 2).mean(-1, keepdims=True)
    return (x - mu) / np.sqrt(var + eps) * w + b


def _gelu(x):
    return 0.5 * x * (1 + np.vectorize(math.erf)(x / math.sqrt(2)))


def _reference(model: VisionTransformer, img: np.ndarray, stride: int, layer: int):
    """q, k, v of block `layer` (heads, T, hd), its output tokens (T, D) and the CLS softmax attention (heads, T)."""
    s = {k: v.detach().double().numpy() for k, v in model.state_dict().items()}
    p, d, h = model.patch_size, model.embed_dim, model.num_heads
    hd = d // h
    _, height, width = img.shape
    gh, gw = 1 + (height - p) // stride, 1 + (width - p) // stride
    w_patch = s["patch_embed.proj.weight"].reshape(d, -1)
    tokens = [s["cls_token"][0, 0]]
    for i in range(gh):
        for j in range(gw):
            patch = img[:, i * stride : i * stride + p, j * stride : j * stride + p].reshape(-1)
            tokens.append(w_patch @ patch + s["patch_embed.proj.bias"])
    x = np.stack(tokens)
    x = x + model.interpolate_pos_encoding(gh, gw)[0].detach().double().numpy()
    for n in range(layer + 1):
        pre = f"blocks.{n}."
        y = _layer_norm(x, s[pre + "norm1.weight"], s[pre + "norm1.bias"])
        qkv = y @ s[pre + "attn.qkv.weight"].T + s[pre + "attn.qkv.bias"]
        q, k, v = (qkv[:, c * d : (c + 1) * d].reshape(-1, h, hd).transpose(1, 0, 2) for c in range(3))
        logits = q @ k.transpose(0, 2, 1) / math.sqrt(hd)
        attn = np.exp(logits - logits.max(-1, keepdims=True))
        attn /= attn.sum(-1, keepdims=True)
        out = (attn @ v).transpose(1, 0, 2).reshape(-1, d)
        x = x + out @ s[pre + "attn.proj.weight"].T + s[pre + "attn.proj.bias"]
        y = _layer_norm(x, s[pre + "norm2.weight"], s[pre + "norm2.bias"])
        hidden = _gelu(y @ s[pre + "mlp.fc1.weight"].T + s[pre + "mlp.fc1.bias"])
        x = x + hidden @ s[pre + "mlp.fc2.weight"].T + s[pre + "mlp.fc2.bias"]
    return {"query": q, "key": k, "value": v, "token": x, "cls_attention": attn[:, 0]}, (gh, gw)


@pytest.mark.parametrize("stride", [4, 8])
def test_facets_equal_a_straightforward_reference(stride):
    model = tiny_vit()
    model.set_stride(stride)
    img = np.random.default_rng(3).standard_normal((3, 36, 44))
    ref, grid = _reference(model, img, stride, layer=2)
    x = torch.from_numpy(img[None]).float()
    with torch.inference_mode():
        for facet in ("key", "query", "value", "token"):
            out = model.facets(x, 2, facet, cls_attention=True)
            assert out.grid == grid
            expected = ref[facet] if facet != "token" else ref["token"].reshape(-1, 4, 8).transpose(1, 0, 2)
            got = out.facet[0].double().numpy()
            assert got.shape == expected.shape
            scale = max(1.0, np.abs(expected).max())  # float32 against float64: relative to the magnitude
            assert np.abs(got - expected).max() / scale < 1e-5, facet
        assert np.abs(out.cls_attention[0].double().numpy() - ref["cls_attention"][:, 1:]).max() < 1e-5
        assert ref["cls_attention"][:, 1:].max() > 3 / out.cls_attention.shape[-1]  # attention is far from uniform


def test_facets_in_float64_match_the_reference_tightly():
    model = tiny_vit().double()
    model.set_stride(4)
    img = np.random.default_rng(4).standard_normal((3, 32, 40))
    ref, _ = _reference(model, img, 4, layer=1)
    with torch.inference_mode():
        out = model.facets(torch.from_numpy(img[None]), 1, "key", cls_attention=True)
    assert np.abs(out.facet[0].numpy() - ref["key"]).max() < 1e-9
    assert np.abs(out.cls_attention[0].numpy() - ref["cls_attention"][:, 1:]).max() < 1e-12


def test_forward_is_dino_cls_output_after_norm():
    model = tiny_vit()
    img = np.random.default_rng(5).standard_normal((3, 32, 32))
    ref, _ = _reference(model, img, 8, layer=2)
    s = model.state_dict()
    expected = _layer_norm(ref["token"][0], s["norm.weight"].double().numpy(), s["norm.bias"].double().numpy())
    with torch.inference_mode():
        got = model(torch.from_numpy(np.stack([img, img])).float())
    assert got.shape == (2, TINY["embed_dim"])
    assert np.abs(got[0].double().numpy() - expected).max() < 1e-4
    # the same image twice in one batch: the same output up to float32 rounding (on several threads torch may
    # sum the two rows in different orders; bitwise equal only on one, as after faiss has set OpenMP's to 1)
    torch.testing.assert_close(got[0], got[1], rtol=0, atol=1e-5)


def test_unknown_facet_is_rejected():
    with pytest.raises(ValueError, match="unknown facet"):
        tiny_vit().facets(torch.zeros(1, 3, 32, 32), 0, "keys")


def test_interpolated_position_embedding_is_cached_only_while_the_parameter_is_unchanged():
    model = tiny_vit()
    with torch.inference_mode():
        first = model.interpolate_pos_encoding(5, 6)
        assert model.interpolate_pos_encoding(5, 6) is first
    with torch.no_grad():
        model.pos_embed.mul_(2.0)  # e.g. an optimiser step
    with torch.inference_mode():
        assert torch.allclose(model.interpolate_pos_encoding(5, 6)[:, 1:], 2 * first[:, 1:], atol=1e-5)
    out = model.interpolate_pos_encoding(5, 6)  # with gradients: never cached, differentiable
    assert out.requires_grad
