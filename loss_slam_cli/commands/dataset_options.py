"""The dataset options every command that reads a dataset shares (info, extract, slam, ...).

    @app.command("info")
    @dataset_options
    def info(ctx: typer.Context, path: Path = typer.Argument(...), dataset: DatasetConfig = None): ...

The command needs a `ctx: typer.Context` parameter: the loaded Config is `ctx.obj`.

`@dataset_options` adds `--format`, `--rgb-topic`, ..., `--intrinsics` (in a "Dataset" help panel)
to the command and calls it with `dataset=` the `[dataset]` config section with the given flags
applied over it (defaults < config file < flags).
"""

from __future__ import annotations

import functools
import inspect
import typing
from collections.abc import Callable
from typing import Annotated, Any, Optional

import typer

from loss_slam_cli.config import DatasetConfig, override
from loss_slam_cli.errors import UsageError

PANEL = "Dataset"

DATASET_OPTIONS: dict[str, tuple[type, Any]] = {
    "format": (str, typer.Option("--format", help="Reader: auto | tum | rosbag1 | rosbag2 | mcap (auto: guessed from the path).", rich_help_panel=PANEL)),
    "rgb_topic": (str, typer.Option("--rgb-topic", help="Bag/MCAP topic of the colour images (default: the one Image/CompressedImage colour topic).", rich_help_panel=PANEL)),
    "depth_topic": (str, typer.Option("--depth-topic", help="Topic of the depth images (16UC1 mm, 32FC1 m, compressedDepth).", rich_help_panel=PANEL)),
    "camera_info_topic": (str, typer.Option("--camera-info-topic", help="sensor_msgs/CameraInfo topic giving K (default: the one nearest the RGB topic).", rich_help_panel=PANEL)),
    "odometry_topic": (str, typer.Option("--odometry-topic", help="Odometry, PoseStamped, PoseWithCovarianceStamped, TransformStamped or /tf topic.", rich_help_panel=PANEL)),
    "odometry_frames": (str, typer.Option("--odometry-frames", help="PARENT,CHILD transform when --odometry-topic is a tf topic (e.g. odom,base_link).", rich_help_panel=PANEL)),
    "groundtruth_topic": (str, typer.Option("--groundtruth-topic", help="Ground-truth pose topic (default: a pose topic named *groundtruth*).", rich_help_panel=PANEL)),
    "groundtruth_frames": (str, typer.Option("--groundtruth-frames", hidden=True, help="PARENT,CHILD edge when --groundtruth-topic is a tf topic (older form of --groundtruth-frame, which follows whole chains).", rich_help_panel=PANEL)),
    "groundtruth_frame": (str, typer.Option("--groundtruth-frame", help="Ground truth from the TF chain PARENT -> CHILD, e.g. world (CHILD: the camera frame) or world,kinect (motion capture).", rich_help_panel=PANEL)),
    "sync_tolerance": (float, typer.Option("--sync-tolerance", help=f"Max RGB<->depth (and odometry) stamp difference in seconds (default {DatasetConfig().sync_tolerance}).", rich_help_panel=PANEL)),
    "intrinsics": (str, typer.Option("--intrinsics", help="fx,fy,cx,cy in pixels; wins over calibration files and CameraInfo.", rich_help_panel=PANEL)),
    "depth_scale": (float, typer.Option("--depth-scale", help="Stored depth units per metre (default from the encoding: 16UC1 1000, TUM PNG 5000, 32FC1 1).", rich_help_panel=PANEL)),
    "max_depth": (float, typer.Option("--max-depth", help=f"Depth beyond this many metres is no reading, in every stage (default {DatasetConfig().max_depth:g}).", rich_help_panel=PANEL)),
    "odom_frame": (str, typer.Option("--odom-frame", help="TF odometry frame: odometry is the TF chain from it to the camera frame (default odom).", rich_help_panel=PANEL)),
    "camera_frame": (str, typer.Option("--camera-frame", help="The camera's TF frame (default: the RGB images' header frame_id).", rich_help_panel=PANEL)),
    "extrinsics": (str, typer.Option("--extrinsics", help="T_base_cam x,y,z,qx,qy,qz,qw: camera pose in the frame an odometry topic moves (default: from the TF tree).", rich_help_panel=PANEL)),
    "typestore": (str, typer.Option("--typestore", help="ROS2 bags without embedded types: e.g. ROS2_HUMBLE, ROS2_JAZZY (default: the bag's ros_distro).", rich_help_panel=PANEL)),
}


def _extrinsics_option(text: str) -> list[float]:
    from loss_slam_cli.datasets.extrinsics import extrinsics_matrix

    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v]
        extrinsics_matrix(values)
    except ValueError as exc:
        raise UsageError(f"--extrinsics {text!r}: {exc} (T_base_cam, e.g. 0.1,0,0.3,-0.5,0.5,-0.5,0.5)") from None
    return values


def _groundtruth_frame_option(text: str) -> None:
    from loss_slam_cli.datasets.groundtruth import parse_groundtruth_frame

    try:
        parse_groundtruth_frame(text)
    except ValueError as exc:
        raise UsageError(f"--groundtruth-frame {text!r}: {exc}") from None


def dataset_config(base: DatasetConfig, **flags: Any) -> DatasetConfig:
    """`base` with the given (not None) dataset flags applied and checked."""
    from loss_slam_cli.datasets import FORMATS
    from loss_slam_cli.datasets.intrinsics import parse_intrinsics_option

    unknown = set(flags) - set(DATASET_OPTIONS)
    if unknown:
        raise TypeError(f"unknown dataset options {sorted(unknown)}")
    if flags.get("format") is not None and flags["format"] not in FORMATS:
        raise UsageError(f"--format {flags['format']}: unknown format (known: {', '.join(FORMATS)})")
    if flags.get("sync_tolerance") is not None and not flags["sync_tolerance"] > 0:
        raise UsageError(f"--sync-tolerance {flags['sync_tolerance']}: must be > 0 seconds")
    if flags.get("max_depth") is not None and not flags["max_depth"] > 0:
        raise UsageError(f"--max-depth {flags['max_depth']}: must be > 0 metres")
    if flags.get("depth_scale") is not None and not flags["depth_scale"] >= 0:
        raise UsageError(f"--depth-scale {flags['depth_scale']}: must be > 0 units per metre (0 = from the encoding)")
    if flags.get("groundtruth_frame") is not None:
        _groundtruth_frame_option(flags["groundtruth_frame"])
    if flags.get("extrinsics") is not None:
        flags["extrinsics"] = _extrinsics_option(flags["extrinsics"])
    if flags.get("intrinsics") is not None:
        flags["intrinsics"] = parse_intrinsics_option(flags["intrinsics"])
    dataset = override(base, **flags)
    if dataset.groundtruth_frame and dataset.groundtruth_topic:
        raise UsageError(f"--groundtruth-frame {dataset.groundtruth_frame} and --groundtruth-topic "
                         f"{dataset.groundtruth_topic}: give one source of ground truth")
    return dataset


def dataset_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """Decorator for a Typer command with a `dataset` parameter: see the module docstring."""
    hints = typing.get_type_hints(command, include_extras=True)
    signature = inspect.signature(command)
    if "dataset" not in signature.parameters:
        raise TypeError(f"{command.__name__} needs a 'dataset' parameter to receive the DatasetConfig")
    params = [p.replace(annotation=hints.get(p.name, p.annotation)) for n, p in signature.parameters.items() if n != "dataset"]
    params += [
        inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=None, annotation=Annotated[Optional[kind], option])
        for name, (kind, option) in DATASET_OPTIONS.items()
    ]

    if "ctx" not in signature.parameters:
        raise TypeError(f"{command.__name__} needs a 'ctx: typer.Context' parameter (the loaded Config is ctx.obj)")

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        flags = {name: kwargs.pop(name, None) for name in DATASET_OPTIONS}
        obj = kwargs["ctx"].obj
        base = obj.dataset if obj is not None else DatasetConfig()
        dataset = dataset_config(base, **flags)
        # the flags given (parsed), for a run folder's record of its inputs (pipeline/run_inputs.py)
        kwargs["ctx"].meta["dataset_flags"] = {k: getattr(dataset, k) for k, v in flags.items() if v is not None}
        return command(*args, dataset=dataset, **kwargs)

    del wrapper.__wrapped__  # typer must see the new signature, not the command's
    wrapper.__signature__ = signature.replace(parameters=params)  # type: ignore[attr-defined]
    wrapper.__annotations__ = {p.name: p.annotation for p in params}
    return wrapper
