"""An RGB-D sequence over any `MessageSource` (ROS1 bag, ROS2 bag, MCAP file).

Opening indexes the stamps of the RGB and depth topics (12 bytes of each message, no pixels),
pairs them one-to-one by nearest header stamp within `sync_tolerance`, reads the intrinsics and
the (small) pose streams, and decodes the first frame to check it. `seq[i]` fetches two messages.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.datasets.intrinsics import GIVEN_INTRINSICS, intrinsics_from_values
from loss_slam_cli.datasets.message_source import MessageIndex, MessageSource, StampIndexer
from loss_slam_cli.datasets.depth_registration import DepthRegistration
from loss_slam_cli.datasets.ros_messages import (
    CAMERA_INFO,
    POSE_TYPES,
    TF_MESSAGE,
    TRANSFORM_STAMPED,
    MessageError,
    camera_matrix,
    distortion,
    decode_depth,
    decode_pose,
    decode_rgb,
    header_frame,
    header_stamp,
    nanoseconds_to_seconds,
    pose_covariance,
    pose_child_frame,
    tf_transforms,
)
from loss_slam_cli.datasets.sequence import IndexedSequence, PoseStream, Stream
from loss_slam_cli.datasets.tf_tree import TfBuffer
from loss_slam_cli.datasets.undistort import Undistorter
from loss_slam_cli.datasets.sync import associate_one_to_one, poses_at
from loss_slam_cli.datasets.topic_selection import TopicChoice, choose_topics
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.frame import Frame
from loss_slam_cli.trajectory import Trajectory


def _frames_option(text: str, option: str) -> tuple[str, str]:
    parts = [p.strip().lstrip("/") for p in text.replace("->", ",").split(",")]
    if len(parts) != 2 or not all(parts):
        raise UsageError(f"{option} {text!r}: expected PARENT,CHILD (e.g. odom,base_link)")
    return parts[0], parts[1]


REGISTERED_OFFSET, REGISTERED_ANGLE = 0.005, 0.5  # m, deg: frames closer than this count as one camera


def _header_frame(msg: Any) -> str:
    try:
        return header_frame(msg) if msg is not None else ""
    except AttributeError:
        return ""


def _frame_id(msg: Any) -> str:
    try:
        return f"frame_id {header_frame(msg) or '(empty)'}"
    except AttributeError:
        return "frame_id ?"


class RosSequence(IndexedSequence):
    """Frames from the RGB and depth topics of a recording of ROS messages."""

    _undistort: Undistorter | None = None
    _groundtruth_on_tf = False
    _registration: DepthRegistration | None = None
    _depth_frames = ("", "")

    def __init__(self, source: MessageSource, cfg: DatasetConfig | None = None):
        super().__init__(source.path)
        self.source = source
        self.format = source.format
        cfg = cfg or DatasetConfig()
        try:
            self._open(cfg)
        except BaseException:
            source.close()
            raise

    def _open(self, cfg: DatasetConfig) -> None:
        source = self.source
        self.topics: TopicChoice = choose_topics(source, cfg)
        rgb, depth = self.topics.rgb, self.topics.depth
        tf_topics = {n for n, t in source.topics.items() if t.msgtype == TF_MESSAGE}
        pose_topics = {t for t in (self.topics.groundtruth, self.topics.odometry) if t is not None} | tf_topics
        pose_topics |= {n for n, t in source.topics.items() if t.msgtype in POSE_TYPES}
        info_topic = self.topics.camera_info
        # One pass over every topic used: images are indexed, the small messages kept raw.
        indexers = {t: StampIndexer(source, t) for t in (rgb, depth)}
        pose_messages: dict[str, list[tuple[int, bytes]]] = {t: [] for t in pose_topics}
        first_info: bytes | None = None
        wanted = {rgb, depth, *pose_topics} | ({info_topic} if info_topic else set())
        for topic, log_ns, raw in source.raw_messages(sorted(wanted)):
            if topic in indexers:
                indexers[topic].add(log_ns, raw)
            if topic in pose_messages:
                pose_messages[topic].append((log_ns, bytes(raw)))
            if topic == info_topic and first_info is None:
                first_info = bytes(raw)
        self._rgb: MessageIndex = indexers[rgb].build()
        self._depth: MessageIndex = indexers[depth].build()
        if len(self._rgb.stamps) == 0 or len(self._depth.stamps) == 0:
            empty = rgb if len(self._rgb.stamps) == 0 else depth
            raise source.error(empty, "has no messages")
        pairs = associate_one_to_one(self._rgb.stamps, self._depth.stamps, cfg.sync_tolerance)
        if len(pairs) == 0:
            raise InputError(
                source.path,
                f"no {rgb} image has a {depth} image within {cfg.sync_tolerance} s "
                f"(RGB stamps {self._rgb.stamps[0]:.6f}..{self._rgb.stamps[-1]:.6f}, "
                f"depth {self._depth.stamps[0]:.6f}..{self._depth.stamps[-1]:.6f}; see --sync-tolerance)",
            )
        self._pairs = pairs
        self._tolerance = cfg.sync_tolerance
        self._stamps = self._rgb.stamps[pairs[:, 0]]
        self._K, self.intrinsics_source = self._intrinsics(cfg, first_info)
        self._units_per_metre = cfg.depth_scale or None
        self._max_depth = cfg.max_depth
        self.tf = self._tf_buffer({t: pose_messages[t] for t in sorted(tf_topics)})
        self.pose_streams = self._pose_streams({t: pose_messages[t] for t in sorted(pose_topics - tf_topics)})
        gt, odo = self.topics.groundtruth, self.topics.odometry
        gt_stream = self._pose_stream(gt, pose_messages.get(gt, []), cfg.groundtruth_frames, "groundtruth")
        self.odometry_stream_name = odo or ""
        if odo in tf_topics and not cfg.odometry_frames:
            odo = None  # a tf topic as odometry: the TF chain odom -> camera (odometry/tf_chain.py)
            self.odometry_stream_name = ""
        self._odometry = self._pose_stream(odo, pose_messages.get(odo, []), cfg.odometry_frames, "odometry")
        self._frame_odometry = (
            poses_at(self._odometry.trajectory, self._stamps, cfg.sync_tolerance) if self._odometry is not None else None
        )
        first_rgb = source.first_message(rgb)
        self.camera_frame = cfg.camera_frame or (header_frame(first_rgb) if first_rgb is not None else "")
        self._set_groundtruth(cfg, gt_stream)
        first_depth = source.first_message(depth)
        self._depth_frames = (_header_frame(first_rgb), _header_frame(first_depth))
        self._registration = self._depth_registration(*self._depth_frames, float(self._stamps[0]))
        first = self._load(0)
        self._size = (first.rgb.shape[1], first.rgb.shape[0])

    def _set_groundtruth(self, cfg: DatasetConfig, stream: PoseStream | None) -> None:
        """The camera's ground-truth poses: a TF chain or a pose topic (datasets/groundtruth.py)."""
        from loss_slam_cli.datasets.groundtruth import choose_groundtruth

        if cfg.groundtruth_frame and cfg.groundtruth_topic:
            raise UsageError(f"{self.source.path}: --groundtruth-frame {cfg.groundtruth_frame} and --groundtruth-topic "
                             f"{cfg.groundtruth_topic}: give one source of ground truth")
        choice = choose_groundtruth(self.source.path, cfg.groundtruth_frame, stream, self.tf, self.camera_frame, self._stamps)
        self._groundtruth = choice.trajectory if choice is not None else None
        self.groundtruth_source = choice.label if choice is not None else ""
        self._groundtruth_on_tf = choice is not None and choice.source.startswith("tf ")

    @property
    def odometry(self) -> Trajectory | None:
        return self._odometry.trajectory if self._odometry is not None else None

    @property
    def odometry_stream(self) -> PoseStream | None:
        return self._odometry

    def _pose_streams(self, messages: dict[str, list[tuple[int, bytes]]]) -> dict[str, PoseStream]:
        """Every pose topic (for `--odometry topic:NAME`); one that does not decode is left out here and
        reported where it is used (the chosen odometry and ground-truth topics are read strictly)."""
        out = {}
        for topic, raws in messages.items():
            try:
                stream = self._pose_stream(topic, raws, "", "pose") if raws else None
            except InputError:
                stream = None
            if stream is not None:
                out[topic] = stream
        return out

    def _tf_buffer(self, messages: dict[str, list[tuple[int, bytes]]]) -> TfBuffer:
        """All transforms of the tf topics; a topic named *tf_static* holds static ones."""
        buffer = TfBuffer()
        for topic, raws in messages.items():
            static = "tf_static" in topic
            try:
                for log_ns, raw in raws:
                    for parent, child, transform in tf_transforms(self.source.decode(topic, raw)):
                        t, q = decode_pose(transform, TRANSFORM_STAMPED)
                        stamp = header_stamp(transform)
                        buffer.add(parent, child, nanoseconds_to_seconds(log_ns) if stamp is None else stamp, t, q, static)
            except (MessageError, AttributeError) as exc:
                raise self.source.error(topic, str(exc)) from None
        return buffer

    def _intrinsics(self, cfg: DatasetConfig, first_info: bytes | None) -> tuple[np.ndarray, str]:
        topic = self.topics.camera_info
        if cfg.intrinsics and (topic is None or first_info is None):
            return intrinsics_from_values(cfg.intrinsics), GIVEN_INTRINSICS
        if topic is None:
            raise InputError(
                self.source.path, f"no sensor_msgs/CameraInfo topic for {self.topics.rgb}; pass --intrinsics fx,fy,cx,cy"
            )
        if first_info is None:
            raise self.source.error(topic, "has no messages; pass --intrinsics fx,fy,cx,cy")
        try:
            info = self.source.decode(topic, first_info)
            model, coeffs = distortion(info)
            K, where = (intrinsics_from_values(cfg.intrinsics), GIVEN_INTRINSICS) if cfg.intrinsics else (camera_matrix(info), topic)
            if np.any(coeffs != 0):
                self._undistort = Undistorter(model, coeffs, K, int(info.width), int(info.height))
            return K, where
        except (MessageError, AttributeError, ValueError) as exc:
            frame = getattr(getattr(info, "header", None), "frame_id", "?") if "info" in locals() else "?"
            raise self.source.error(topic, f"frame_id {frame}: {exc}") from None

    def _pose_stream(self, topic: str | None, messages: list[tuple[int, bytes]], frames: str, role: str) -> PoseStream | None:
        """All poses of an Odometry / PoseStamped / ... topic, or of one parent->child pair of a tf topic."""
        if topic is None:
            return None
        source = self.source
        msgtype = source.topics[topic].msgtype
        stamps: list[float] = []
        positions: list[list[float]] = []
        quaternions: list[list[float]] = []
        option = f"--{role}-frames"
        wanted = _frames_option(frames, option) if frames else None
        seen: set[tuple[str, str]] = set()
        covariances: list[list[float] | None] = []
        names: list[tuple[str, str]] = []

        def add(stamped: Any, pose_type: str, log_ns: int) -> None:
            t, q = decode_pose(stamped, pose_type)
            stamp = header_stamp(stamped)
            stamps.append(nanoseconds_to_seconds(log_ns) if stamp is None else stamp)
            positions.append(t)
            quaternions.append(q)
            covariances.append(pose_covariance(stamped, pose_type))
            names.append((header_frame(stamped), pose_child_frame(stamped, pose_type)))

        try:
            for log_ns, raw in messages:
                msg = source.decode(topic, raw)
                if msgtype != TF_MESSAGE:
                    add(msg, msgtype, log_ns)
                    continue
                for parent, child, transform in tf_transforms(msg):
                    seen.add((parent, child))
                    if (parent, child) == wanted:
                        add(transform, TRANSFORM_STAMPED, log_ns)
        except (MessageError, AttributeError) as exc:
            raise source.error(topic, str(exc)) from None
        if msgtype == TF_MESSAGE and wanted is None:
            pairs = "  ".join(f"{option} {p},{c}" for p, c in sorted(seen)) or "(it holds no transforms)"
            raise UsageError(f"{source.path}: {topic} is a tf topic, choose a transform: {pairs}")
        if not stamps:
            held = ", ".join(f"{p},{c}" for p, c in sorted(seen))
            raise source.error(topic, f"no {wanted[0]},{wanted[1]} transform (it has: {held})" if wanted else "has no messages")
        order = np.argsort(np.array(stamps), kind="stable")
        trajectory = Trajectory(np.array(stamps)[order], np.array(positions)[order], np.array(quaternions)[order])
        covariance = None
        if all(c is not None for c in covariances) and any(np.any(c) for c in covariances):
            covariance = np.array(covariances, dtype=float)[order]
        parent, child = names[-1]
        return PoseStream(topic, msgtype if msgtype != TF_MESSAGE else TRANSFORM_STAMPED, trajectory, parent, child, covariance)

    def __len__(self) -> int:
        return len(self._stamps)

    def _load(self, index: int) -> Frame:
        i, j = self._pairs[index]
        rgb_topic, depth_topic = self.topics.rgb, self.topics.depth
        source = self.source
        rgb_msg = source.message_at(rgb_topic, int(self._rgb.log_ns[i]), int(self._rgb.ordinal[i]))
        depth_msg = source.message_at(depth_topic, int(self._depth.log_ns[j]), int(self._depth.ordinal[j]))
        where = f"frame {index}, stamp {self._rgb.stamps[i]:.6f}"
        try:
            rgb = decode_rgb(rgb_msg, source.topics[rgb_topic].msgtype)
        except (MessageError, AttributeError) as exc:
            raise source.error(rgb_topic, f"{exc} ({where}, {_frame_id(rgb_msg)})") from None
        try:
            depth = decode_depth(depth_msg, source.topics[depth_topic].msgtype, self._units_per_metre)
        except (MessageError, AttributeError) as exc:
            raise source.error(depth_topic, f"{exc} ({where}, {_frame_id(depth_msg)})") from None
        if self._registration is not None:
            depth = self._registration(depth, (rgb.shape[1], rgb.shape[0]))
        elif depth.shape != rgb.shape[:2]:
            raise InputError(
                source.path,
                f"depth topic {depth_topic} ({_frame_id(depth_msg)}) is {depth.shape[1]}x{depth.shape[0]} but RGB "
                f"topic {rgb_topic} ({_frame_id(rgb_msg)}) is {rgb.shape[1]}x{rgb.shape[0]}: the depth is not "
                f"registered to the colour camera, and registering it needs {self._registration_needs()} (or "
                "record the driver's registered depth, e.g. /camera/aligned_depth_to_color/image_raw or depth_registered)",
            )
        if self._undistort is not None:  # registered depth is already in the undistorted colour camera
            rgb = self._undistort.rgb(rgb)
            depth = depth if self._registration is not None else self._undistort.depth(depth)
        return self._frame(index, rgb, depth)

    def _registration_needs(self) -> str:
        rgb_frame, depth_frame = self._depth_frames
        if rgb_frame == depth_frame:
            return f"the depth in its own frame (both images say frame {rgb_frame or '(empty)'})"
        return (f"the static TF between frames {depth_frame} and {rgb_frame} (on /tf_static) and the depth camera's "
                f"CameraInfo (frame_id {depth_frame})")

    def _depth_registration(self, rgb_frame: str, depth_frame: str, stamp: float) -> DepthRegistration | None:
        """Depth in another optical frame than colour, the two apart in the TF tree: registered to the colour
        camera (datasets/depth_registration.py) with T_color_depth from TF and K from the depth's CameraInfo;
        a one-line error saying what is missing where one of them is not there."""
        if rgb_frame == depth_frame or not rgb_frame or not depth_frame:
            return None
        tf = self.tf
        where = (f"depth topic {self.topics.depth} (frame {depth_frame}) is not registered to the colour topic "
                 f"{self.topics.rgb} (frame {rgb_frame})")
        info_topic, info = self._depth_camera_info(depth_frame)
        linked = bool(tf) and tf.has_frame(rgb_frame) and tf.has_frame(depth_frame) and tf.connected(rgb_frame, depth_frame)
        if not linked:
            if info is not None and not np.allclose(self._depth_intrinsics(info_topic, info)[0], self._K, rtol=1e-6, atol=1e-6):
                raise InputError(self.source.path, f"{where}: its CameraInfo {info_topic} has another K than the colour's, "
                                 f"and no TF links frame {depth_frame} to {rgb_frame}: registering it needs T_color_depth on /tf_static")
            return None  # nothing says the two differ: taken as registered
        if not tf.is_static(rgb_frame, depth_frame):
            raise InputError(self.source.path, f"{where}: the TF chain {tf.describe_chain(rgb_frame, depth_frame)} is not "
                             "static, and registration needs the fixed T_color_depth of one rig")
        T = tf.lookup(rgb_frame, depth_frame, stamp)
        angle = float(np.degrees(np.arccos(np.clip((np.trace(T[:3, :3]) - 1) / 2, -1.0, 1.0))))
        offset = float(np.linalg.norm(T[:3, 3]))
        if offset <= REGISTERED_OFFSET and angle <= REGISTERED_ANGLE:
            return None
        apart = f"the TF tree puts them {offset * 100:.1f} cm / {angle:.1f} deg apart"
        if info is None:
            raise InputError(self.source.path, f"{where}: {apart}, and registering it needs the depth camera's intrinsics: "
                             f"no sensor_msgs/CameraInfo with frame_id {depth_frame} (CameraInfo topics: "
                             f"{', '.join(self._camera_info_topics()) or 'none'}); or record the driver's registered "
                             "depth (depth_registered, aligned_depth_to_color)")
        K, undistort = self._depth_intrinsics(info_topic, info)
        what = f"registered to colour ({depth_frame} -> {rgb_frame}, {apart}; K from {info_topic})"
        return DepthRegistration(K, T, self._K, what, undistort)

    def _depth_intrinsics(self, topic: str, info: Any) -> tuple[np.ndarray, Undistorter | None]:
        """The depth camera's K, and the undistortion of its own images where its CameraInfo has a distortion."""
        try:
            K, (model, coeffs) = camera_matrix(info), distortion(info)
            undistort = Undistorter(model, coeffs, K, int(info.width), int(info.height)) if np.any(coeffs != 0) else None
        except (MessageError, AttributeError, ValueError) as exc:
            raise self.source.error(topic, f"frame_id {_header_frame(info)}: {exc}") from None
        return K, undistort

    def _camera_info_topics(self) -> list[str]:
        return sorted(n for n, t in self.source.topics.items() if t.msgtype == CAMERA_INFO)

    def _depth_camera_info(self, depth_frame: str) -> tuple[str, Any | None]:
        """The first CameraInfo topic whose messages carry the depth's frame_id, and its first message."""
        for topic in self._camera_info_topics():
            msg = self.source.first_message(topic)
            if msg is not None and _header_frame(msg) == depth_frame:
                return topic, msg
        return "", None

    @property
    def depth_registration(self) -> str:
        """How depth is aligned to colour, for `info`: "" where it is the colour camera's already."""
        return self._registration.description if self._registration is not None else ""

    def streams(self) -> list[Stream]:
        roles: dict[str, list[str]] = {}
        for role in ("rgb", "depth", "camera_info", "odometry", "groundtruth"):
            topic = getattr(self.topics, role)
            if topic is not None:
                roles.setdefault(topic, []).append(role)
        if self._groundtruth_on_tf:
            for name, info in self.source.topics.items():
                if info.msgtype == TF_MESSAGE:
                    roles.setdefault(name, []).append("groundtruth")
        return [Stream(n, t.msgtype, t.count, "+".join(roles.get(n, []))) for n, t in sorted(self.source.topics.items())]

    def sync_summary(self) -> dict[str, Any]:
        return {
            "rgb": len(self._rgb.stamps),
            "depth": len(self._depth.stamps),
            "pairs": len(self),
            "tolerance_s": self._tolerance,
        }

    def close(self) -> None:
        self.source.close()
