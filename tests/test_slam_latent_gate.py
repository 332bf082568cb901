"""alpha: given, or from the encoder's measured latent statistics in the detections header."""

import pytest

from loss_slam_cli.config import ConfigError, load_config
from loss_slam_cli.errors import UsageError
from loss_slam_cli.slam.latent_gate import FALLBACK_ALPHA, gate_alpha


def test_auto_alpha_follows_the_encoder_and_a_number_wins():
    header = {"encoder": {"name": "classic", "latent_similarity": {"alpha": 0.91, "false_match_rate": 0.05}}}
    assert gate_alpha("auto", header)[0] == 0.91 and "classic" in gate_alpha("auto", header)[1]
    assert gate_alpha(0.5, header) == (0.5, "given")
    assert gate_alpha("auto", {"source": "oracle"})[0] == FALLBACK_ALPHA
    assert gate_alpha("auto", None)[0] == FALLBACK_ALPHA
    with pytest.raises(UsageError, match="alpha"):
        gate_alpha("high", header)


def test_config_alpha_takes_a_number_or_auto(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[slam]\nalpha = 0.7\n")
    assert load_config(path).slam.alpha == 0.7
    path.write_text('[slam]\nalpha = "auto"\n')
    assert load_config(path).slam.alpha == "auto"
    path.write_text("[slam]\nalpha = true\n")
    with pytest.raises(ConfigError, match="alpha"):
        load_config(path)
