"""What the back end's gates should know about an encoder's latents and points, measured through the whole
front end on held-out sim worlds by bench/latent_gate.py (bench/results/latent_gate.json, docs/slam.md).

They are the `gate_statistics` of the encoder's manifest in the package, models/NAME.json, which
`python bench/latent_gate.py [--preset P] --write-manifest` writes: classic's (an encoder without weights: its
manifest holds only these) and a shipped model's (tiny_dino.json, beside its weights). A manifest holds one block
per extract setting they were measured with (`measured_with`: the `paper` and `fast` presets' load size and
stride; one block, not a list, in manifests written before `fast` had its own). They are looked up from the
encoder description a detections header carries, and a block applies only to the settings and, for a model, the
weights (sha256) it was measured with, so they are not part of the feature store's description (changing them
does not invalidate stored features).
"""

from __future__ import annotations

import json
from functools import lru_cache
from typing import Any

WITHOUT_WEIGHTS = ("classic",)
WITH_WEIGHTS = ("tiny_dino",)


@lru_cache(maxsize=None)
def manifest_statistics(name: str) -> tuple[dict[str, Any], ...]:
    """models/NAME.json's gate_statistics blocks, each with the manifest's weights_sha256 (none where the package
    has no manifest or it holds none)."""
    from loss_slam_cli.models import shipped_weights

    path = shipped_weights(name).with_suffix(".json")
    if not path.is_file():
        return ()
    return statistics_blocks(json.loads(path.read_text(encoding="utf-8")))


def stored_blocks(manifest: dict[str, Any]) -> list[dict[str, Any]]:
    """A manifest's gate_statistics as the list of blocks it stores (a list, or one block as written before `fast`
    had its own)."""
    blocks = manifest.get("gate_statistics") or []
    return [blocks] if isinstance(blocks, dict) else list(blocks)


def statistics_blocks(manifest: dict[str, Any]) -> tuple[dict[str, Any], ...]:
    """A manifest's gate_statistics blocks, each with the manifest's weights_sha256."""
    return tuple({**block, "weights_sha256": manifest.get("weights_sha256")} for block in stored_blocks(manifest))


def gate_statistics(description: dict[str, Any] | None) -> dict[str, Any] | None:
    """The measured statistics of the encoder a detections header describes, or None where none apply."""
    description = description or {}
    name = description.get("name")
    if name not in WITHOUT_WEIGHTS + WITH_WEIGHTS:
        return None
    for stats in manifest_statistics(name):
        if name in WITH_WEIGHTS and description.get("weights_sha256") != stats["weights_sha256"]:
            continue
        if all(description.get(k) == v for k, v in stats.get("measured_with", {}).items()):
            return stats
    return None
