"""`loss-slam info PATH`: what a dataset holds, checked before a long run."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from loss_slam_cli.commands.dataset_options import dataset_options
from loss_slam_cli.config import DatasetConfig


def _stamp(t: float | None) -> str:
    if t is None:
        return "-"
    if t < 1e8:  # not an epoch time (simulated or relative stamps)
        return f"{t:.6f}"
    from datetime import datetime, timezone

    return f"{t:.6f} ({datetime.fromtimestamp(t, tz=timezone.utc):%Y-%m-%d %H:%M:%S} UTC)"


def _poses(entry: dict[str, Any] | None) -> str:
    if entry is None:
        return "no"
    return f"yes: {entry['poses']} poses from {entry.get('choice') or entry['source']}"


def render(summary: dict[str, Any]) -> None:
    """The rich tables of `info`."""
    from rich.console import Console
    from rich.table import Table

    overview = Table(title=f"{summary['name']}", show_header=False, title_justify="left")
    overview.add_column(style="bold")
    overview.add_column()
    k = summary["intrinsics"]
    res = summary["resolution"]
    rate = summary["rate_hz"]
    sync = summary.get("sync") or {}
    rows = [
        ("reader", f"{summary['format']} ({summary['reader']})"),
        ("path", summary["path"]),
        ("frames", str(summary["frames"])),
        ("start", _stamp(summary["start"])),
        ("end", _stamp(summary["end"])),
        ("duration", f"{summary['duration_s']:.3f} s"),
        ("rate", f"{rate:.2f} Hz" if rate else "-"),
        ("resolution", f"{res['width']} x {res['height']}"),
        ("intrinsics", f"fx {k['fx']:g}  fy {k['fy']:g}  cx {k['cx']:g}  cy {k['cy']:g}  ({summary['intrinsics_source']})"),
        ("ground truth", _poses(summary["groundtruth"])),
        ("odometry", _poses(summary["odometry"])),
    ]
    if sync:
        rows.append(
            ("sync", f"{sync['rgb']} RGB, {sync['depth']} depth -> {sync['pairs']} pairs within {sync['tolerance_s']:g} s")
        )
    if "odometry_source" in summary:
        rows.append(("slam odometry", summary["odometry_source"]))
    if summary.get("camera_frame"):
        rows.append(("camera frame", summary["camera_frame"]))
    if summary.get("depth_registration"):
        rows.append(("depth", summary["depth_registration"]))
    for key, value in rows:
        overview.add_row(key, value)
    import sys

    console = Console(width=None if sys.stdout.isatty() else 120)  # piped output: no wrapping at 80 columns
    console.print(overview)
    if summary["streams"]:
        title = "Files" if summary["format"] == "tum" else "Topics"
        streams = Table(title=title, title_justify="left")
        streams.add_column("name", overflow="fold")
        streams.add_column("type", overflow="fold")
        streams.add_column("count", justify="right")
        streams.add_column("used as")
        for s in summary["streams"]:
            streams.add_row(s["name"], s["type"], "?" if s["count"] is None else str(s["count"]), s["role"])
        console.print(streams)
    if summary.get("tf"):
        console.print(_tf_table(summary))


def _tf_summary(seq: Any) -> dict[str, Any] | None:
    if not seq.tf:
        return None
    return {"frames": seq.tf.frames, "edges": seq.tf.edges()}


def _odometry_source(seq: Any, dataset: DatasetConfig, slam: Any) -> str:
    """The odometry `slam` would use, or why it cannot ("error: ...")."""
    from loss_slam_cli.config import SlamConfig
    from loss_slam_cli.errors import LossSlamError
    from loss_slam_cli.odometry import choose_odometry

    try:
        choice = choose_odometry(seq, dataset, slam or SlamConfig())
    except LossSlamError as exc:
        return f"error: {exc}"
    return choice.label + (f" ({choice.why})" if choice.why else "")


def _tf_table(summary: dict[str, Any]) -> Any:
    from rich.table import Table

    table = Table(title="TF tree", title_justify="left")
    for column in ("parent", "child", "kind", "samples"):
        table.add_column(column)
    for e in summary["tf"]["edges"]:
        kind = "static" if e["static"] else (f"{e['rate_hz']:.1f} Hz" if e["rate_hz"] else "dynamic")
        table.add_row(e["parent"], e["child"], kind, str(e["samples"]))
    return table


def register(app: typer.Typer) -> None:
    @app.command("info")
    @dataset_options
    def info(
        ctx: typer.Context,
        path: Path = typer.Argument(..., help="TUM RGB-D folder, ROS1 .bag, ROS2 bag folder or .mcap file."),
        json_output: bool = typer.Option(False, "--json", help="Print the summary as JSON instead of tables."),
        dataset: DatasetConfig = None,  # type: ignore[assignment]
    ) -> None:
        """Show what a dataset holds: reader, frames, time span and rate, resolution, intrinsics, topics,
        the TF tree, ground truth (and how it is the camera's pose) and the odometry slam would use.

        Examples:

          loss-slam info sample_data/sim_room

          loss-slam info recording.bag --rgb-topic /camera/color/image_raw --json
        """
        import json

        from loss_slam_cli.datasets import open_sequence

        with open_sequence(path, dataset) as seq:
            summary = seq.describe()
            summary["tf"] = _tf_summary(seq)
            summary["camera_frame"] = seq.camera_frame
            summary["depth_registration"] = getattr(seq, "depth_registration", "")
            summary["odometry_source"] = _odometry_source(seq, dataset, ctx.obj.slam if ctx.obj else None)
        if json_output:
            typer.echo(json.dumps(summary, indent=2))
        else:
            render(summary)
