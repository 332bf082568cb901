"""A trajectory from a recording (ROS1 bag, ROS2 bag, MCAP): a pose topic, or a TF chain PARENT -> CHILD.

`--est-topic /odom` reads an Odometry / PoseStamped / PoseWithCovarianceStamped / TransformStamped topic
(header stamps). `--est-topic map,base_link` (or `/tf:map,base_link`) composes PARENT -> ... -> CHILD from
/tf and /tf_static (evo's `/tf:map.base_link` reads the same) at the stamps of the chain's last moving link; the other moving links are interpolated
there (linear translation, slerp rotation; none is extrapolated), as a tf2 lookup would.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from loss_slam_cli.datasets.message_source import MessageSource
from loss_slam_cli.datasets.ros_messages import (
    POSE_TYPES,
    TF_MESSAGE,
    TRANSFORM_STAMPED,
    MessageError,
    decode_pose,
    header_stamp,
    nanoseconds_to_seconds,
    tf_transforms,
)
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.trajectory import Trajectory
from loss_slam_cli.transforms import pose_matrix

TF_TOPICS = ("/tf", "/tf_static")


@dataclass(frozen=True)
class TopicSpec:
    """What to read: a pose topic, or the transform chain parent -> child on tf topics."""

    topic: str | None
    parent: str | None = None
    child: str | None = None

    @property
    def is_tf(self) -> bool:
        return self.parent is not None


def parse_topic_spec(text: str, option: str) -> TopicSpec:
    """`/pose_topic`, `PARENT,CHILD` (on /tf, /tf_static), `/tf_topic:PARENT,CHILD` or evo's `/tf:PARENT.CHILD`."""
    text = text.strip()
    topic, colon, frames = text.rpartition(":")
    if colon and "," not in frames and frames.count(".") == 1:
        text = f"{topic}:{frames.replace('.', ',')}"
    if "," not in text:
        if not text:
            raise UsageError(f"{option}: empty topic")
        return TopicSpec(text)
    topic, colon, frames = text.rpartition(":")
    if colon and not topic.strip():
        raise UsageError(f"{option} {text!r}: empty topic before ':' (write PARENT,CHILD for /tf, or /tf:PARENT,CHILD)")
    parts = [p.strip().lstrip("/") for p in frames.split(",")]
    if len(parts) != 2 or not all(parts):
        raise UsageError(f"{option} {text!r}: expected a topic, PARENT,CHILD or /tf:PARENT,CHILD")
    return TopicSpec(topic or None, parts[0], parts[1])


def open_source(path: Path) -> MessageSource:
    """The MessageSource of a .bag, a ROS2 bag folder (or its storage file), or a .mcap file."""
    from loss_slam_cli.datasets import guess_format

    fmt = guess_format(path)
    if fmt == "mcap":
        from loss_slam_cli.datasets.mcap_file import McapSource

        return McapSource(path)
    if fmt not in ("rosbag1", "rosbag2"):
        raise InputError(path, "is not a recording (.bag, ROS2 bag folder or .mcap): --est-topic / --ref-topic need one")
    from loss_slam_cli.datasets.rosbag import RosbagSource

    return RosbagSource(path.parent if fmt == "rosbag2" and path.is_file() else path)


def read_topic_trajectory(path: str | Path, spec: TopicSpec) -> Trajectory:
    path = Path(path)
    source = open_source(path)
    try:
        return _chain(source, spec) if spec.is_tf else _pose_topic(source, spec.topic or "")
    finally:
        source.close()


def _stamp(msg: Any, log_ns: int) -> float:
    stamp = header_stamp(msg)
    return nanoseconds_to_seconds(log_ns) if stamp is None else stamp


def _sorted_trajectory(stamps: list[float], poses: list[tuple[list[float], list[float]]]) -> Trajectory:
    order = np.argsort(np.array(stamps), kind="stable")
    t = np.array(stamps)[order]
    return Trajectory(t, np.array([p[0] for p in poses])[order], np.array([p[1] for p in poses])[order])


def _pose_topic(source: MessageSource, topic: str) -> Trajectory:
    if topic not in source.topics:
        poses = [t.name for t in source.topics.values() if t.msgtype in POSE_TYPES]
        raise InputError(source.path, f"no topic {topic} (pose topics: {', '.join(poses) or 'none'})")
    msgtype = source.topics[topic].msgtype
    if msgtype == TF_MESSAGE:
        raise UsageError(f"{source.path}: {topic} is a tf topic: name the transform as {topic}:PARENT,CHILD")
    if msgtype not in POSE_TYPES:
        raise InputError(source.path, f"topic {topic}: {msgtype} is not a pose type ({', '.join(POSE_TYPES)})")
    stamps, poses = [], []
    try:
        for _, log_ns, raw in source.raw_messages([topic]):
            msg = source.decode(topic, raw)
            stamps.append(_stamp(msg, log_ns))
            poses.append(decode_pose(msg, msgtype))
    except (MessageError, AttributeError) as exc:
        raise source.error(topic, str(exc)) from None
    if not stamps:
        raise source.error(topic, "has no messages")
    return _sorted_trajectory(stamps, poses)


@dataclass
class _Edge:
    stamps: list[float]
    poses: list[np.ndarray]
    static: bool


def _tf_edges(source: MessageSource, topics: list[str]) -> dict[tuple[str, str], _Edge]:
    edges: dict[tuple[str, str], _Edge] = {}
    try:
        for topic, log_ns, raw in source.raw_messages(topics):
            for parent, child, transform in tf_transforms(source.decode(topic, raw)):
                t, q = decode_pose(transform, TRANSFORM_STAMPED)
                edge = edges.setdefault((parent, child), _Edge([], [], topic.endswith("_static")))
                edge.stamps.append(_stamp(transform, log_ns))
                edge.poses.append(pose_matrix(np.array(t), np.array(q)))
    except (MessageError, AttributeError) as exc:
        raise InputError(source.path, f"{', '.join(topics)}: {exc}") from None
    return edges


def _path(edges: dict[tuple[str, str], _Edge], parent: str, child: str) -> list[tuple[str, str]] | None:
    """The edges from parent down to child in the tf tree (each frame has one parent)."""
    up = {c: p for p, c in edges}
    chain, frame = [], child
    while frame != parent:
        if frame not in up or len(chain) > len(up):
            return None
        chain.append((up[frame], frame))
        frame = up[frame]
    return chain[::-1]


def _interpolate(edge: _Edge, at: np.ndarray) -> np.ndarray:
    stamps = np.array(edge.stamps)
    order = np.argsort(stamps, kind="stable")
    stamps, poses = stamps[order], np.array(edge.poses)[order]
    if edge.static or len(stamps) == 1:
        return np.broadcast_to(poses[-1], (len(at), 4, 4))
    from scipy.spatial.transform import Rotation, Slerp  # here: ~0.7 s to import, and only TF chains need it

    out = np.tile(np.eye(4), (len(at), 1, 1))
    out[:, :3, :3] = Slerp(stamps, Rotation.from_matrix(poses[:, :3, :3]))(at).as_matrix()
    for axis in range(3):
        out[:, axis, 3] = np.interp(at, stamps, poses[:, axis, 3])
    return out


def _chain(source: MessageSource, spec: TopicSpec) -> Trajectory:
    named = [spec.topic] if spec.topic else []
    missing = [t for t in named if t not in source.topics]
    # a named tf topic brings its static companion (/tf -> /tf_static), as a tf listener would
    wanted = named + [f"{t}_static" for t in named] if named else list(TF_TOPICS)
    topics = [t for t in wanted if t in source.topics]
    if not topics or missing:
        raise InputError(source.path, f"no tf topic {', '.join(missing) or '/tf'} in the recording")
    edges = _tf_edges(source, topics)
    chain = _path(edges, spec.parent or "", spec.child or "")
    if not chain:
        held = ", ".join(f"{p},{c}" for p, c in sorted(edges)) or "none"
        raise InputError(source.path, f"no tf chain {spec.parent} -> {spec.child} (transforms: {held})")
    moving = [e for e in chain if not edges[e].static]
    if not moving:
        raise InputError(source.path, f"the tf chain {spec.parent} -> {spec.child} is static: no trajectory")
    stamps = np.unique(np.array(edges[moving[-1]].stamps))
    for e in moving[:-1]:
        known = np.array(edges[e].stamps)
        stamps = stamps[(stamps >= known.min()) & (stamps <= known.max())]
    if len(stamps) == 0:
        raise InputError(source.path, f"the moving links of {spec.parent} -> {spec.child} never overlap in time")
    poses = np.tile(np.eye(4), (len(stamps), 1, 1))
    for e in chain:
        poses = poses @ _interpolate(edges[e], stamps)
    return Trajectory.from_poses(stamps, poses)
