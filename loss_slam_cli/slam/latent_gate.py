"""The latent gate's threshold alpha: given, or from the encoder's measured latent statistics.

Each offline encoder states how cosine similarity between detection latents is distributed (measured by
bench/latent_gate.py on held-out sim worlds through the whole front end; encoder/gate_statistics.py finds
them from the detections header's encoder description): between a detection and the mean of its own
object's other detections (re-observations), and between it and other-looking objects within the search
radius. Its `alpha` follows the rule stated with it (the lower of: the cosine that the stated share of
other-looking neighbours exceed, the false-match rate; the cosine that keeps the stated share of
re-observations).

[slam] alpha = "auto" (the default) takes that `alpha`; detections without statistics (the oracle's, an
external detector's, an encoder or settings never measured) get FALLBACK_ALPHA, the value chosen for the
oracle's latents. A number (config or --alpha) always wins.
"""

from __future__ import annotations

from typing import Any

from loss_slam_cli.errors import UsageError

AUTO = "auto"
OFF = "off"
FALLBACK_ALPHA = 0.8
UNAMBIGUOUS_QUANTILE = "q10"  # of other-looking neighbours' cosines: alpha_unambiguous "auto"


def gate_alpha(setting: float | str, statistics: dict[str, Any] | None) -> tuple[float, str]:
    """(alpha, where it came from) for a [slam] alpha setting and the encoder's statistics (None: none known)."""
    if isinstance(setting, str):
        if setting != AUTO:
            raise UsageError(f"--alpha ([slam] alpha) must be a number or \"{AUTO}\", got {setting!r}")
        latent = (statistics or {}).get("latent") or {}
        if "alpha" in latent:
            measured_with = ", ".join(f"{k} {v}" for k, v in statistics.get("measured_with", {}).items())
            at = f" at {measured_with}" if measured_with else ""
            return float(latent["alpha"]), (f"auto: {statistics.get('encoder', 'the encoder')}'s measured latents{at} "
                                            f"({latent.get('rule', '')})")
        return FALLBACK_ALPHA, f"auto: no measured latent statistics for these detections, fallback {FALLBACK_ALPHA}"
    return float(setting), "given"


def gate_alpha_unambiguous(setting: float | str, statistics: dict[str, Any] | None) -> tuple[float | None, str]:
    """(the cosine under which a lone geometric match is still vetoed, None = alpha always vetoes; where it came from).

    "auto": the cosine that 90 % of the encoder's measured other-looking neighbours exceed (under it the latent
    says "another object" as surely as the measurement can); without measured statistics (the oracle's latents,
    which separate objects by themselves) alpha keeps its veto."""
    if isinstance(setting, str):
        if setting == OFF:
            return None, "off"
        if setting != AUTO:
            raise UsageError(f"[slam] alpha_unambiguous must be a number, \"{AUTO}\" or \"{OFF}\", got {setting!r}")
        other = ((statistics or {}).get("latent") or {}).get("other_looking_neighbour_cosine") or {}
        if UNAMBIGUOUS_QUANTILE in other:
            return float(other[UNAMBIGUOUS_QUANTILE]), (f"auto: {statistics.get('encoder', 'the encoder')}'s other-looking "
                                                       f"neighbours' {UNAMBIGUOUS_QUANTILE}")
        return None, "auto: no measured latent statistics for these detections, off"
    if not -1.0 <= float(setting) < 1.0:
        raise UsageError(f"[slam] alpha_unambiguous must be in [-1, 1), got {setting}")
    return float(setting), "given"
