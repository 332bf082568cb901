"""A recording's ground truth as the camera's pose T_world_cam, wherever the recording keeps it.

The first that applies:
1. `--groundtruth-frame PARENT[,CHILD]`: the TF chain PARENT -> CHILD (CHILD: the camera frame by default);
2. `--groundtruth-topic NAME` (`--groundtruth-frames PARENT,CHILD` when NAME is a tf topic), else the one pose
   topic named *groundtruth* / *ground_truth*: Odometry, PoseStamped, PoseWithCovarianceStamped, TransformStamped;
3. TF: a root frame `world` with a dynamic edge right under it (motion capture, e.g. TUM's `world -> kinect`):
   the chain world -> camera when that edge leads to the camera frame, else the one dynamic child of `world`.
   A `world` whose first edges are static (`world -> map` over a localisation's `map -> odom`) is not taken:
   a localisation is an estimate, not ground truth.
(A TUM folder's, or the sim's, groundtruth.txt is read by its own reader.)

The poses become the camera's like the odometry's do (datasets/extrinsics.py): a body frame linked to the
camera by a static TF chain is composed with it, the camera frame itself is taken as it is. A body the TF
tree does not link to the camera (TUM's `kinect`, a PoseStamped that names no frame) is taken as the camera,
as TUM's ground truth is calibrated to the colour camera's optical centre; the choice says so.
A TF chain is sampled at its dynamic edges' samples and at every image stamp it covers (tf2's interpolation).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from loss_slam_cli.datasets.extrinsics import body_to_camera
from loss_slam_cli.datasets.sequence import PoseStream
from loss_slam_cli.datasets.tf_tree import TfBuffer, TfError
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.trajectory import Trajectory

WORLD_FRAME = "world"
_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GroundTruth:
    trajectory: Trajectory  # T_world_cam of the camera optical frame
    source: str  # "tf world -> ... -> camera", "topic /groundtruth"
    camera: str  # how the poses became the camera's

    @property
    def label(self) -> str:
        return f"{self.source} ({self.camera})"


def parse_groundtruth_frame(text: str) -> tuple[str, str]:
    """PARENT or PARENT,CHILD (also PARENT->CHILD); CHILD "" = the camera frame. ValueError otherwise."""
    parts = [p.strip().lstrip("/") for p in text.replace("->", ",").split(",")]
    if len(parts) == 1:
        parts.append("")
    if len(parts) != 2 or not parts[0] or (text.count(",") + text.count("->") and not parts[1]):
        raise ValueError(f"expected PARENT or PARENT,CHILD (e.g. world or world,kinect), got {text!r}")
    return parts[0], parts[1]


def _untied(body: str, camera_frame: str) -> str:
    if not body:
        return "a PoseStamped names no frame: its poses are taken as the camera's"
    return f"{body} is not linked to the camera frame {camera_frame or '(unknown)'} in the TF tree: its poses are taken as the camera's"


def from_topic(stream: PoseStream, tf: TfBuffer | None, camera_frame: str) -> GroundTruth:
    """A pose topic's poses composed with T_body_cam (ValueError: a dynamic chain to the camera)."""
    body = stream.child_frame
    linked = bool(body and camera_frame and tf and tf.has_frame(body) and tf.has_frame(camera_frame)
                  and tf.connected(body, camera_frame))
    if linked and body != camera_frame and not tf.is_static(body, camera_frame):  # type: ignore[union-attr]
        raise ValueError(f"moves {body}, and the TF chain {tf.describe_chain(body, camera_frame)} to the camera "  # type: ignore[union-attr]
                         "is not static: name the chain with --groundtruth-frame PARENT instead")
    if linked or (body and body == camera_frame):
        T, how = body_to_camera(stream, tf, camera_frame, [])
    else:
        T, how = np.eye(4), _untied(body, camera_frame)
    trajectory = Trajectory.from_poses(stream.trajectory.timestamps, stream.trajectory.poses() @ T)
    return GroundTruth(trajectory, f"topic {stream.topic}", how)


def from_tf(tf: TfBuffer, parent: str, child: str, camera_frame: str, frame_stamps: np.ndarray) -> GroundTruth:
    """The TF chain parent -> child (-> the camera where linked); TfError / ValueError one line."""
    child = child or camera_frame
    if not child:
        raise ValueError("the images have no header frame_id (the camera frame): pass --camera-frame, or "
                         "--groundtruth-frame PARENT,CHILD")
    tf.chain(parent, child)  # TfError naming both frames and every frame of the tree
    if camera_frame and tf.has_frame(camera_frame) and tf.connected(parent, camera_frame):
        end, how = camera_frame, "the chain ends at the camera frame"
    else:
        end, how = child, _untied(child, camera_frame)
    chain = tf.describe_chain(parent, end)
    if tf.is_static(parent, end):
        raise ValueError(f"the TF chain {chain} is all static: it does not move")
    served = tf.lookup_where(parent, end, np.asarray(frame_stamps, dtype=float))[1]
    if not served.any():
        lo, hi = tf.span(parent, end)
        raise ValueError(f"the TF chain {chain} spans {lo:.6f}..{hi:.6f}, outside every image stamp "
                         f"({frame_stamps[0]:.6f}..{frame_stamps[-1]:.6f})")
    stamps = np.union1d(tf.sample_stamps(parent, end), np.asarray(frame_stamps, dtype=float)[served])
    poses, ok = tf.lookup_where(parent, end, stamps)
    return GroundTruth(Trajectory.from_poses(stamps[ok], poses[ok]), f"tf {chain}", how)


def automatic_tf_frames(tf: TfBuffer | None, camera_frame: str) -> tuple[str, str] | None:
    """(world, camera) or (world, its one moving child) where the tree has motion capture (module docstring)."""
    if not tf or not tf.has_frame(WORLD_FRAME) or tf.parent(WORLD_FRAME) is not None:
        return None
    moving = tf.dynamic_children(WORLD_FRAME)
    if not moving:
        return None
    if camera_frame and tf.has_frame(camera_frame) and tf.connected(WORLD_FRAME, camera_frame):
        below_world = tf.chain(WORLD_FRAME, camera_frame)[0][-2]  # the frame under world on the way up from the camera
        return (WORLD_FRAME, camera_frame) if below_world in moving else None
    return (WORLD_FRAME, moving[0]) if len(moving) == 1 else None


def choose_groundtruth(path: Path, groundtruth_frame: str, stream: PoseStream | None, tf: TfBuffer | None,
                       camera_frame: str, frame_stamps: np.ndarray) -> GroundTruth | None:
    """The recording's ground truth (module docstring), or None; one-line errors naming the file, topic and frames."""
    if groundtruth_frame:
        option = f"--groundtruth-frame {groundtruth_frame}"
        try:
            parent, child = parse_groundtruth_frame(groundtruth_frame)
        except ValueError as exc:
            raise UsageError(f"{option}: {exc}") from None
        if not tf:
            raise InputError(path, f"{option}: the recording has no /tf or /tf_static")
        try:
            return from_tf(tf, parent, child, camera_frame, frame_stamps)
        except (TfError, ValueError) as exc:
            raise InputError(path, f"{option}: topic /tf: {exc}") from None
    if stream is not None:
        try:
            return from_topic(stream, tf, camera_frame)
        except ValueError as exc:
            raise InputError(path, f"ground-truth topic {stream.topic}: {exc}") from None
    frames = automatic_tf_frames(tf, camera_frame)
    if frames is None:
        return None
    try:
        return from_tf(tf, *frames, camera_frame, frame_stamps)  # type: ignore[arg-type]
    except (TfError, ValueError) as exc:  # an automatic choice that does not serve: no ground truth, said once
        _log.warning(f"{path}: topic /tf: the motion-capture chain {frames[0]} -> {frames[1]} gives no ground truth: {exc}")
        return None
