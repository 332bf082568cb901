"""The TOML config's sections (config.py) as pydantic models: types from the dataclasses, bounds from here.

One model per section is built from the section's dataclass, with the bounds below, and checks both a
config file's values and the command-line flags put on top of them (a negative --seed, a string where a
number belongs, a 3-number --intrinsics).
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from pathlib import PurePath
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model

from loss_slam_cli.formats.validation import describe

GE0, GE1, GT0 = Field(ge=0), Field(ge=1), Field(gt=0)
UNIT = Field(ge=0, le=1)
GE_UNSET = Field(ge=-1)  # -1: the preset's value (segment/presets.py)

# section -> field -> bound; fields not named take any value of their type
BOUNDS: dict[str, dict[str, Any]] = {
    "dataset": {"sync_tolerance": GE0},
    "extract": {"load_size": GE0, "stride": GE0, "saliency_scale": GE0, "saliency_stride": GE0, "every": GE0,
                "keyframe_rate": GE0, "batch_size": GE1},
    "segment": {"k_max": GE1, "elbow_ratio": Field(gt=0, le=1), "train_every": GE1, "train_min": GE0, "niter": GE1,
                "nredo": GE0, "seed": GE0, "threads": GE0, "saliency_threshold": UNIT, "erosion_kernel": GE0,
                "grabcut_iterations": GE_UNSET, "grabcut_roi_margin": GE_UNSET, "min_area": GE0, "num_classes": GE0,
                "min_score": GE0, "max_time_diff": GE0},
    "slam": {"seed": GE0, "alpha": Field(ge=-1, le=1), "beta": Field(gt=0, lt=1), "search_radius": GT0,
             "pixel_sigma": GT0, "focal_length": GE0, "range_sigma": GT0, "range_sigma_quadratic": GE0,
             "odometry_sigma_translation": GT0, "odometry_sigma_rotation": GT0, "noisy_gt_base_std": GE0,
             "odometry_max_gap": GT0, "prior_sigma": GT0, "relinearize_threshold": GE0, "relinearize_skip": GE1,
             "grid_refresh_every": GE1, "realtime_rate": GT0, "realtime_queue": Field(ge=1, le=2)},
    "eval": {"t_max_diff": GE0, "delta": GT0, "delta_tol": GE0},
    "train": {"embed_dim": GE1, "depth": GE1, "num_heads": GE1, "patch_size": GE1, "mlp_ratio": GT0,
              "out_dim": GE1, "head_hidden_dim": GE1, "head_bottleneck_dim": GE1, "global_size": GE1,
              "local_size": GE1, "n_local": GE0, "batch_size": GE1, "steps": GE1, "warmup_steps": GE0,
              "lr": GT0, "min_lr": GE0, "weight_decay": GE0, "weight_decay_end": GE0, "teacher_momentum": UNIT,
              "teacher_temp": GT0, "warmup_teacher_temp": GT0, "warmup_teacher_temp_steps": GE0,
              "student_temp": GT0, "center_momentum": UNIT, "clip_grad": GE0, "freeze_last_layer_steps": GE0,
              "koleo_weight": GE0, "image_side": GE1, "max_frames_per_source": GE1, "seed": GE0,
              "checkpoint_every": GE1},
    "sim": {"seed": GE0, "frames": GE1, "loops": GE1, "width": Field(ge=8), "height": Field(ge=8),
            "objects": GE0, "odom_noise": GE0, "camera_height": GT0, "image_noise": GE0, "max_range": GT0},
}
# strings with a fixed set of values that no other check looks at for every encoder
CHOICES: dict[str, dict[str, tuple[str, ...]]] = {
    "extract": {"dtype": ("auto", "float32", "bfloat16"), "facet": ("key", "query", "value", "token")},
}
# lists of a fixed length (or empty: "from the source")
LENGTHS: dict[str, dict[str, tuple[int, ...]]] = {
    "dataset": {"intrinsics": (0, 4)},
    "train": {"global_scale": (2,), "local_scale": (2,)},
}


def _plain(value: Any) -> Any:
    """What a TOML file could hold: tuples as lists, paths as strings."""
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return str(value) if isinstance(value, PurePath) else value


class SectionError(ValueError):
    """A section's values do not fit its model; the message names the key and the problem."""


@functools.cache
def section_model(name: str, section_type: type) -> type[BaseModel]:
    """A strict pydantic model of the dataclass `section_type`, bounded as BOUNDS[name] says."""
    hints = typing.get_type_hints(section_type)
    bounds = BOUNDS.get(name, {})
    definitions: dict[str, Any] = {}
    for f in dataclasses.fields(section_type):
        kind = hints[f.name]
        if f.name in bounds and kind == (float | str):  # a number within bounds, or "auto" (from the encoder)
            kind = Annotated[float, bounds[f.name]] | Literal["auto"]
        elif f.name in bounds:
            kind = Annotated[kind, bounds[f.name]]
        if f.name in CHOICES.get(name, {}):
            kind = Literal[CHOICES[name][f.name]]  # type: ignore[valid-type]
        definitions[f.name] = (kind, ...)
    return create_model(f"{section_type.__name__}Model", __config__=ConfigDict(strict=True, extra="forbid"),
                        **definitions)


def _check_together(name: str, values: dict[str, Any]) -> None:
    """Rules over two keys of a section."""
    if name == "train" and values["embed_dim"] % values["num_heads"]:
        raise SectionError(f"num_heads: {values['num_heads']} heads do not divide embed_dim {values['embed_dim']}")


def check_section(name: str, section: Any) -> Any:
    """`section` (a config dataclass) with its values checked and numbers normalised (1 -> 1.0 for floats)."""
    model = section_model(name, type(section))
    values = {f.name: getattr(section, f.name) for f in dataclasses.fields(section)}
    try:
        checked = model.model_validate({k: _plain(v) for k, v in values.items()})
    except ValidationError as exc:
        raise SectionError(describe(exc)) from None
    for key, allowed in LENGTHS.get(name, {}).items():
        if len(values[key]) not in allowed:
            sizes = " or ".join(str(n) for n in allowed)
            raise SectionError(f"{key}: needs {sizes} values, not {len(values[key])}")
    _check_together(name, values)
    floats = {k: getattr(checked, k) for k, v in values.items()
              if isinstance(getattr(checked, k), float) and not isinstance(v, float)}
    return dataclasses.replace(section, **floats) if floats else section
