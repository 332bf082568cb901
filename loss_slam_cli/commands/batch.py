"""`loss-slam batch DATASET...`: the whole pipeline over many recordings, one run folder each (on Ray with --ray)."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from loss_slam_cli.commands.dataset_options import dataset_options
from loss_slam_cli.commands.ray_option import RayFlagCommand
from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.pipeline.distributed.session import RAY_HELP


def register(app: typer.Typer) -> None:
    @app.command("batch", cls=RayFlagCommand)
    @dataset_options
    def batch(
        ctx: typer.Context,
        datasets: List[Path] = typer.Argument(..., metavar="DATASET...", help="Recordings: TUM folders, bags, MCAP files."),
        runs: Path = typer.Option(Path("runs"), "--runs", help="Folder of the run folders (RUNS/<dataset name>/)."),
        detections: Optional[str] = typer.Option(None, "--detections", help="oracle | a detections file. \\[default: each run's detections.jsonl via extract + segment]"),
        backend: Optional[str] = typer.Option(None, "--backend", help="ml | mm | em (default: [slam] backend)."),
        ray: Optional[str] = typer.Option(None, "--ray", metavar="[ADDRESS]", help=RAY_HELP + " One task per recording."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Show the progress bar."),
        dataset: DatasetConfig = None,  # type: ignore[assignment]
    ) -> None:
        """Run extract, segment and slam on every DATASET, each into RUNS/<name>/ (as `loss-slam slam` would), and
        print one line per recording. Recordings done with the same inputs are skipped; a recording that fails
        is retried once, then named on stderr (exit 1) and the others are kept.

        Examples:

          loss-slam batch worlds/s1 worlds/s2 worlds/s3 --detections oracle --runs runs/worlds

          loss-slam batch bags/*.bag --runs runs/fleet --ray auto
        """
        import dataclasses

        from loss_slam_cli.config import override
        from loss_slam_cli.errors import UsageError
        from loss_slam_cli.pipeline.batch import Recording
        from loss_slam_cli.pipeline.distributed.session import require_ray
        from loss_slam_cli.pipeline.layout import default_run
        from loss_slam_cli.run_lock import RunLock

        if ray is not None:
            require_ray()
        cfg = dataclasses.replace(ctx.obj, dataset=dataset, slam=override(ctx.obj.slam, detections=detections, backend=backend))
        recordings = [Recording(d, runs / default_run(d).name, cfg) for d in datasets]
        names = [r.run for r in recordings]
        clash = sorted({str(n) for n in names if names.count(n) > 1})
        if clash:
            raise UsageError(f"two recordings would share the run folder {clash[0]} (give recordings with distinct names)")
        for r in recordings:
            if not r.dataset.exists():
                raise UsageError(f"{r.dataset}: no such dataset")
        with RunLock(runs):  # one batch per RUNS; each recording's run folder is locked too (pipeline/batch.py)
            _run_all(recordings, ray, progress, runs)


def _run_all(recordings: list, ray: str | None, progress: bool, runs: Path) -> None:
    """The recordings not done yet, serially or on Ray; one table line per recording."""
    from rich.console import Console
    from rich.table import Table

    from loss_slam_cli.pipeline.batch import finished, run_recording
    from loss_slam_cli.pipeline.distributed.session import cluster_cpus, ray_session
    from loss_slam_cli.pipeline.distributed.units import UnitsFailed, run_on_ray, run_serial
    from loss_slam_cli.progress import StageProgress

    summaries = {r: s for r in recordings if (s := finished(r)) is not None}
    todo = [r for r in recordings if r not in summaries]
    name = lambda r: r.name  # noqa: E731
    with StageProgress("batch", total=len(recordings), unit="recordings", enabled=progress, done=len(summaries)) as bar:
        if ray is None:
            failures = run_serial(run_recording, None, todo, name, summaries.__setitem__, bar)
        else:
            with ray_session(ray) as session:
                typer.echo(f"loss-slam: batch: {len(todo)} of {len(recordings)} recordings to run on Ray ({cluster_cpus(session)} CPUs)", err=True)
                failures = run_on_ray(session, run_recording, None, todo, name, summaries.__setitem__, bar)
    table = Table("recording", "run", "keyframes", "landmarks", "APE (m)", title=f"{len(recordings)} recordings")
    for r in recordings:
        s = summaries.get(r)
        if s is not None:
            ape = "-" if s["ape_unaligned_m"] is None else f"{s['ape_unaligned_m']:.3f}"
            table.add_row(str(r.dataset), s["run"], str(s["keyframes"]), str(s["landmarks"]), ape)
    Console().print(table)
    if failures:
        raise UnitsFailed("recordings", failures, len(recordings), runs)
