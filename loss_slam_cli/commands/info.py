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
    return f"yes: {entry['poses']} poses from {entry['source']}"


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
        ground truth and odometry.

        Examples:

          loss-slam info sample_data/sim_room

          loss-slam info recording.bag --rgb-topic /camera/color/image_raw --json
        """
        import json

        from loss_slam_cli.datasets import open_sequence

        with open_sequence(path, dataset) as seq:
            summary = seq.describe()
        if json_output:
            typer.echo(json.dumps(summary, indent=2))
        else:
            render(summary)
