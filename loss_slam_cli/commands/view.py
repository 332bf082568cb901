"""`loss-slam view RUN`: open a finished run where robotics people look - rerun, Foxglove, a top-view PNG."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer


def register(app: typer.Typer) -> None:
    @app.command("view")
    def view(
        runs: List[Path] = typer.Argument(..., metavar="RUN...", help="Finished slam run folders (RUN/trajectory.tum ...)."),
        rrd: Optional[Path] = typer.Option(None, "--rrd", help="Write the rerun recording here \\[default: RUN/map.rrd]."),
        spawn: bool = typer.Option(False, "--spawn", help="Stream to a rerun viewer started here (rerun-sdk installs one)."),
        mcap: bool = typer.Option(False, "--mcap", help="Write RUN/map.mcap for Foxglove (foxglove-sdk)."),
        png: bool = typer.Option(
            False, "--png", help="Redraw RUN/map.png (top view); several runs share one plane and one scale."
        ),
        images: bool = typer.Option(True, "--images/--no-images", help="Include the keyframe images (read from the dataset)."),
    ) -> None:
        """Log a run for rerun (default: RUN/map.rrd), Foxglove (--mcap) or a top-view PNG (--png).

        rerun: paths over time, the camera with its keyframe image and boxes, landmarks with 95 % ellipsoids.

        Also: each detection's association line (mixtures: one per component, with its weight), and the sim's
        ground-truth objects (README: what each view shows).

        Examples:

          loss-slam view runs/em            (then: rerun runs/em/map.rrd)

          loss-slam view runs/em --mcap     (then open runs/em/map.mcap in Foxglove)

          loss-slam view runs/em runs/mm --png
        """
        from rich.console import Console

        from loss_slam_cli.errors import UsageError
        from loss_slam_cli.views.run_folder import RunFolder
        from loss_slam_cli.views.scene import RECONSTRUCTED_NOTICE

        console = Console()
        wants_rerun = rrd is not None or spawn or not (mcap or png)
        if len(runs) > 1 and (rrd is not None or spawn):
            raise UsageError("--rrd / --spawn take one RUN (several runs: one --png comparison, or one call per run)")
        for run in runs if mcap or wants_rerun else ():
            if not RunFolder(run).has_associations:
                Console(stderr=True).print(f"note: {run}: {RECONSTRUCTED_NOTICE}", highlight=False, soft_wrap=True)
        if png:
            from loss_slam_cli.views.map_png import write_map_pngs

            for path in write_map_pngs(runs):
                console.print(f"wrote {path}")
        if mcap:
            from loss_slam_cli.views.foxglove_mcap import write_map_mcap

            for run in runs:
                console.print(f"wrote {write_map_mcap(run, images=images)}  (open it in Foxglove)")
        if wants_rerun:
            from loss_slam_cli.views.rerun_log import write_rrd

            for run in runs:
                written = write_rrd(run, rrd, spawn=spawn, images=images)
                console.print(f"wrote {written}  (open it: rerun {written})" if written else "sent to the rerun viewer")
