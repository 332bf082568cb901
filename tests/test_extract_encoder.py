"""The dense encoder: descriptor / saliency shapes, the paper's saliency recipe, presets, dtypes, determinism."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from extract_helpers import image, save_checkpoint, tiny_vit, vits8_file  # noqa: F401 (a fixture)
from loss_slam_cli.config import ExtractConfig
from loss_slam_cli.encoder.preprocess import load_shape, normalize, resize_nearest, resize_rgb
from loss_slam_cli.encoder.registry import build_encoder, encoder_names, register_encoder, resolve_config
from loss_slam_cli.errors import UsageError


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory):
    return save_checkpoint(tiny_vit(), tmp_path_factory.mktemp("tiny") / "tiny.pth", arch=True)


def tiny_encoder(tiny_file, **kw):
    return build_encoder(ExtractConfig(encoder="vit", weights=str(tiny_file), dtype=kw.pop("dtype", "float32"), **kw))


def test_load_shape_is_torchvision_resize_of_the_smaller_side():
    assert load_shape((480, 640), 350) == (350, 466)
    assert load_shape((640, 480), 350) == (466, 350)
    assert load_shape((120, 160), 60) == (60, 80)


def test_nearest_resize_picks_the_same_pixels_as_pil():
    rng = np.random.default_rng(0)
    for (h, w), (gh, gw) in [((21, 29), (86, 115)), ((44, 58), (86, 115)), ((102, 7), (103, 13)), ((9, 9), (4, 5))]:
        grid = rng.random((h, w)).astype(np.float32)
        pil = np.asarray(Image.fromarray(grid, mode="F").resize((gw, gh), Image.NEAREST))
        assert np.array_equal(resize_nearest(grid, (gh, gw)), pil)


@pytest.mark.parametrize(
    "size, load, stride, grid",
    [
        ((48, 64), 48, 4, (11, 15)),
        ((64, 48), 48, 4, (15, 11)),
        ((60, 80), 40, 2, (17, 23)),
        ((50, 70), 40, 8, (5, 7)),
    ],
)
def test_descriptor_and_saliency_shapes(tiny_file, size, load, stride, grid):
    f = tiny_encoder(tiny_file, load_size=load, stride=stride).features(image(0, *size))
    assert f.load_shape == load_shape(size, load)
    assert f.descriptors.shape == (*grid, 32) and f.descriptors.dtype == np.float32
    assert f.saliency.shape == grid and f.saliency.dtype == np.float32
    assert f.saliency.min() == 0.0 and f.saliency.max() == 1.0
    assert (f.patch_size, f.stride) == (8, stride)


def test_descriptors_are_the_last_key_facet_with_heads_concatenated(tiny_file):
    encoder = tiny_encoder(tiny_file, load_size=40, stride=4)
    rgb = image(1, 60, 80)
    f = encoder.features(rgb)
    model = tiny_vit()
    model.set_stride(4)
    x = torch.from_numpy(normalize(resize_rgb(rgb, (40, 53)))[None])
    with torch.inference_mode():
        key = model.facets(x, 2, "key").facet[0, :, 1:]  # heads x tokens x 8
    gh, gw = f.descriptors.shape[:2]
    for head in range(4):
        np.testing.assert_array_equal(f.descriptors[..., head * 8 : (head + 1) * 8], key[head].reshape(gh, gw, 8).numpy())


def test_saliency_is_the_low_res_cls_attention_of_the_chosen_heads(tiny_file):
    encoder = tiny_encoder(tiny_file, load_size=48, stride=4, saliency_heads=[0, 2])
    rgb = image(2, 96, 128)
    f = encoder.features(rgb)
    model = tiny_vit()
    model.set_stride(8)
    x = torch.from_numpy(normalize(resize_rgb(rgb, (24, 32)))[None])  # half of the 48 x 64 load size
    with torch.inference_mode():
        attention = model.facets(x, 2, None, cls_attention=True).cls_attention[0].numpy()
    mean = attention[[0, 2]].mean(axis=0).reshape(3, 4)
    expected = (mean - mean.min()) / (mean.max() - mean.min())
    np.testing.assert_allclose(f.saliency, resize_nearest(expected.astype(np.float32), (11, 15)), atol=1e-6)


def test_fast_preset_is_one_stride_8_pass(tiny_file):
    encoder = tiny_encoder(tiny_file, preset="fast")
    d = encoder.describe()
    assert (d["load_size"], d["stride"], d["saliency"]["scale"], d["saliency"]["stride"]) == (224, 8, 1.0, 8)
    assert encoder.settings.single_pass
    f = encoder.features(image(3, 120, 160))
    assert f.load_shape == (224, 298) and f.descriptors.shape == (28, 37, 32) and f.saliency.shape == (28, 37)


def test_every_preset_parameter_can_be_set_alone(tiny_file):
    cfg = resolve_config(ExtractConfig(encoder="vit", weights=str(tiny_file), preset="fast", load_size=300))
    assert (cfg.load_size, cfg.stride, cfg.saliency_scale) == (300, 8, 1.0)
    cfg = resolve_config(ExtractConfig(encoder="dino_vits8", preset="paper", stride=8, saliency_heads=[1]))
    assert (cfg.load_size, cfg.stride, cfg.saliency_heads, cfg.saliency_scale, cfg.saliency_stride) == (350, 8, [1], 0.5, 8)
    with pytest.raises(UsageError, match="unknown preset 'fastest'.*paper, fast"):
        resolve_config(ExtractConfig(preset="fastest"))


def test_bad_settings_are_usage_errors(tiny_file):
    with pytest.raises(UsageError, match="heads \\[4\\] do not exist"):
        tiny_encoder(tiny_file, saliency_heads=[0, 4])
    with pytest.raises(UsageError, match="larger than the patch size"):
        tiny_encoder(tiny_file, stride=16)
    with pytest.raises(UsageError, match="layer 5 does not exist"):
        tiny_encoder(tiny_file, layer=5)
    with pytest.raises(UsageError, match="unknown facet"):
        tiny_encoder(tiny_file, facet="keys")
    with pytest.raises(UsageError, match="unknown dtype"):
        tiny_encoder(tiny_file, dtype="float16")
    if not torch.cuda.is_available():
        with pytest.raises(UsageError, match="CUDA is not available"):
            tiny_encoder(tiny_file, device="cuda")
    with pytest.raises(UsageError, match="unknown encoder 'dino_vits9'.*dino_vits8"):
        build_encoder(ExtractConfig(encoder="dino_vits9"))


@pytest.mark.parametrize("facet", ["query", "value", "token"])
def test_other_facets(tiny_file, facet):
    f = tiny_encoder(tiny_file, load_size=32, facet=facet, layer=1).features(image(4, 32, 32))
    assert f.descriptors.shape == (7, 7, 32)


def test_deterministic_and_batch_matches_single(tiny_file):
    images = [image(i, 48, 64) for i in range(3)]
    for dtype in ("float32", "bfloat16"):
        a = tiny_encoder(tiny_file, load_size=48, dtype=dtype)
        b = tiny_encoder(tiny_file, load_size=48, dtype=dtype)
        one = [a.features(rgb) for rgb in images]
        again = [b.features(rgb) for rgb in images]
        for x, y in zip(one, again):
            assert np.array_equal(x.descriptors, y.descriptors) and np.array_equal(x.saliency, y.saliency)
        batched = a.features_batch(images + [image(9, 40, 60)])  # a different size goes in its own group
        assert batched[3].descriptors.shape == (11, 17, 32)
        for x, y in zip(one, batched):
            np.testing.assert_allclose(x.descriptors, y.descriptors, rtol=1e-2 if dtype == "bfloat16" else 1e-5, atol=1e-3)


def test_bfloat16_descriptors_are_close_to_float32(tiny_file):
    rgb = image(5, 96, 128)
    exact = tiny_encoder(tiny_file, load_size=64, dtype="float32").features(rgb)
    fast = tiny_encoder(tiny_file, load_size=64, dtype="bfloat16").features(rgb)
    a = exact.descriptors.reshape(-1, 32)
    b = fast.descriptors.reshape(-1, 32)
    cosine = (a * b).sum(1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
    assert cosine.min() > 0.99
    assert np.abs(exact.saliency - fast.saliency).mean() < 0.05


def test_vits8_shapes_on_a_tiny_image(vits8_file):
    encoder = build_encoder(ExtractConfig(weights=str(vits8_file), load_size=32, dtype="float32"))
    f = encoder.features(image(6, 32, 48))
    assert f.descriptors.shape == (7, 11, 384) and f.saliency.shape == (7, 11)
    assert np.isfinite(f.descriptors).all()


def test_registering_another_encoder(tiny_file):
    calls = []

    def factory(cfg):
        calls.append(cfg)
        return tiny_encoder(tiny_file, load_size=cfg.load_size)

    register_encoder("test_wrapped", factory, presets={"paper": {"load_size": 40}, "fast": {"load_size": 24}})
    assert "test_wrapped" in encoder_names()
    encoder = build_encoder(ExtractConfig(encoder="test_wrapped", preset="fast"))
    assert calls[0].load_size == 24 and encoder.features(image(7, 48, 64)).load_shape == (24, 32)
