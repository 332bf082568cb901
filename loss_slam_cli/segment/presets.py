"""Named parameter sets for `segment` (`paper`, `fast`) and the checks of a [segment] configuration.

A preset fills the [segment] fields left unset (PRESET_FIELDS: 0 or -1, the defaults), so an explicit
setting (config file or flag) always wins, a value equal to the paper's included: `--preset fast --nredo 10`
is `fast` with 10 restarts. Why `fast` exists and what it costs in accuracy: docs/segment.md and
bench/results/segment.json.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from loss_slam_cli.config import SegmentConfig
from loss_slam_cli.errors import UsageError
from loss_slam_cli.segment.cluster import ELBOW_PICKS
from loss_slam_cli.segment.mask_split import MaskSplitRules

# The fields a preset fills, with the value that means "unset: take the preset's".
PRESET_FIELDS: dict[str, int] = {"nredo": 0, "threads": 0, "grabcut_iterations": -1, "grabcut_roi_margin": -1}

# every preset gives every PRESET_FIELDS value
PRESETS: dict[str, dict[str, Any]] = {
    # exactly the authors' code: one whole-image GrabCut per salient cluster
    "authors": {"grabcut_roi_margin": 0, "grabcut_iterations": 5, "nredo": 10, "threads": 1},
    # threads: k-means restarts and GrabCut candidates on 2 threads, the same results as on one;
    # grabcut_iterations 3: the same recall and precision as 5 on the tuning worlds (docs/segment.md); 2, with
    # 6,144 px and the border candidates at 1,024 px, held on session 7's check worlds but lost detection recall
    # and added duplicates on its unseen report worlds: not taken (docs/segment.md, "GrabCut, session 7")
    "paper": {"grabcut_roi_margin": 24, "grabcut_iterations": 3, "nredo": 10, "threads": 2},
    # fast: 4 restarts (3 before): more recall on the dev worlds, and on 2 threads the wall time of 3 (two
    # rounds); docs/segment.md, "Speed, session 5"
    "fast": {"grabcut_roi_margin": 24, "grabcut_iterations": 3, "nredo": 4, "threads": 2},
}


@dataclass(frozen=True)
class RegionRules:
    """How a preset refines candidates (not [segment] options; measured in bench/results/segment.json).

    grabcut_max_pixels: GrabCut's working size, pixels of one candidate's region (0 = load size);
    grow_into_salient: the other salient clusters are never background seeds, so an object that k-means
    split over several clusters (one per colour of its texture) can be recovered whole from any of them;
    duplicate_iou: an instance overlapping a larger one by this IoU is the same object and dropped (0 = off);
    mask_split: a mask grown over several objects and the room between them is cut into its objects
    (segment/mask_split.py; None = off); border_max_pixels: with drop_border, GrabCut's working size for a
    candidate whose foreground seeds touch the image border (its component is dropped there; 0 = as the others).
    """

    grabcut_max_pixels: int = 0
    grow_into_salient: bool = False
    duplicate_iou: float = 0.0
    mask_split: MaskSplitRules | None = None
    border_max_pixels: int = 0


# GrabCut's working size: fast at 2,048 px (4,096 before session 6): ~0.55x the CPU outside k-means, the same recall
# on the dev worlds; 1,024 px coarsened masks (docs/segment.md, session 6). paper at 6,144 px, 2 iterations and
# the candidates whose seeds touch the border at 1,024 px (border_max_pixels): ~0.6x the CPU outside k-means, held
# on session 7's check worlds, lost detection recall (0.722 -> 0.696) and added duplicates (0.17 -> 0.22 per object)
# on its unseen report worlds 4901-4907; fast's border candidates at 256 px lost precision on paper's grid: neither
# taken, no preset sets border_max_pixels (docs/segment.md, "GrabCut, session 7")
REGION_RULES: dict[str, RegionRules] = {
    "authors": RegionRules(),
    "paper": RegionRules(grabcut_max_pixels=8192, grow_into_salient=True, duplicate_iou=0.5,
                         mask_split=MaskSplitRules()),
    "fast": RegionRules(grabcut_max_pixels=2048, grow_into_salient=True, duplicate_iou=0.5,
                        mask_split=MaskSplitRules()),
}


def apply_preset(cfg: SegmentConfig) -> SegmentConfig:
    """The configuration with its preset's values in the fields left unset, checked (a resolved configuration
    comes back as it is)."""
    if cfg.preset not in PRESETS:
        raise UsageError(f"unknown segment preset '{cfg.preset}' (known: {', '.join(PRESETS)})")
    chosen = PRESETS[cfg.preset]
    cfg = dataclasses.replace(cfg, **{k: chosen[k] for k, unset in PRESET_FIELDS.items() if getattr(cfg, k) == unset})
    check(cfg)
    return cfg


def unset_paper_values(values: dict[str, Any]) -> dict[str, Any]:
    """A [segment] record written before PRESET_FIELDS existed (run.json version 1), read as it was then: its
    preset replaced a field that held the paper value, so such a field is unset."""
    before = {"nredo": 10, "threads": 1, "grabcut_iterations": 5, "grabcut_roi_margin": 0}
    return {k: PRESET_FIELDS[k] if k in before and v == before[k] else v for k, v in values.items()}


def region_rules(preset: str) -> RegionRules:
    """The preset's candidate-refinement rules (an unknown preset: the authors')."""
    return REGION_RULES.get(preset, RegionRules())


def check(cfg: SegmentConfig) -> None:
    """UsageError naming the first option out of its range."""
    if cfg.elbow_pick not in ELBOW_PICKS:
        raise UsageError(f"--elbow-pick {cfg.elbow_pick}: must be one of {', '.join(ELBOW_PICKS)}")
    at_least = {"k_max": 1, "train_every": 1, "niter": 1, "nredo": 1, "threads": 1, "erosion_kernel": 1,
                "grabcut_iterations": 0, "grabcut_roi_margin": 0, "min_area": 0, "num_classes": 0,
                "train_min": 0}
    for name, low in at_least.items():
        if getattr(cfg, name) < low:
            raise UsageError(f"--{name.replace('_', '-')} {getattr(cfg, name)}: must be >= {low}")
    if not 0.0 < cfg.elbow_ratio <= 1.0:
        raise UsageError(f"--elbow-ratio {cfg.elbow_ratio}: must be in (0, 1]")
    if cfg.max_time_diff < 0:
        raise UsageError(f"--max-time-diff {cfg.max_time_diff}: must be >= 0")
