"""Built-in RGB-D visual odometry: OpenCV's `cv2.Odometry` (RGB_DEPTH: photometric + ICP), every frame.

Each frame is registered to a reference frame (the last frame that became one) rather than to its
predecessor, so the small errors of small baselines do not add up frame after frame; the reference
moves on once the camera is `ref_translation` m or `ref_rotation` rad away from it, or after
`ref_frames` frames. A registration that fails (no convergence) or is implausible (faster than
`max_speed` m/s or `max_turn` rad/s) is replaced by a constant-velocity step (the last accepted
velocity times the frame interval) and the current frame becomes the reference; such frames are counted.

Noise model (docs/odometry.md): per frame, translation `frame_sigma_translation` m and rotation
`frame_sigma_rotation` rad per axis, independent from frame to frame, so a keyframe step over n frames
has sqrt(n) times that; a fallback frame counts `fallback_inflation` times (its variance).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from loss_slam_cli.trajectory import Trajectory
from loss_slam_cli.transforms import invert


@dataclass(frozen=True)
class VoParams:
    max_depth: float = 10.0  # m; farther depth is not used
    ref_translation: float = 0.05  # m from the reference frame before a new one is taken
    ref_rotation: float = 0.05  # rad
    ref_frames: int = 3
    depth_smoothing: float = 6.0  # px, Gaussian over the valid depth before registration; 0 = none
    max_speed: float = 3.0  # m/s; faster is a failed registration
    max_turn: float = 3.0  # rad/s
    frame_sigma_translation: float = 0.0015  # m per frame and axis
    frame_sigma_rotation: float = 0.001  # rad per frame and axis
    fallback_inflation: float = 25.0  # variance factor of a constant-velocity frame


@dataclass
class VoResult:
    trajectory: Trajectory  # T_start_cam: the camera relative to `start` (the identity by default)
    frames: int
    fallbacks: int
    fallback_frames: list[int]
    seconds: float


def smooth_depth(depth: np.ndarray, sigma: float) -> np.ndarray:
    """float32 depth (0 = none) smoothed by a Gaussian of `sigma` px normalised over the valid pixels; holes
    stay holes. Per-pixel sensor noise otherwise bends the ICP normals and biases every registration."""
    import cv2

    d = np.nan_to_num(np.asarray(depth, dtype=np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    if sigma <= 0:
        return d
    valid = (d > 0).astype(np.float32)
    num = cv2.GaussianBlur(d, (0, 0), sigma)
    den = cv2.GaussianBlur(valid, (0, 0), sigma)
    out = np.where(den > 0.5, num / np.maximum(den, 1e-6), 0.0).astype(np.float32)
    out[valid == 0] = 0.0
    return out


def _angle(R: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


class RgbdOdometry:
    """Chains cv2.Odometry registrations over a stream of (stamp, rgb, depth) frames."""

    def __init__(self, K: np.ndarray, params: VoParams | None = None):
        import cv2

        self.params = params or VoParams()
        settings = cv2.OdometrySettings()
        settings.setCameraMatrix(np.asarray(K, dtype=np.float32).reshape(3, 3))
        settings.setMaxDepth(float(self.params.max_depth))
        self._odometry = cv2.Odometry(cv2.OdometryType_RGB_DEPTH, settings, cv2.OdometryAlgoType_COMMON)

    def prepare(self, rgb: np.ndarray, depth: np.ndarray):
        import cv2

        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
        frame = cv2.OdometryFrame(smooth_depth(depth, self.params.depth_smoothing), gray)
        self._odometry.prepareFrame(frame)
        return frame

    def register(self, reference, current) -> np.ndarray | None:
        """T_ref_cur, or None when OpenCV reports no convergence."""
        ok, Rt = self._odometry.compute(reference, current)
        if not ok or Rt is None or not np.all(np.isfinite(Rt)):
            return None
        return invert(np.asarray(Rt, dtype=float))  # compute gives Rt with Rt * p_ref = p_cur

    def run(self, frames: Iterable[tuple[float, np.ndarray, np.ndarray]], start: np.ndarray | None = None) -> VoResult:
        import time

        p = self.params
        t0 = time.perf_counter()
        stamps: list[float] = []
        poses: list[np.ndarray] = []
        fallback_frames: list[int] = []
        reference = ref_pose = None
        ref_age = 0
        last_step, last_dt = np.eye(4), 1.0
        for i, (t, rgb, depth) in enumerate(frames):
            current = self.prepare(rgb, depth)
            if reference is None:
                pose = np.eye(4) if start is None else np.asarray(start, dtype=float)
                reference, ref_pose, ref_age = current, pose, 0
                stamps.append(float(t))
                poses.append(pose)
                continue
            dt = float(t) - stamps[-1]
            T_ref_cur = self.register(reference, current)
            pose = None if T_ref_cur is None else ref_pose @ T_ref_cur
            if pose is not None:
                step = invert(poses[-1]) @ pose
                if np.linalg.norm(step[:3, 3]) > p.max_speed * dt or _angle(step[:3, :3]) > p.max_turn * dt:
                    pose = None
            if pose is None:  # constant velocity: the last accepted step, for this frame's interval
                fallback_frames.append(i)
                pose = poses[-1] @ _scaled_step(last_step, dt / last_dt if last_dt > 0 else 1.0)
                reference, ref_pose, ref_age = current, pose, 0
            else:
                last_step, last_dt = invert(poses[-1]) @ pose, dt
                ref_age += 1
                moved = invert(ref_pose) @ pose
                if (np.linalg.norm(moved[:3, 3]) > p.ref_translation or _angle(moved[:3, :3]) > p.ref_rotation
                        or ref_age >= p.ref_frames):
                    reference, ref_pose, ref_age = current, pose, 0
            stamps.append(float(t))
            poses.append(pose)
        trajectory = Trajectory.from_poses(np.array(stamps), np.array(poses))
        return VoResult(trajectory, len(stamps), len(fallback_frames), fallback_frames, time.perf_counter() - t0)


def _scaled_step(step: np.ndarray, factor: float) -> np.ndarray:
    """The rigid motion `step` scaled by `factor` (translation and rotation angle), for a constant velocity."""
    from scipy.spatial.transform import Rotation

    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(Rotation.from_matrix(step[:3, :3]).as_rotvec() * factor).as_matrix()
    out[:3, 3] = step[:3, 3] * factor
    return out


def keyframe_step_sigmas(result: VoResult, keyframe_stamps: np.ndarray, params: VoParams) -> tuple[float, float]:
    """(rotation, translation) std of one keyframe step: per-frame sigmas over the frames between keyframes,
    fallback frames inflated; the root-mean-square over the keyframe steps."""
    stamps = result.trajectory.timestamps
    weight = np.ones(len(stamps))
    weight[result.fallback_frames] = params.fallback_inflation
    cum = np.concatenate([[0.0], np.cumsum(weight[1:])])
    idx = np.clip(np.searchsorted(stamps, keyframe_stamps), 0, len(stamps) - 1)
    per_step = np.diff(cum[idx])
    frames = float(np.mean(per_step)) if len(per_step) and np.mean(per_step) > 0 else 1.0
    return params.frame_sigma_rotation * np.sqrt(frames), params.frame_sigma_translation * np.sqrt(frames)
