"""The latent gate's threshold alpha: given, or from the encoder's measured latent statistics.

Each offline encoder states, in its description (recorded in the feature store's manifest and copied into
the detections header as `encoder`), how cosine similarity between detection latents is distributed
(`latent_similarity`, measured by bench/latent_gate.py on held-out sim worlds through the whole front end):
between re-observations of one object, and between objects that look different. Its `alpha` is the
cosine that different-looking objects exceed at the stated false-match rate.

[slam] alpha = "auto" (the default) takes that `alpha`; detections without it (the oracle's, an external
detector's, a feature store written before the statistics existed) get FALLBACK_ALPHA, the value chosen
for the oracle's latents. A number (config or --alpha) always wins.
"""

from __future__ import annotations

from typing import Any

from loss_slam_cli.errors import UsageError

AUTO = "auto"
FALLBACK_ALPHA = 0.8


def gate_alpha(setting: float | str, header: dict[str, Any] | None) -> tuple[float, str]:
    """(alpha, where it came from) for a [slam] alpha setting and a detections header (None: not known yet)."""
    if isinstance(setting, str):
        if setting != AUTO:
            raise UsageError(f"--alpha ([slam] alpha) must be a number or \"{AUTO}\", got {setting!r}")
        stats = ((header or {}).get("encoder") or {}).get("latent_similarity") or {}
        if "alpha" in stats:
            name = (header or {}).get("encoder", {}).get("name", "the encoder")
            return float(stats["alpha"]), f"auto: {name}'s latent statistics (false-match rate {stats.get('false_match_rate')})"
        return FALLBACK_ALPHA, f"auto: no latent statistics in the detections header, fallback {FALLBACK_ALPHA}"
    return float(setting), "given"
