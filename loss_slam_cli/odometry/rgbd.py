"""Built-in RGB-D visual odometry: OpenCV's `cv2.Odometry` (RGB_DEPTH: photometric + ICP), every frame.

Each frame is registered to a reference frame (the last frame that became one) rather than to its
predecessor, so the small errors of small baselines do not add up frame after frame; the reference
moves on once the camera is `ref_translation` m or `ref_rotation` rad away from it, or after
`ref_frames` frames. A registration that fails (no convergence) or is implausible (faster than
`max_speed` m/s or `max_turn` rad/s) is replaced by a constant-velocity step (the last accepted
velocity times the frame interval) and the current frame becomes the reference; such frames are counted.

OpenCV's settings that matter (measured, docs/odometry.md): the photometric term takes every pixel with an
intensity gradient of at least `min_gradient` (OpenCV's 10 leaves a flat-coloured wall with almost none, and
a view of one then slides sideways), and the finest pyramid level runs 3 iterations instead of 7 (as accurate,
half the time). Frames wider than `register_width` are registered decimated, with K scaled.

What goes into OpenCV matters as much: its registrations take too little of the forward motion (the drift is
mostly a lost part of the path), less so the smoother the grey image (OpenCV samples it at the nearest pixel
and takes its gradients from 3x3 Sobels: a Gaussian of `image_smoothing` px) and with the ICP normals taken
by central differences of the smoothed depth (`depth_normals`) rather than OpenCV's own (FALS, 5x5 window).

The noise model it states (a keyframe step's 6x6 covariance, measured) is odometry/rgbd_noise.py's; a
fallback frame counts `fallback_inflation` frames there.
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
    depth_smoothing: float = 6.0  # px at 320 px wide, Gaussian over the valid depth before registration; 0 = none
    image_smoothing: float = 2.0  # px at 320 px wide, Gaussian on the grey image; 0 = none
    own_normals: bool = True  # ICP normals by central differences of the smoothed depth; False = OpenCV's (FALS)
    min_gradient: float = 1.0  # intensity gradient (OpenCV's scale) a pixel needs to enter the photometric term
    iterations: tuple[int, ...] = (3, 7, 7, 10)  # per pyramid level, finest first (OpenCV's default 7, 7, 7, 10)
    register_width: int = 640  # px; wider frames are registered at 1/2, 1/4... of their size (K scaled)
    max_speed: float = 3.0  # m/s; faster is a failed registration
    max_turn: float = 3.0  # rad/s
    fallback_inflation: float = 25.0  # variance factor of a constant-velocity frame (odometry/rgbd_noise.py)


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
        self.params = params or VoParams()
        self._K = np.asarray(K, dtype=float).reshape(3, 3)
        self._odometry = None
        self._factor = 0

    def _setup(self, width: int) -> None:
        import cv2

        self._odometry = cv2.Odometry(cv2.OdometryType_RGB_DEPTH, self._settings_for(width), cv2.OdometryAlgoType_COMMON)

    def _settings_for(self, width: int):
        """OpenCV's settings for frames `width` px wide; sets the decimation factor."""
        import cv2

        self._factor = 1
        while width // (2 * self._factor) >= self.params.register_width:
            self._factor *= 2
        settings = cv2.OdometrySettings()
        settings.setCameraMatrix(scaled_intrinsics(self._K, self._factor).astype(np.float32))
        settings.setMaxDepth(float(self.params.max_depth))
        levels = len(self.params.iterations)
        settings.setIterCounts(_per_level(np.asarray(self.params.iterations, dtype=np.int32)))
        settings.setMinGradientMagnitudes(_per_level(np.full(levels, self.params.min_gradient, dtype=np.float32)))
        return settings

    def prepare(self, rgb: np.ndarray, depth: np.ndarray):
        import cv2

        if self._odometry is None:
            self._setup(depth.shape[1])
        f = self._factor
        depth = np.asarray(depth)
        if f > 1:
            h, w = depth.shape[0] // f, depth.shape[1] // f
            rgb = cv2.resize(np.ascontiguousarray(rgb[: h * f, : w * f]), (w, h), interpolation=cv2.INTER_AREA)
            depth = decimate_depth(depth, f)
        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
        scale = depth.shape[1] / 320.0
        if self.params.image_smoothing > 0:
            gray = cv2.GaussianBlur(gray, (0, 0), self.params.image_smoothing * scale)
        smoothed = smooth_depth(np.ascontiguousarray(depth), self.params.depth_smoothing * scale)
        if self.params.own_normals:
            normals = depth_normals(smoothed, scaled_intrinsics(self._K, f))
            frame = cv2.OdometryFrame(image=gray, depth=smoothed, normals=normals)
        else:
            frame = cv2.OdometryFrame(smoothed, gray)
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


def depth_normals(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Unit normals (H, W, 4 float32, the 4th 0; NaN where a pixel or one of its 4 neighbours has no depth or on
    the border) of float32 depth (0 = none): the cross product of the central differences of the 3-D points
    along the rows and the columns."""
    import cv2

    h, w = depth.shape
    x = ((np.arange(w, dtype=np.float32) - np.float32(K[0, 2])) / np.float32(K[0, 0]))[None, :]
    y = ((np.arange(h, dtype=np.float32) - np.float32(K[1, 2])) / np.float32(K[1, 1]))[:, None]
    z = np.where(depth > 0, depth, np.float32(np.nan)).astype(np.float32)
    points = (z * x, z * y, z)
    k = np.array([[-1.0, 0.0, 1.0]], dtype=np.float32)
    ax, ay, az = (cv2.filter2D(c, -1, k, borderType=cv2.BORDER_CONSTANT) for c in points)
    bx, by, bz = (cv2.filter2D(c, -1, k.T, borderType=cv2.BORDER_CONSTANT) for c in points)
    nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.sqrt(nx * nx + ny * ny + nz * nz)
    out = cv2.merge([nx * inv, ny * inv, nz * inv, np.zeros_like(nx)])
    out[np.isnan(z), :3] = np.nan
    out[[0, -1], :, :3] = np.nan
    out[:, [0, -1], :3] = np.nan
    return out


def decimate_depth(depth: np.ndarray, factor: int) -> np.ndarray:
    """float32 depth (0 = none) of `factor` x `factor` blocks: the mean of a block whose readings are all valid
    and agree within 5 %, else a hole, so that no depth edge is blended into a surface that is not there."""
    d = np.nan_to_num(np.asarray(depth, dtype=np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    h, w = d.shape[0] // factor, d.shape[1] // factor
    blocks = d[: h * factor, : w * factor].reshape(h, factor, w, factor)
    lo, hi = blocks.min(axis=(1, 3)), blocks.max(axis=(1, 3))
    return np.where((lo > 0) & (hi - lo <= 0.05 * lo), blocks.mean(axis=(1, 3)), 0.0).astype(np.float32)


def scaled_intrinsics(K: np.ndarray, factor: int) -> np.ndarray:
    """K of the image decimated by `factor` (pixel centres: u' = (u + 0.5) / factor - 0.5)."""
    from loss_slam_cli.datasets.intrinsics import rescaled_intrinsics

    return rescaled_intrinsics(K, 1.0 / factor, 1.0 / factor)


def _per_level(values: np.ndarray) -> np.ndarray:
    """OpenCV 5's per-pyramid-level setters read a vector of Mats: n levels are a square n x n array whose
    row i starts with level i's value (a column vector sets one level only, a row vector crashes)."""
    return np.ascontiguousarray(np.tile(values[:, None], (1, len(values))))


def _scaled_step(step: np.ndarray, factor: float) -> np.ndarray:
    """The rigid motion `step` scaled by `factor` (translation and rotation angle), for a constant velocity."""
    from scipy.spatial.transform import Rotation

    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(Rotation.from_matrix(step[:3, :3]).as_rotvec() * factor).as_matrix()
    out[:3, 3] = step[:3, 3] * factor
    return out
