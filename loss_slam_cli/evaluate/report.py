"""The JSON report of an evaluation (numbers, alignment, options), written atomically.

Floats are written with full precision (json's repr), so a report reproduces the statistics exactly.
"""

from __future__ import annotations

import dataclasses
import json
from enum import Enum
from pathlib import Path
from typing import Any

from loss_slam_cli.atomic import write_text_atomic
from loss_slam_cli.evaluate.align import Alignment
from loss_slam_cli.evaluate.evaluation import EvalOptions, EvaluationResult, MetricResult

REPORT_FORMAT = "loss-slam-eval"
REPORT_VERSION = 1


def alignment_dict(alignment: Alignment) -> dict[str, Any]:
    return {
        "method": alignment.method,
        "poses_used": alignment.poses_used,
        "scale": alignment.scale,
        "rotation": alignment.rotation.tolist(),
        "translation": alignment.translation.tolist(),
        "transform": alignment.matrix.tolist(),
    }


def metric_dict(metric: MetricResult, options: EvalOptions) -> dict[str, Any]:
    out: dict[str, Any] = {
        "pose_relation": metric.pose_relation.value,
        "unit": metric.unit,
        "count": metric.statistics.count,
        "statistics": {k: v for k, v in metric.statistics.as_dict().items() if k != "count"},
    }
    if metric.metric == "RPE":
        out.update(
            delta=options.delta,
            delta_unit=options.delta_unit.value,
            all_pairs=options.all_pairs,
            pairs_from_reference=options.pairs_from_reference,
        )
    return out


def options_dict(options: EvalOptions) -> dict[str, Any]:
    return {
        f.name: (v.value if isinstance(v, Enum) else v)
        for f in dataclasses.fields(options)
        for v in [getattr(options, f.name)]
    }


def result_dict(
    estimate_name: str, estimate_poses: int, result: EvaluationResult, options: EvalOptions
) -> dict[str, Any]:
    out: dict[str, Any] = {
        "estimate": estimate_name,
        "estimate_poses": estimate_poses,
        "matched_poses": result.matched_poses,
        "alignment": alignment_dict(result.alignment),
    }
    for metric in (result.ape, result.rpe):
        if metric is not None:
            out[metric.metric.lower()] = metric_dict(metric, options)
    return out


def report_dict(
    reference_name: str,
    reference_poses: int,
    entries: list[tuple[str, int, EvaluationResult]],
    options: EvalOptions,
) -> dict[str, Any]:
    """The whole report: one entry (name, number of estimated poses, result) per estimate."""
    return {
        "format": REPORT_FORMAT,
        "version": REPORT_VERSION,
        "reference": reference_name,
        "reference_poses": reference_poses,
        "options": options_dict(options),
        "results": [result_dict(name, n, result, options) for name, n, result in entries],
    }


def write_report(path: str | Path, report: dict[str, Any]) -> None:
    write_text_atomic(path, json.dumps(report, indent=2) + "\n")
