"""`loss-slam sim`: write a synthetic RGB-D world with its ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    @app.command("sim")
    def sim(
        ctx: typer.Context,
        out: Path = typer.Argument(..., help="Output folder (created; must be empty unless --force)."),
        seed: Optional[int] = typer.Option(None, "--seed", help="World seed: room, objects, noise. [default: 0]"),
        frames: Optional[int] = typer.Option(None, "--frames", help="Keyframes (5 Hz) over all loops. [default: 900]"),
        loops: Optional[int] = typer.Option(None, "--loops", help="Laps of the room. [default: 3]"),
        width: Optional[int] = typer.Option(None, "--width", help="Image width, px. [default: 320]"),
        height: Optional[int] = typer.Option(None, "--height", help="Image height, px. [default: 240]"),
        objects: Optional[int] = typer.Option(None, "--objects", help="Objects in the room (10-30 typical). [default: 20]"),
        fmt: Optional[str] = typer.Option(None, "--format", help="tum | rosbag1 | rosbag2 | mcap. [default: tum]"),
        odom_noise: Optional[float] = typer.Option(
            None, "--odom-noise", help="odometry.txt noise multiplier M: std 0.001 x M per axis per step. [default: 1]"
        ),
        image_noise: Optional[float] = typer.Option(
            None, "--image-noise", help="RGB noise std, 8-bit levels.", rich_help_panel="Rendering"
        ),
        max_range: Optional[float] = typer.Option(
            None, "--max-range", help="Depth beyond this (m) is a hole.", rich_help_panel="Rendering"
        ),
        camera_height: Optional[float] = typer.Option(
            None, "--camera-height", help="Camera height above the floor, m.", rich_help_panel="Rendering"
        ),
        rate: Optional[float] = typer.Option(None, "--rate", help="Frames per second (e.g. 30 for full-rate RGB-D odometry; detections stay at 5 Hz). [default: 5]"),
        drive: Optional[float] = typer.Option(None, "--drive", help="Fraction of the loops driven. [default: 1]"),
        robot: Optional[str] = typer.Option(None, "--robot", help="Bags as a robot records them: tf (odom -> base_link on /tf, the camera on /tf_static) | odometry (nav_msgs/Odometry of the base). [default: camera poses]"),
        mocap: Optional[bool] = typer.Option(None, "--mocap", help="With --robot: ground truth as motion capture on /tf (world -> odom, so that world -> camera is the true pose) instead of a /groundtruth topic."),
        room_texture: Optional[str] = typer.Option(None, "--room-texture", help="plain | photo (photographed floors and walls; extra `photo`). [default: plain]", rich_help_panel="Rendering"),
        force: bool = typer.Option(False, "--force", help="Replace OUT if it is not empty."),
    ) -> None:
        """Render a synthetic room (10-30 textured objects, some repeated far apart, some different ones close
        together) seen by a ground robot driving loops, and write it as a TUM folder or a ROS1 / ROS2 / MCAP bag
        with ground truth, instance masks, noisy odometry and oracle detections. Same seed -> identical files.

        Examples:

          loss-slam sim worlds/s1 --seed 1

          loss-slam sim worlds/s1_bag --seed 1 --format rosbag2 --frames 300 --width 640 --height 480

          loss-slam sim worlds/robot.bag --seed 3 --format rosbag1 --robot tf --rate 30 --frames 300
        """
        from rich.console import Console
        from contextlib import ExitStack

        from rich.table import Table

        from loss_slam_cli.config import override
        from loss_slam_cli.progress import StageProgress
        from loss_slam_cli.sim.generate import check_options, generate

        cfg = override(ctx.obj.sim, seed=seed, frames=frames, loops=loops, width=width, height=height,
                       objects=objects, format=fmt, odom_noise=odom_noise, image_noise=image_noise,
                       max_range=max_range, camera_height=camera_height, rate=rate, drive=drive, robot=robot,
                       room_texture=room_texture, mocap=mocap)
        check_options(cfg)
        bars: dict[str, StageProgress] = {}
        with ExitStack() as stack:

            def progress(stage: str, done: int, total: int) -> None:
                if stage not in bars:
                    label = "sim: rendering" if stage == "render" else "sim: oracle detections"
                    bars[stage] = stack.enter_context(StageProgress(label, total=total, unit="frames"))
                bars[stage].advance(done - bars[stage].done)

            result = generate(out, cfg, force=force, progress=progress)
        table = Table(title=f"sim world seed {cfg.seed}", show_header=False)
        table.add_row("sequence", f"{result.sequence} ({cfg.format})")
        table.add_row("keyframes", f"{result.frames} at 5 Hz, {cfg.width}x{cfg.height}, {cfg.loops} loops")
        table.add_row("objects", f"{len(result.world.objects)} ({len(result.world.appearances)} appearances; "
                      f"repeated pairs {result.world.repeated_pairs}, close pairs {result.world.close_pairs})")
        table.add_row("oracle detections", f"{result.detections} ({result.visible_objects} objects seen)")
        table.add_row("ground truth", str(result.out / "groundtruth.txt"))
        table.add_row("odometry", f"{result.out / 'odometry.txt'} (noise x{cfg.odom_noise:g})")
        Console().print(table)
