"""Which odometry a run uses, and its poses at the keyframes: the one entry the pipeline calls.

`--odometry dataset` (the default) picks, in this order, the first source the recording has:
1. `topic:NAME` when `--odometry-topic` names a pose topic;
2. `tf`: the TF chain odom_frame -> camera frame (odometry/tf_chain.py);
3. `topic:NAME`: the recording's nav_msgs/Odometry topic, composed with the extrinsics (odometry/pose_topic.py);
4. `file`: the dataset's own odometry file (TUM odometry.txt);
5. `rgbd`: the built-in RGB-D visual odometry over every frame (odometry/rgbd.py).
`--odometry tf | topic:NAME | rgbd | noisy-gt:M[:SEED] | FILE` forces one. `check_odometry_available`
makes the same choice from the open sequence's index alone (no frame decoded), so a run fails in
seconds, not after its front end.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from loss_slam_cli.config import DatasetConfig, SlamConfig
from loss_slam_cli.datasets.extrinsics import body_to_camera
from loss_slam_cli.datasets.sequence import PoseStream, Sequence
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.keyframe_odometry import KeyframeOdometry
from loss_slam_cli.odometry.keyframes import OdometrySpec, keyframe_odometry, odometry_at_keyframes, parse_odometry_spec
from loss_slam_cli.odometry.pose_topic import covariance_sigmas
from loss_slam_cli.odometry.tf_chain import tf_chain_available, tf_chain_poses

Notice = Callable[[str], None]


@dataclass(frozen=True)
class Choice:
    spec: OdometrySpec
    stream: PoseStream | None = None
    T_body_cam: np.ndarray | None = None
    extrinsics_source: str = ""
    why: str = ""  # for the notice line

    @property
    def label(self) -> str:
        return "file" if self.spec.kind == "dataset" else self.spec.label


def _topic_choice(sequence: Sequence, stream: PoseStream, dataset: DatasetConfig) -> Choice:
    try:
        T, where = body_to_camera(stream, sequence.tf, sequence.camera_frame, dataset.extrinsics)
    except ValueError as exc:
        raise InputError(sequence.path, str(exc)) from None
    return Choice(OdometrySpec("topic", topic=stream.topic), stream, T, where, f"extrinsics from {where}")


def _tf_choice(sequence: Sequence, dataset: DatasetConfig) -> Choice:
    tf = sequence.tf
    assert tf is not None
    return Choice(OdometrySpec("tf"), why=f"chain {tf.describe_chain(dataset.odom_frame, sequence.camera_frame)}")


def choose_odometry(sequence: Sequence, dataset: DatasetConfig, slam: SlamConfig) -> Choice:
    """The source a run will use (module docstring); one-line errors for a forced source it cannot use."""
    spec = parse_odometry_spec(slam.odometry, slam.seed)
    stream = getattr(sequence, "odometry_stream", None)
    if spec.kind == "dataset":
        if dataset.odometry_topic and stream is not None:
            return _topic_choice(sequence, stream, dataset)
        problem = tf_chain_available(sequence.tf, dataset.odom_frame, sequence.camera_frame)
        if problem is None:
            return _tf_choice(sequence, dataset)
        if sequence.tf and dataset.odom_frame != DatasetConfig().odom_frame:  # named: not in the tree is an error
            raise InputError(sequence.path, f"--odom-frame {dataset.odom_frame}: {problem}")
        if sequence.tf and sequence.tf.has_frame(dataset.odom_frame) and stream is None:
            raise InputError(sequence.path, f"topic /tf: odometry frame {dataset.odom_frame} is there but {problem}")
        if stream is not None:
            return _topic_choice(sequence, stream, dataset)
        if sequence.odometry is not None:
            return Choice(spec, why="the dataset's own odometry")
        return Choice(OdometrySpec("rgbd"), why="the recording has no odometry of its own")
    if spec.kind == "tf":
        problem = tf_chain_available(sequence.tf, dataset.odom_frame, sequence.camera_frame)
        if problem:
            raise InputError(sequence.path, f"--odometry tf: {problem}")
        return _tf_choice(sequence, dataset)
    if spec.kind == "topic":
        found = sequence.pose_streams.get(spec.topic)
        if found is None:
            known = ", ".join(sorted(sequence.pose_streams)) or "none"
            raise UsageError(f"{sequence.path}: --odometry {spec.label}: no such pose topic (pose topics: {known})")
        return _topic_choice(sequence, found, dataset)
    if spec.kind == "noisy-gt" and sequence.groundtruth is None:
        raise UsageError(f"--odometry {spec.label}: {sequence.path} has no ground truth to perturb")
    return Choice(spec)


def check_odometry_available(sequence: Sequence, dataset: DatasetConfig, slam: SlamConfig) -> str:
    """The label of the source a run will use; raises the one-line error it would raise, before any long work."""
    return choose_odometry(sequence, dataset, slam).label


def _no_coverage(sequence: Sequence, what: str, stamps: np.ndarray, span: tuple[float, float]) -> InputError:
    return InputError(
        sequence.path,
        f"{what}: no keyframe stamp lies inside its time span {span[0]:.6f}..{span[1]:.6f} "
        f"(keyframes {stamps[0]:.6f}..{stamps[-1]:.6f})",
    )


def _tf_odometry(sequence: Sequence, stamps: np.ndarray, dataset: DatasetConfig, slam: SlamConfig) -> KeyframeOdometry:
    tf = sequence.tf
    assert tf is not None
    chain = tf.describe_chain(dataset.odom_frame, sequence.camera_frame)
    poses, valid = tf_chain_poses(tf, dataset.odom_frame, sequence.camera_frame, stamps)
    if not valid.any():
        raise _no_coverage(sequence, f"topic /tf: TF chain {chain}", stamps, tf.span(dataset.odom_frame, sequence.camera_frame))
    return KeyframeOdometry(stamps, poses, valid, slam.odometry_sigma_rotation, slam.odometry_sigma_translation, "tf",
                            {"chain": chain, "camera_frame": sequence.camera_frame})


def _topic_odometry(sequence: Sequence, choice: Choice, stamps: np.ndarray, slam: SlamConfig) -> KeyframeOdometry:
    stream = choice.stream
    assert stream is not None and choice.T_body_cam is not None
    body, valid = odometry_at_keyframes(stream.trajectory, stamps, slam.odometry_max_gap)
    if not valid.any():
        ts = stream.trajectory.timestamps
        raise _no_coverage(sequence, f"topic {stream.topic}", stamps, (float(ts[0]), float(ts[-1])))
    sigmas = covariance_sigmas(stream, stamps[valid])
    sigma_r, sigma_t = sigmas if sigmas else (slam.odometry_sigma_rotation, slam.odometry_sigma_translation)
    details = {"topic": stream.topic, "type": stream.msgtype, "moves": stream.child_frame or "(unnamed)",
               "extrinsics": choice.extrinsics_source, "noise": "message covariances" if sigmas else "[slam] sigmas"}
    return KeyframeOdometry(stamps, body @ choice.T_body_cam, valid, sigma_r, sigma_t, choice.label, details)


def _rgbd_odometry(sequence: Sequence, stamps: np.ndarray, dataset: DatasetConfig, slam: SlamConfig,
                   notice: Notice | None) -> KeyframeOdometry:
    from loss_slam_cli.odometry.rgbd import RgbdOdometry, VoParams
    from loss_slam_cli.odometry.rgbd_noise import keyframe_step_covariance, step_sigmas

    frame_stamps = sequence.timestamps
    tol = dataset.sync_tolerance
    inside = np.flatnonzero((frame_stamps >= stamps[0] - tol) & (frame_stamps <= stamps[-1] + tol))
    if len(inside) < 2:
        raise InputError(sequence.path, f"rgbd odometry: fewer than 2 frames between the keyframes {stamps[0]:.6f}..{stamps[-1]:.6f}")
    params = VoParams(max_depth=dataset.max_depth)
    if notice:
        notice(f"rgbd odometry over {len(inside)} frames ({sequence.path})")

    def frames():
        for i in inside:
            f = sequence[int(i)]
            yield f.timestamp, f.rgb, f.depth

    result = RgbdOdometry(sequence.K, params).run(frames())
    poses, valid = odometry_at_keyframes(result.trajectory, stamps, slam.odometry_max_gap)
    covariance = keyframe_step_covariance(result.fallback_frames, result.trajectory.timestamps, stamps,
                                          params.fallback_inflation)
    sigma_r, sigma_t = step_sigmas(covariance)
    details = {"frames": result.frames, "fallbacks": result.fallbacks, "seconds": result.seconds,
               "frames_per_second": result.frames / result.seconds if result.seconds > 0 else None,
               "noise": "6x6 keyframe-step covariance, measured (odometry/rgbd_noise.py)"}
    return KeyframeOdometry(stamps, poses, valid, sigma_r, sigma_t, "rgbd", details, covariance)


def resolve_keyframe_odometry(sequence: Sequence, keyframe_stamps: np.ndarray, dataset: DatasetConfig,
                              slam: SlamConfig, notice: Notice | None = None) -> KeyframeOdometry:
    """The chosen source's poses T_odom_cam at the keyframe stamps (module docstring)."""
    stamps = np.asarray(keyframe_stamps, dtype=float)
    choice = choose_odometry(sequence, dataset, slam)
    if notice:
        notice(f"odometry: {choice.label}" + (f" ({choice.why})" if choice.why else ""))
    kind = choice.spec.kind
    if kind == "tf":
        return _tf_odometry(sequence, stamps, dataset, slam)
    if kind == "topic":
        return _topic_odometry(sequence, choice, stamps, slam)
    if kind == "rgbd":
        return _rgbd_odometry(sequence, stamps, dataset, slam, notice)
    odometry = keyframe_odometry(
        choice.spec, stamps, dataset_odometry=sequence.odometry, groundtruth=sequence.groundtruth,
        sigma_rotation=slam.odometry_sigma_rotation, sigma_translation=slam.odometry_sigma_translation,
        noisy_gt_base_std=slam.noisy_gt_base_std, max_gap=slam.odometry_max_gap, dataset_name=str(sequence.path),
    )
    odometry.label = choice.label
    return odometry
