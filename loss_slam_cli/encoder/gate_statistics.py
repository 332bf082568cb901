"""What the back end's gates should know about an encoder's latents and points, measured through the whole
front end on held-out sim worlds by bench/latent_gate.py (bench/results/latent_gate.json, docs/slam.md).

They are the `gate_statistics` of the encoder's manifest in the package, models/NAME.json, which
`python bench/latent_gate.py --write-manifest` writes: classic's (an encoder without weights: its manifest
holds only these) and a shipped model's (tiny_dino.json, beside its weights). They are looked up from the
encoder description a detections header carries, and apply only to the settings (`measured_with`) and, for a
model, the weights (sha256) they were measured with, so they are not part of the feature store's description
(changing them does not invalidate stored features).
"""

from __future__ import annotations

import json
from functools import lru_cache
from typing import Any

WITHOUT_WEIGHTS = ("classic",)
WITH_WEIGHTS = ("tiny_dino",)


@lru_cache(maxsize=None)
def manifest_statistics(name: str) -> dict[str, Any] | None:
    """models/NAME.json's gate_statistics (None where the package has none)."""
    from loss_slam_cli.models import shipped_weights

    path = shipped_weights(name).with_suffix(".json")
    if not path.is_file():
        return None
    manifest = json.loads(path.read_text(encoding="utf-8"))
    stats = manifest.get("gate_statistics")
    return {**stats, "weights_sha256": manifest.get("weights_sha256")} if stats else None


def gate_statistics(description: dict[str, Any] | None) -> dict[str, Any] | None:
    """The measured statistics of the encoder a detections header describes, or None where none apply."""
    description = description or {}
    name = description.get("name")
    if name not in WITHOUT_WEIGHTS + WITH_WEIGHTS:
        return None
    stats = manifest_statistics(name)
    if stats is None or (name in WITH_WEIGHTS and description.get("weights_sha256") != stats["weights_sha256"]):
        return None
    measured = stats.get("measured_with", {})
    return stats if all(description.get(k) == v for k, v in measured.items()) else None
