"""Which topics of a recording hold RGB, depth, intrinsics, odometry and ground truth.

Topics named in the config (`--rgb-topic` ...) are taken as given and checked; the others are
recognised by message type (and, for images, by the encoding of their first message). When a
choice is ambiguous the error lists the candidates as ready-to-paste options.
"""

from __future__ import annotations

from dataclasses import dataclass

from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.datasets.message_source import MessageSource
from loss_slam_cli.datasets.ros_messages import (
    CAMERA_INFO,
    IMAGE_TYPES,
    ODOMETRY,
    POSE_TYPES,
    TF_MESSAGE,
    MessageError,
    image_kind,
)
from loss_slam_cli.errors import InputError, UsageError

GROUNDTRUTH_NAMES = ("groundtruth", "ground_truth")


@dataclass(frozen=True)
class TopicChoice:
    rgb: str
    depth: str
    camera_info: str | None
    odometry: str | None
    groundtruth: str | None


def _option(role: str) -> str:
    return "--" + role.replace("_", "-") + "-topic"


def _listing(source: MessageSource, names: list[str]) -> str:
    return ", ".join(f"{n} ({source.topics[n].msgtype})" for n in names) or "none"


def _explicit(source: MessageSource, role: str, topic: str, types: tuple[str, ...]) -> str:
    info = source.topics.get(topic)
    if info is None:
        fitting = [n for n, t in source.topics.items() if t.msgtype in types]
        raise UsageError(
            f"{source.path}: {_option(role)} {topic}: no such topic; topics of a fitting type: {_listing(source, fitting)}"
        )
    if info.msgtype not in types:
        raise UsageError(
            f"{source.path}: {_option(role)} {topic} has type {info.msgtype}, expected {' or '.join(types)}"
        )
    return topic


def _shared_namespace(a: str, b: str) -> int:
    """Number of leading topic-name components two topics share."""
    n = 0
    for x, y in zip(a.strip("/").split("/")[:-1], b.strip("/").split("/")[:-1]):
        if x != y:
            break
        n += 1
    return n


def _pick(source: MessageSource, role: str, what: str, candidates: list[str], near: str | None = None) -> str | None:
    """The single candidate; several: the unique one sharing most of `near`'s namespace, else ask."""
    if len(candidates) <= 1:
        return candidates[0] if candidates else None
    if near is not None:
        score = {c: _shared_namespace(c, near) for c in candidates}
        best = max(score.values())
        closest = [c for c in candidates if score[c] == best]
        if len(closest) == 1:
            return closest[0]
        candidates = closest
    options = "  ".join(f"{_option(role)} {c}" for c in sorted(candidates))
    raise UsageError(f"{source.path}: {len(candidates)} {what} topics, choose one: {options}")


def _image_kinds(source: MessageSource) -> dict[str, str | None]:
    """rgb | depth | None per image topic, from its first message's encoding."""
    kinds: dict[str, str | None] = {}
    for name, info in source.topics.items():
        if info.msgtype not in IMAGE_TYPES or info.count == 0:
            continue
        try:
            msg = source.first_message(name)
        except InputError:
            msg = None  # undecodable here; reported if the user picks it
        if msg is None:
            continue
        try:
            kinds[name] = image_kind(msg, info.msgtype)
        except (MessageError, AttributeError):
            kinds[name] = None
    return kinds


def choose_topics(source: MessageSource, cfg: DatasetConfig) -> TopicChoice:
    kinds = _image_kinds(source) if not (cfg.rgb_topic and cfg.depth_topic) else {}
    if cfg.rgb_topic:
        rgb = _explicit(source, "rgb", cfg.rgb_topic, IMAGE_TYPES)
    else:
        found = sorted(n for n, k in kinds.items() if k == "rgb" and "depth" not in n.lower())
        rgb = _pick(source, "rgb", "RGB image", found)
        if rgb is None:
            images = sorted(n for n, t in source.topics.items() if t.msgtype in IMAGE_TYPES)
            if not images:
                raise InputError(
                    source.path,
                    "no image topics, so no RGB-D frames to read (it holds "
                    f"{_listing(source, sorted(source.topics))})",
                )
            raise InputError(
                source.path,
                "no RGB image topic (sensor_msgs/Image rgb8/bgr8/mono8 or a JPEG/PNG CompressedImage) among "
                f"its image topics {_listing(source, images)}; choose one with --rgb-topic",
            )
    if cfg.depth_topic:
        depth = _explicit(source, "depth", cfg.depth_topic, IMAGE_TYPES)
    else:
        found = sorted(n for n, k in kinds.items() if k == "depth")
        if not found:  # a depth-named topic with an unreadable encoding: let it fail with its encoding
            found = sorted(n for n in kinds if "depth" in n.lower() and n != rgb)
        depth = _pick(source, "depth", "depth image", found, near=rgb)
        if depth is None:
            raise InputError(
                source.path,
                "no depth image topic (sensor_msgs/Image 16UC1/32FC1 or compressedDepth) among its image topics "
                f"{_listing(source, sorted(n for n, t in source.topics.items() if t.msgtype in IMAGE_TYPES))}",
            )
    if cfg.camera_info_topic:
        camera_info = _explicit(source, "camera_info", cfg.camera_info_topic, (CAMERA_INFO,))
    elif cfg.intrinsics:
        camera_info = None
    else:
        found = sorted(n for n, t in source.topics.items() if t.msgtype == CAMERA_INFO)
        camera_info = _pick(source, "camera_info", "CameraInfo", found, near=rgb)
    pose_types = (*POSE_TYPES, TF_MESSAGE)
    if cfg.groundtruth_topic:
        groundtruth = _explicit(source, "groundtruth", cfg.groundtruth_topic, pose_types)
    else:
        found = sorted(
            n
            for n, t in source.topics.items()
            if t.msgtype in POSE_TYPES and any(g in n.lower() for g in GROUNDTRUTH_NAMES)
        )
        groundtruth = _pick(source, "groundtruth", "ground-truth", found)
    if cfg.odometry_topic:
        odometry = _explicit(source, "odometry", cfg.odometry_topic, pose_types)
    else:
        found = sorted(n for n, t in source.topics.items() if t.msgtype == ODOMETRY and n != groundtruth)
        odometry = _pick(source, "odometry", "nav_msgs/Odometry", found)
    return TopicChoice(rgb, depth, camera_info, odometry, groundtruth)
