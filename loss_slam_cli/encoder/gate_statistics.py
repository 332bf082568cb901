"""What the back end's gates should know about an encoder's latents and points, measured through the whole
front end on held-out sim worlds by bench/latent_gate.py (bench/results/latent_gate.json, docs/slam.md).

classic: CLASSIC_GATE_STATISTICS (encoder/classic.py); tiny_dino: the `gate_statistics` of its shipped
manifest (models/tiny_dino.json). They are looked up from the encoder description a detections header
carries, and apply only to the settings (classic) or the weights (tiny_dino) they were measured with, so
they are not part of the feature store's description (changing them does not invalidate stored features).
"""

from __future__ import annotations

import json
from typing import Any


def gate_statistics(description: dict[str, Any] | None) -> dict[str, Any] | None:
    """The measured statistics of the encoder a detections header describes, or None where none apply."""
    description = description or {}
    name = description.get("name")
    if name == "classic":
        from loss_slam_cli.encoder.classic import CLASSIC_GATE_STATISTICS

        measured = CLASSIC_GATE_STATISTICS.get("measured_with", {})
        return CLASSIC_GATE_STATISTICS if all(description.get(k) == v for k, v in measured.items()) else None
    if name == "tiny_dino":
        from loss_slam_cli.models import shipped_weights

        manifest = json.loads(shipped_weights("tiny_dino").with_suffix(".json").read_text(encoding="utf-8"))
        stats = manifest.get("gate_statistics")
        if stats and description.get("weights_sha256") == manifest.get("weights_sha256"):
            measured = stats.get("measured_with", {})
            return stats if all(description.get(k) == v for k, v in measured.items()) else None
    return None
