"""Tables of evaluation results: rich tables (one column per estimate, one table per metric) and TSV."""

from __future__ import annotations

from rich.table import Table

from loss_slam_cli.evaluate.evaluation import EvalOptions, EvaluationResult, MetricResult
from loss_slam_cli.evaluate.statistics import STATISTIC_NAMES


def _title(metric: MetricResult, options: EvalOptions) -> str:
    unit = f" ({metric.unit})" if metric.unit else ""
    title = f"{metric.metric} w.r.t. {metric.pose_relation.value.replace('_', ' ')}{unit}"
    if metric.metric == "RPE":
        pairs = "all pairs" if options.all_pairs else "consecutive pairs"
        title += f", delta = {options.delta:g} ({options.delta_unit.name.lower()}), {pairs}"
    return title


def _alignment_cell(result: EvaluationResult) -> str:
    a = result.alignment
    if a.method == "none":
        return "none"
    text = {"se3": "SE(3)", "sim3": "Sim(3)", "scale": "scale", "origin": "origin", "scale+origin": "scale+origin"}[
        a.method
    ]
    if a.method in ("sim3", "scale", "scale+origin"):
        text += f" s={a.scale:.6f}"
    if a.method in ("se3", "sim3", "scale") and a.poses_used != result.matched_poses:
        text += f" (fit on {a.poses_used})"
    return text


def metric_table(rows: list[tuple[str, int, EvaluationResult]], which: str, options: EvalOptions) -> Table | None:
    """Table of `which` ("ape" | "rpe"): one column per (estimate name, its pose count, result)."""
    present = [(name, n, r, getattr(r, which)) for name, n, r in rows if getattr(r, which) is not None]
    if not present:
        return None
    title = _title(present[0][3], options)
    table = Table(title=title, title_justify="left", min_width=len(title))
    table.add_column("", style="bold")
    for name, *_ in present:
        table.add_column(name, justify="right", overflow="fold")
    table.add_row("matched poses", *(f"{r.matched_poses} of {n}" for _, n, r, _ in present))
    table.add_row("alignment", *(_alignment_cell(r) for _, _, r, _ in present))
    if which == "rpe":
        table.add_row("pairs", *(str(m.statistics.count) for *_, m in present))
    for stat in STATISTIC_NAMES:
        table.add_row(stat, *(f"{getattr(m.statistics, stat):.6f}" for *_, m in present))
    return table


TSV_COLUMNS = (
    "estimate",
    "metric",
    "pose_relation",
    "unit",
    "matched_poses",
    "estimate_poses",
    "alignment",
    "scale",
    "count",
    *STATISTIC_NAMES,
)


def metric_tsv(rows: list[tuple[str, int, EvaluationResult]]) -> str:
    """Tab-separated text for scripts: a header, then one line per estimate and metric, floats in full (repr)."""
    lines = ["\t".join(TSV_COLUMNS)]
    for name, n, result in rows:
        for metric in (result.ape, result.rpe):
            if metric is None:
                continue
            stats = metric.statistics
            cells = [
                name.replace("\t", " "),
                metric.metric,
                metric.pose_relation.value,
                metric.unit,
                str(result.matched_poses),
                str(n),
                result.alignment.method,
                repr(result.alignment.scale),
                str(stats.count),
                *(repr(getattr(stats, s)) for s in STATISTIC_NAMES),
            ]
            lines.append("\t".join(cells))
    return "\n".join(lines) + "\n"
