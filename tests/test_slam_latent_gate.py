"""alpha: given, or from the encoder's measured latent statistics in the detections header."""

import pytest

from loss_slam_cli.config import ConfigError, load_config
from loss_slam_cli.encoder.gate_statistics import gate_statistics
from loss_slam_cli.errors import UsageError
from loss_slam_cli.slam.latent_gate import FALLBACK_ALPHA, gate_alpha


def test_auto_alpha_follows_the_encoder_and_a_number_wins():
    stats = {"encoder": "classic", "latent": {"alpha": 0.71, "rule": "min(...)"}}
    assert gate_alpha("auto", stats)[0] == 0.71 and "classic" in gate_alpha("auto", stats)[1]
    assert gate_alpha(0.5, stats) == (0.5, "given")
    assert gate_alpha("auto", None)[0] == FALLBACK_ALPHA
    with pytest.raises(UsageError, match="alpha"):
        gate_alpha("high", stats)


def test_measured_statistics_apply_to_the_settings_they_were_measured_with():
    from loss_slam_cli.encoder.classic import ClassicEncoder, ClassicParams
    from loss_slam_cli.encoder.gate_statistics import manifest_statistics
    from loss_slam_cli.pipeline.slam_run import resolved_alpha
    from loss_slam_cli.config import SlamConfig

    stats = manifest_statistics("classic")[0]  # models/classic.json, written by bench/latent_gate.py --write-manifest
    measured = ClassicEncoder(ClassicParams(**stats["measured_with"])).describe()
    other = ClassicEncoder(ClassicParams(load_size=200, stride=8)).describe()
    assert gate_statistics(measured) is stats and gate_statistics(other) is None
    alpha = stats["latent"]["alpha"]
    assert -1 < alpha < 1 and resolved_alpha(SlamConfig(), {"encoder": measured})[0] == alpha
    assert resolved_alpha(SlamConfig(), {"encoder": other, "source": "segment"})[0] == FALLBACK_ALPHA
    assert resolved_alpha(SlamConfig(), {"source": "oracle"})[0] == FALLBACK_ALPHA
    assert gate_statistics({"name": "tiny_dino", "weights_sha256": "not these weights"}) is None


@pytest.mark.parametrize("encoder", ["classic", "tiny_dino"])
def test_every_preset_of_a_shipped_encoder_has_its_own_measured_statistics(encoder):
    """`fast` extracts at another load size and stride than `paper`: its latents and points are measured on their
    own (with `paper`'s or the fallback, the gates are far too tight for it: more duplicate landmarks)."""
    from loss_slam_cli.config import ExtractConfig
    from loss_slam_cli.encoder.registry import build_encoder, encoder_presets

    found = {}
    for preset in encoder_presets(encoder):
        description = build_encoder(ExtractConfig(encoder=encoder, preset=preset)).describe()
        stats = gate_statistics(description)
        assert stats is not None, f"{encoder} at --preset {preset} has no measured gate statistics"
        assert all(description[k] == v for k, v in stats["measured_with"].items())
        size, stride = description["load_size"], description["stride"]
        assert f"at load_size {size}, stride {stride}" in gate_alpha("auto", stats)[1]  # report.json says which
        found[preset] = stats
    assert found["fast"]["measured_with"] != found["paper"]["measured_with"]
    assert found["fast"]["point_noise"] != found["paper"]["point_noise"]


def test_a_manifest_holds_one_block_or_a_list_of_them():
    from loss_slam_cli.encoder.gate_statistics import statistics_blocks

    paper = {"measured_with": {"load_size": 350, "stride": 4}, "latent": {"alpha": 0.7}}
    fast = {"measured_with": {"load_size": 240, "stride": 8}, "latent": {"alpha": 0.6}}
    assert statistics_blocks({"gate_statistics": paper}) == ({**paper, "weights_sha256": None},)
    both = statistics_blocks({"gate_statistics": [paper, fast], "weights_sha256": "abc"})
    assert [b["latent"]["alpha"] for b in both] == [0.7, 0.6] and {b["weights_sha256"] for b in both} == {"abc"}
    assert statistics_blocks({}) == ()


def test_config_alpha_takes_a_number_or_auto(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[slam]\nalpha = 0.7\n")
    assert load_config(path).slam.alpha == 0.7
    path.write_text('[slam]\nalpha = "auto"\n')
    assert load_config(path).slam.alpha == "auto"
    path.write_text("[slam]\nalpha = true\n")
    with pytest.raises(ConfigError, match="alpha"):
        load_config(path)


def test_measurement_noise_is_given_measured_or_the_fallback():
    from loss_slam_cli.slam.noise_model import FALLBACK_PIXEL_SIGMA, FALLBACK_RANGE_SIGMA, measurement_noise

    measured = {"bearing_sigma_rad": 0.015, "range_sigma_m": 0.05, "range_sigma_quadratic": 0.002}
    noise, source = measurement_noise("auto", "auto", 0.01, 250.0, measured)
    assert (noise.bearing_sigma, noise.range_sigma, noise.range_sigma_quadratic) == (0.015, 0.05, 0.002)
    assert source == "bearing measured, range measured"
    noise, _ = measurement_noise(5.0, 0.1, 0.01, 250.0, measured)
    assert (noise.bearing_sigma, noise.range_sigma, noise.range_sigma_quadratic) == (5.0 / 250.0, 0.1, 0.01)
    noise, source = measurement_noise("auto", "auto", 0.01, 250.0, None)
    assert noise.bearing_sigma == FALLBACK_PIXEL_SIGMA / 250.0 and noise.range_sigma == FALLBACK_RANGE_SIGMA
    assert "fallback" in source
    with pytest.raises(UsageError, match="pixel_sigma"):
        measurement_noise("wide", "auto", 0.01, 250.0, None)
