"""Evaluation figures: the aligned trajectory coloured by its APE over the ground truth (top view), and
the error over time. Built on a bare matplotlib Figure rendered by Agg (no pyplot, no display)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from loss_slam_cli.atomic import write_bytes_atomic
from loss_slam_cli.evaluate.evaluation import EvaluationResult, MetricResult
from loss_slam_cli.trajectory import Trajectory

_AXIS_NAMES = "xyz"


def top_view_axes(reference: Trajectory) -> tuple[int, int]:
    """The two position axes to draw: the reference's vertical axis (least extent) is dropped."""
    extent = np.ptp(reference.positions, axis=0) if len(reference) else np.ones(3)
    dropped = int(np.argmin(extent))
    kept = [a for a in range(3) if a != dropped]
    return kept[0], kept[1]


def _metric_label(metric: MetricResult) -> str:
    unit = f" [{metric.unit}]" if metric.unit else ""
    return f"{metric.metric} {metric.pose_relation.value.replace('_', ' ')}{unit}"


def short_labels(names: list[str]) -> list[str]:
    """The shortest trailing parts of the paths that still tell them apart (`em/trajectory.tum`)."""
    parts = [Path(n).parts or (n,) for n in names]
    for depth in range(1, max(len(p) for p in parts) + 1):
        labels = ["/".join(p[-depth:]) for p in parts]
        if len(set(labels)) == len(labels):
            return labels
    return list(names)


def _draw_top_view(
    ax, reference: Trajectory, result: EvaluationResult, axes: tuple[int, int], fig: Figure, clim: tuple[float, float]
) -> None:
    a, b = axes
    ax.plot(reference.positions[:, a], reference.positions[:, b], "--", color="0.45", lw=1.0, label="ground truth")
    xy = result.aligned_estimate.positions[:, [a, b]]
    if result.ape is not None and len(xy) > 1:
        segments = np.stack([xy[:-1], xy[1:]], axis=1)
        colours = LineCollection(segments, cmap="jet", linewidths=2.0)
        colours.set_array((result.ape.errors[:-1] + result.ape.errors[1:]) / 2)
        colours.set_clim(*clim)
        ax.add_collection(colours)
        fig.colorbar(colours, ax=ax, label=_metric_label(result.ape))
    else:
        ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=1.5, label="estimate")
    ax.plot(*xy[0], "o", color="k", ms=4, label="start")
    ax.set_xlabel(f"{_AXIS_NAMES[a]} [m]")
    ax.set_ylabel(f"{_AXIS_NAMES[b]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.legend(loc="best", fontsize=7)


def _draw_over_time(
    ax, metric: MetricResult, reference_stamps: np.ndarray, t0: float, top: float, t_range: tuple[float, float]
) -> None:
    # on the reference's clock (the estimate's may be offset); an RPE value sits at the later pose of its pair
    stamps = reference_stamps if metric.pairs is None else reference_stamps[metric.pairs[:, 1]]
    ax.plot(stamps - t0, metric.errors, color="tab:gray", lw=1.0)
    stats = metric.statistics
    for name, value, style in (("rmse", stats.rmse, "-"), ("median", stats.median, ":"), ("mean", stats.mean, "--")):
        ax.axhline(
            value, color="tab:red" if name == "rmse" else "tab:blue", ls=style, lw=1.0, label=f"{name} {value:.4g}"
        )
    ax.set_xlabel("time since the ground truth's first pose [s]")
    ax.set_ylabel(_metric_label(metric))
    ax.set_ylim(0, top)
    ax.set_xlim(*t_range)
    ax.legend(loc="upper right", fontsize=7)


def _shared_top(results: list[EvaluationResult], which: str) -> float:
    """One y-range for a metric across every estimate, so the rows compare by eye."""
    peaks = [float(np.max(getattr(r, which).errors)) for r in results if getattr(r, which) is not None]
    return 1.05 * max(peaks) if peaks and max(peaks) > 0 else 1.0


def evaluation_figure(reference: Trajectory, results: list[tuple[str, EvaluationResult]]) -> Figure:
    """One row per (name, result): top view coloured by APE beside the reference, then APE / RPE over time.

    Every row shares the APE colour scale, each metric's y-range and the time axis; titles are short labels."""
    if not results:
        raise ValueError("nothing to plot")
    axes = top_view_axes(reference)
    apes = [r.ape for _, r in results if r.ape is not None]
    clim = (min(m.statistics.min for m in apes), max(m.statistics.max for m in apes)) if apes else (0.0, 1.0)
    tops = {which: _shared_top([r for _, r in results], which) for which in ("ape", "rpe")}
    t_range = (0.0, max(float(reference.timestamps[-1] - reference.timestamps[0]), 1e-9))
    labels = short_labels([name for name, _ in results])
    columns = 1 + int(any(r.ape is not None for _, r in results)) + int(any(r.rpe is not None for _, r in results))
    fig = Figure(figsize=(5.2 * columns, 4.4 * len(results)), layout="constrained")
    grid = fig.subplots(len(results), columns, squeeze=False)
    for row, (label, (_, result)) in enumerate(zip(labels, results)):
        _draw_top_view(grid[row, 0], reference, result, axes, fig, clim)
        grid[row, 0].set_title(
            f"{label}\n{len(result.association)} matched poses, alignment: {result.alignment.method}", fontsize=9
        )
        t0 = reference.timestamps[0]  # one time axis for every estimate
        metrics = [m for m in (result.ape, result.rpe) if m is not None]
        for col, metric in enumerate(metrics, start=1):
            top = tops[metric.metric.lower()]
            _draw_over_time(grid[row, col], metric, result.association.reference.timestamps, t0, top, t_range)
        for col in range(1 + len(metrics), columns):
            grid[row, col].set_axis_off()
    return fig


PLOT_FORMATS = ("png", "pdf", "svg")


def plot_format(path: str | Path) -> str | None:
    """The image format a plot path asks for by its suffix, or None when it is not one of PLOT_FORMATS."""
    suffix = Path(path).suffix.lower().lstrip(".")
    return suffix if suffix in PLOT_FORMATS else None


def figure_bytes(fig: Figure, dpi: int = 110, fmt: str = "png") -> bytes:
    FigureCanvasAgg(fig)
    buffer = io.BytesIO()
    fig.savefig(buffer, format=fmt, dpi=dpi)
    return buffer.getvalue()


def write_plot(path: str | Path, reference: Trajectory, results: list[tuple[str, EvaluationResult]]) -> None:
    """Render `evaluation_figure` to a PDF or SVG file by its suffix, else a PNG, atomically."""
    fmt = plot_format(path) or "png"
    write_bytes_atomic(path, figure_bytes(evaluation_figure(reference, results), fmt=fmt))
