"""Writing RGB-D sequences as TUM folders, ROS1 bags, ROS2 bags (sqlite3 / mcap) and MCAP files.

The output has the files and topics a real dataset has, so every reader (ours, evo, rosbag tools)
opens it (docs/datasets.md lists them). Frames are streamed: one frame is in memory at a time. The
result is built under a temporary name beside `out` and renamed into place when complete.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from loss_slam_cli.datasets import ros_messages as rm
from loss_slam_cli.datasets.depth_units import TUM_UNITS_PER_METRE, depth_to_units
from loss_slam_cli.datasets.intrinsics import CALIBRATION_FILE, format_calibration
from loss_slam_cli.datasets.tum import (
    DEPTH_LIST,
    GROUNDTRUTH_FILE,
    ODOMETRY_FILE,
    RGB_LIST,
    format_image_list,
    format_stamp,
)
from loss_slam_cli.errors import InputError
from loss_slam_cli.frame import Frame
from loss_slam_cli.trajectory import Trajectory, format_tum

WRITE_FORMATS = ("tum", "rosbag1", "rosbag2", "rosbag2-mcap", "mcap")
DEFAULT_TOPICS = {
    "rgb": "/camera/rgb/image_color",
    "depth": "/camera/depth/image",
    "camera_info": "/camera/rgb/camera_info",
    "depth_camera_info": "/camera/depth/camera_info",  # written with a `depth_camera` only
    "odometry": "/odom",
    "groundtruth": "/groundtruth",
}
COMPRESSED_SUFFIX = {"jpeg": "/compressed", "png": "/compressed", "compressedDepth": "/compressedDepth"}
RGB_ENCODINGS = ("rgb8", "bgr8", "mono8", "jpeg", "png")
DEPTH_ENCODINGS = ("32FC1", "16UC1", "compressedDepth")
ODOMETRY_TYPES = {"odometry": rm.ODOMETRY, "pose": rm.POSE_STAMPED, "tf": rm.TF_MESSAGE}
CAMERA_FRAME = "camera_rgb_optical_frame"
ODOM_FRAME, BODY_FRAME, WORLD_FRAME = "odom", "base_link", "world"


@dataclass(frozen=True)
class DepthCamera:
    """A depth camera of its own (not registered to colour): the frames' depth is its image, same size as the
    colour's. Written with its frame_id, its CameraInfo (K) and the static colour -> depth edge T_color_depth
    on /tf_static; None leaves either out, as a recording that lacks it."""

    frame: str
    K: np.ndarray | None
    T_color_depth: np.ndarray | None


@dataclass(frozen=True)
class TransformStream:
    """T_parent_child over time, written on /tf (dynamic: one message per sample) or once on /tf_static."""

    parent: str
    child: str
    trajectory: Trajectory
    static: bool = False


def write_sequence(
    out: Path,
    frames: Iterable[Frame],
    fmt: str,
    K: np.ndarray,
    groundtruth: Trajectory | None = None,
    odometry: Trajectory | None = None,
    topics: dict[str, str] | None = None,
    *,
    rgb_encoding: str = "rgb8",
    depth_encoding: str = "32FC1",
    odometry_type: str = "odometry",
    overwrite: bool = False,
    camera_frame: str = "",
    odometry_child: str = "",
    transforms: Sequence[TransformStream] = (),
    depth_camera: DepthCamera | None = None,
) -> Path:
    """Write `frames` to `out` as `fmt` (tum | rosbag1 | rosbag2 | rosbag2-mcap | mcap); returns `out`.

    `odometry` is written as the source odometry; without it, the frames' own `odometry` poses are.
    Bag/MCAP options: `topics` overrides DEFAULT_TOPICS by role (rgb, depth, camera_info, odometry,
    groundtruth); `rgb_encoding` rgb8 | bgr8 | mono8 | jpeg | png (CompressedImage);
    `depth_encoding` 32FC1 (exact) | 16UC1 (mm; +inf written as 65535) | compressedDepth; `odometry_type`
    odometry (nav_msgs/Odometry) | pose (PoseStamped) | tf (tf2_msgs/TFMessage odom -> base_link on /tf).
    `camera_frame` is the images' frame_id (default camera_rgb_optical_frame), `odometry_child` the frame
    the odometry moves (default: the camera frame, as the poses are the camera's); `transforms` adds /tf
    and /tf_static streams (a robot's TF tree); `depth_camera` writes the depth as another camera's (DepthCamera).
    """
    out = Path(out)
    if fmt not in WRITE_FORMATS:
        raise ValueError(f"unknown output format {fmt!r} (known: {', '.join(WRITE_FORMATS)})")
    if rgb_encoding not in RGB_ENCODINGS or depth_encoding not in DEPTH_ENCODINGS:
        raise ValueError(f"rgb_encoding must be one of {RGB_ENCODINGS}, depth_encoding one of {DEPTH_ENCODINGS}")
    if odometry_type not in ODOMETRY_TYPES:
        raise ValueError(f"odometry_type must be one of {tuple(ODOMETRY_TYPES)}")
    K = np.asarray(K, dtype=np.float64).reshape(3, 3)
    with _staged(out, overwrite) as target:
        checked = _checked(frames)
        if fmt == "tum":
            _write_tum(target, checked, K, groundtruth, odometry)
        else:
            names = _topic_names(topics, rgb_encoding, depth_encoding, odometry_type)
            frames_ids = (camera_frame or CAMERA_FRAME, odometry_child or camera_frame or CAMERA_FRAME)
            with message_writer(target, fmt) as add:
                _write_messages(add, checked, K, groundtruth, odometry, names, rgb_encoding, depth_encoding, odometry_type,
                                frames_ids, transforms, depth_camera)
    return out


@contextmanager
def _staged(out: Path, overwrite: bool) -> Iterator[Path]:
    """A path to build the output at; renamed to `out` when the block succeeds, deleted otherwise."""
    if out.exists() and not overwrite:
        raise InputError(out, "exists already (pass overwrite=True to replace it)")
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        target = stage / out.name
        yield target
        if out.exists():
            os.replace(out, stage / ".replaced")
        os.replace(target, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _checked(frames: Iterable[Frame]) -> Iterator[Frame]:
    count = 0
    size = None
    previous = -np.inf
    for frame in frames:
        rgb, depth = np.asarray(frame.rgb), np.asarray(frame.depth)
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"frame {count}: rgb must be HxWx3 uint8, got {rgb.dtype} {rgb.shape}")
        if depth.shape != rgb.shape[:2]:
            raise ValueError(f"frame {count}: depth is {depth.shape}, rgb is {rgb.shape[:2]}")
        if size is not None and rgb.shape != size:
            raise ValueError(f"frame {count}: size {rgb.shape} differs from the first frame's {size}")
        if not frame.timestamp > previous:
            raise ValueError(f"frame {count}: timestamp {frame.timestamp} is not after the previous one")
        size, previous = rgb.shape, frame.timestamp
        count += 1
        yield frame
    if count == 0:
        raise ValueError("no frames to write")


def _odometry_from_frames(stamps: list[float], poses: list[np.ndarray]) -> Trajectory | None:
    return Trajectory.from_poses(np.array(stamps), np.array(poses)) if poses else None


# --- TUM ---------------------------------------------------------------------------------------


def _encode_png(image: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise ValueError("OpenCV could not encode a PNG")
    return buf.tobytes()


def _write_tum(folder: Path, frames: Iterable[Frame], K: np.ndarray, groundtruth: Trajectory | None,
               odometry: Trajectory | None) -> None:
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    rgb_entries: list[tuple[float, str]] = []
    depth_entries: list[tuple[float, str]] = []
    odo_stamps: list[float] = []
    odo_poses: list[np.ndarray] = []
    for frame in frames:
        name = f"{format_stamp(frame.timestamp)}.png"
        if rgb_entries and rgb_entries[-1][1] == f"rgb/{name}":
            raise ValueError(f"two frames share the TUM timestamp {format_stamp(frame.timestamp)} (microseconds)")
        (folder / "rgb" / name).write_bytes(_encode_png(np.ascontiguousarray(frame.rgb[:, :, ::-1])))
        (folder / "depth" / name).write_bytes(_encode_png(depth_to_units(frame.depth, TUM_UNITS_PER_METRE)))
        rgb_entries.append((frame.timestamp, f"rgb/{name}"))
        depth_entries.append((frame.timestamp, f"depth/{name}"))
        if frame.odometry is not None:
            odo_stamps.append(frame.timestamp)
            odo_poses.append(np.asarray(frame.odometry))
    (folder / RGB_LIST).write_text(format_image_list(rgb_entries, "color images"))
    (folder / DEPTH_LIST).write_text(format_image_list(depth_entries, "depth maps (uint16 PNG, metres x 5000, 0 = none)"))
    (folder / CALIBRATION_FILE).write_text(format_calibration(K))
    if groundtruth is not None:
        (folder / GROUNDTRUTH_FILE).write_text(format_tum(groundtruth, "ground truth trajectory\ntimestamp tx ty tz qx qy qz qw"))
    odometry = odometry if odometry is not None else _odometry_from_frames(odo_stamps, odo_poses)
    if odometry is not None:
        (folder / ODOMETRY_FILE).write_text(format_tum(odometry, "odometry\ntimestamp tx ty tz qx qy qz qw"))


# --- bags and MCAP -----------------------------------------------------------------------------

AddMessage = Callable[[str, str, dict[str, Any], float], None]


def _topic_names(topics: dict[str, str] | None, rgb_encoding: str, depth_encoding: str, odometry_type: str) -> dict[str, str]:
    names = dict(DEFAULT_TOPICS)
    names["rgb"] += COMPRESSED_SUFFIX.get(rgb_encoding, "")
    names["depth"] += COMPRESSED_SUFFIX.get(depth_encoding, "")
    if odometry_type == "tf":
        names["odometry"] = "/tf"
    unknown = set(topics or {}) - set(DEFAULT_TOPICS)
    if unknown:
        raise ValueError(f"unknown topic roles {sorted(unknown)} (known: {sorted(DEFAULT_TOPICS)})")
    names.update(topics or {})
    return names


def _rgb_message(t: float, rgb: np.ndarray, encoding: str, frame: str) -> tuple[str, dict[str, Any]]:
    if encoding in ("jpeg", "png"):
        return rm.COMPRESSED_IMAGE, rm.compressed_image_fields(t, frame, rgb, encoding)
    return rm.IMAGE, rm.image_fields(t, frame, rgb, encoding)


def _depth_message(t: float, depth: np.ndarray, encoding: str, frame: str) -> tuple[str, dict[str, Any]]:
    if encoding == "compressedDepth":
        return rm.COMPRESSED_IMAGE, rm.compressed_depth_fields(t, frame, depth)
    return rm.IMAGE, rm.depth_image_fields(t, frame, depth, encoding)


def _odometry_message(t: float, T: np.ndarray, odometry_type: str, child: str) -> tuple[str, dict[str, Any]]:
    if odometry_type == "tf":
        return rm.TF_MESSAGE, rm.tf_message_fields(t, ODOM_FRAME, BODY_FRAME, T)
    if odometry_type == "pose":
        return rm.POSE_STAMPED, rm.pose_stamped_fields(t, ODOM_FRAME, T)
    return rm.ODOMETRY, rm.odometry_fields(t, ODOM_FRAME, child, T)


class _PoseStream:
    """A trajectory written as messages, sample by sample as the frames' stamps pass it."""

    def __init__(self, topic: str, make: Callable[[float, np.ndarray], tuple[str, dict[str, Any]]], trajectory: Trajectory):
        self.topic, self.make = topic, make
        self.stamps, self.poses = trajectory.timestamps, trajectory.poses()
        self.next = 0

    def write_until(self, add: AddMessage, until: float) -> None:
        while self.next < len(self.stamps) and self.stamps[self.next] <= until:
            t = float(self.stamps[self.next])
            add(self.topic, *self.make(t, self.poses[self.next]), t)
            self.next += 1


def _transform_stream(stream: TransformStream, first_stamp: float) -> _PoseStream:
    """/tf samples, or the first sample once on /tf_static at the first frame's stamp."""
    trajectory = stream.trajectory
    if stream.static:
        trajectory = Trajectory(np.array([first_stamp]), trajectory.positions[:1], trajectory.quaternions[:1])
    make = lambda t, T: (rm.TF_MESSAGE, rm.tf_message_fields(t, stream.parent, stream.child, T))  # noqa: E731
    return _PoseStream("/tf_static" if stream.static else "/tf", make, trajectory)


def _write_messages(add: AddMessage, frames: Iterable[Frame], K: np.ndarray, groundtruth: Trajectory | None,
                    odometry: Trajectory | None, topics: dict[str, str], rgb_encoding: str, depth_encoding: str,
                    odometry_type: str, frame_ids: tuple[str, str] = (CAMERA_FRAME, CAMERA_FRAME),
                    transforms: Sequence[TransformStream] = (), depth_camera: DepthCamera | None = None) -> None:
    """All messages in stamp order: pose samples up to each frame's stamp, then the frame's messages."""
    camera, child = frame_ids
    depth_frame = depth_camera.frame if depth_camera is not None else camera
    if depth_camera is not None and depth_camera.T_color_depth is not None:
        mount = Trajectory.from_poses(np.zeros(1), np.asarray(depth_camera.T_color_depth, dtype=float)[None])
        transforms = [*transforms, TransformStream(camera, depth_camera.frame, mount, static=True)]
    streams = []
    if groundtruth is not None:
        streams.append(_PoseStream(topics["groundtruth"], lambda t, T: (rm.POSE_STAMPED, rm.pose_stamped_fields(t, WORLD_FRAME, T)), groundtruth))
    if odometry is not None:
        streams.append(_PoseStream(topics["odometry"], lambda t, T: _odometry_message(t, T, odometry_type, child), odometry))
    for frame in frames:
        t = frame.timestamp
        if transforms and not any(s.topic.startswith("/tf") for s in streams):
            streams.extend(_transform_stream(s, t) for s in transforms)
        for stream in streams:
            stream.write_until(add, t)
        height, width = frame.rgb.shape[:2]
        add(topics["camera_info"], rm.CAMERA_INFO, rm.camera_info_fields(t, camera, K, width, height), t)
        add(topics["rgb"], *_rgb_message(t, frame.rgb, rgb_encoding, camera), t)
        add(topics["depth"], *_depth_message(t, frame.depth, depth_encoding, depth_frame), t)
        if depth_camera is not None and depth_camera.K is not None:
            info = rm.camera_info_fields(t, depth_frame, np.asarray(depth_camera.K, dtype=float), width, height)
            add(topics["depth_camera_info"], rm.CAMERA_INFO, info, t)
        if odometry is None and frame.odometry is not None:
            add(topics["odometry"], *_odometry_message(t, np.asarray(frame.odometry), odometry_type, child), t)
    for stream in streams:
        stream.write_until(add, np.inf)


def _stamp_ns(t: float) -> int:
    sec, nanosec = rm.split_stamp(t)
    return sec * 1_000_000_000 + nanosec


def _typestore(ros1: bool) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if rm.TF_MESSAGE not in store.types:  # the Noetic store lacks tf2_msgs
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", rm.TF_MESSAGE))
    return store


def typestore_message(store: Any, msgtype: str, fields: dict[str, Any]) -> Any:
    """A rosbags message object from nested field dicts (ROS2 names; ROS1 `K`, `D`... match case-insensitively)."""
    from rosbags.interfaces import Nodetype

    numpy_types = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
                   "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
                   "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64}

    def value(node: Any, desc: Any, given: Any) -> Any:
        if node == Nodetype.NAME:
            return typestore_message(store, desc, given if isinstance(given, dict) else {})
        if node == Nodetype.BASE:
            if given is not None:
                return given
            return "" if desc[0] == "string" else False if desc[0] == "bool" else 0.0 if desc[0].startswith("float") else 0
        (elem_node, elem_desc), length = desc
        if elem_node == Nodetype.BASE and elem_desc[0] in numpy_types:
            dtype = numpy_types[elem_desc[0]]
            if given is None:
                return np.zeros(length, dtype=dtype)
            if isinstance(given, (bytes, bytearray, memoryview)):
                return np.frombuffer(given, dtype=dtype)
            return np.asarray(given, dtype=dtype)
        return [value(elem_node, elem_desc, g) for g in (given or [])]

    lowered = {k.lower(): v for k, v in fields.items()}
    _, fielddefs = store.fielddefs[msgtype]
    kwargs = {name: value(node, desc, lowered.get(name.lower())) for name, (node, desc) in fielddefs}
    return store.types[msgtype](**kwargs)


@contextmanager
def message_writer(path: Path, fmt: str) -> Iterator[AddMessage]:
    """`add(topic, msgtype, fields, t)` writing messages (field dicts, see ros_messages) into a new
    rosbag1 | rosbag2 | rosbag2-mcap | mcap at `path`; t (s) is the receive time. Not atomic by itself."""
    if fmt == "mcap":
        from mcap_ros2.writer import Writer as McapRos2Writer

        store = _typestore(ros1=False)
        schemas: dict[str, Any] = {}
        with open(path, "wb") as fh:
            writer = McapRos2Writer(fh)

            def add_mcap(topic: str, msgtype: str, fields: dict[str, Any], t: float) -> None:
                if msgtype not in schemas:
                    schemas[msgtype] = writer.register_msgdef(msgtype, store.generate_msgdef(msgtype, ros_version=2)[0])
                ns = _stamp_ns(t)
                writer.write_message(topic, schemas[msgtype], fields, log_time=ns, publish_time=ns)

            yield add_mcap
            writer.finish()
        return

    ros1 = fmt == "rosbag1"
    store = _typestore(ros1)
    if ros1:
        from rosbags.rosbag1 import Writer as Bag1Writer

        bag: Any = Bag1Writer(path)
        serialize = store.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer as Bag2Writer

        plugin = StoragePlugin.MCAP if fmt == "rosbag2-mcap" else StoragePlugin.SQLITE3
        bag = Bag2Writer(path, version=9, storage_plugin=plugin)
        serialize = store.serialize_cdr
    connections: dict[str, Any] = {}
    with bag:

        def add_bag(topic: str, msgtype: str, fields: dict[str, Any], t: float) -> None:
            if topic not in connections:
                connections[topic] = bag.add_connection(topic, msgtype, typestore=store)
            bag.write(connections[topic], _stamp_ns(t), serialize(typestore_message(store, msgtype, fields), msgtype))

        yield add_bag
