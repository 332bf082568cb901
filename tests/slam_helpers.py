"""Small worlds with oracle detections for the slam tests (no rendering: visibility is geometric)."""

from __future__ import annotations

import dataclasses

import numpy as np

from loss_slam_cli.config import SimConfig, SlamConfig
from loss_slam_cli.detections import FrameDetections
from loss_slam_cli.sim.generate import robot_trajectory
from loss_slam_cli.sim.oracle import oracle_detections
from loss_slam_cli.sim.path import camera_pose, keyframe_stamps
from loss_slam_cli.sim.render import default_intrinsics
from loss_slam_cli.sim.world import SimObject, make_world
from loss_slam_cli.pipeline.backend_loop import run_backend
from loss_slam_cli.slam.backend import SlamParams, SlamResult
from loss_slam_cli.odometry.keyframes import KeyframeOdometry, OdometrySpec, keyframe_odometry
from loss_slam_cli.pipeline.slam_run import slam_params
from loss_slam_cli.trajectory import Trajectory

WIDTH, HEIGHT = 320, 240
K = default_intrinsics(WIDTH, HEIGHT)
LATENT_DIM = 64


def params(backend: str = "em", **overrides) -> SlamParams:
    """The [slam] defaults (what a user gets) with overrides, for this camera."""
    return slam_params(dataclasses.replace(SlamConfig(), backend=backend, **overrides), float(K[0, 0]))


def noisy_odometry(gt: Trajectory, multiplier: float, seed: int, stamps: np.ndarray | None = None) -> KeyframeOdometry:
    return keyframe_odometry(
        OdometrySpec("noisy-gt", multiplier=multiplier, seed=seed),
        gt.timestamps if stamps is None else stamps,
        dataset_odometry=None, groundtruth=gt, sigma_rotation=0.0, sigma_translation=0.0,
        noisy_gt_base_std=0.001, max_gap=1.0,
    )


def loop_world(seed: int = 0, n_objects: int = 12, frames: int = 300) -> tuple[Trajectory, list[FrameDetections]]:
    """The sim's room and robot loops, with oracle detections seen from every keyframe."""
    world = make_world(seed, n_objects)
    gt = robot_trajectory(world, SimConfig(seed=seed, frames=frames, objects=n_objects))
    dets = oracle_detections(world.objects, gt.timestamps, gt.poses(), K, (WIDTH, HEIGHT), seed=seed, max_range=6.0)
    return gt, dets


def obj(oid: int, appearance: int, x: float, y: float, size: float = 0.2) -> SimObject:
    return SimObject(oid, appearance, "box", np.array([x, y, size / 2]), np.array([size, size, size]), 0.0)


def corridor(
    objects: list[SimObject], n_frames: int = 60, x0: float = -1.0, step: float = 0.1, visible=None, seed: int = 0
) -> tuple[Trajectory, list[FrameDetections]]:
    """The camera slides along +x at y = 0 looking at +y (objects at y ~ 2.5 are in view), 5 Hz."""
    poses = np.stack([camera_pose(x0 + step * i, 0.0, np.pi / 2, 0.3) for i in range(n_frames)])
    gt = Trajectory.from_poses(keyframe_stamps(n_frames), poses)
    dets = oracle_detections(objects, gt.timestamps, poses, K, (WIDTH, HEIGHT), seed=seed, visibility=visible, max_range=6.0)
    return gt, dets


def run(frames, odometry, backend="em", **overrides) -> SlamResult:
    return run_backend(frames, odometry, params(backend, **overrides), LATENT_DIM)


def landmark_of(result: SlamResult, gt_object_id: int) -> set[int]:
    """Landmarks that received detections of this object."""
    return {o.landmark for o in result.observations if o.gt_object_id == gt_object_id}


def view_latents(cosine: float, seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Three unit latents of one object: front view u, side view w with cos(u, w) = `cosine`, and their middle."""
    rng = np.random.default_rng(seed)
    P = rng.standard_normal(LATENT_DIM)
    P /= np.linalg.norm(P)
    Q = rng.standard_normal(LATENT_DIM)
    Q -= (Q @ P) * P
    Q /= np.linalg.norm(Q)
    w = cosine * P + np.sqrt(1 - cosine * cosine) * Q
    return P, w, (P + w) / np.linalg.norm(P + w)


def restyle(frames: list[FrameDetections], latent_of, noise: float = 0.05, seed: int = 0) -> list[FrameDetections]:
    """The same detections with latent `latent_of(keyframe, detection)` plus a little seeded noise."""
    rng = np.random.default_rng(seed)
    out = []
    for k, f in enumerate(frames):
        objs = []
        for d in f.objects:
            v = latent_of(k, d) + noise * rng.standard_normal(LATENT_DIM) / np.sqrt(LATENT_DIM)
            objs.append(dataclasses.replace(d, latent=v / np.linalg.norm(v)))
        out.append(FrameDetections(f.frame_index, f.timestamp, objs, f.image_size))
    return out


def with_extra(frames: list[FrameDetections], extra: dict[int, list]) -> list[FrameDetections]:
    """Frames with more detections appended at the given keyframes."""
    return [FrameDetections(f.frame_index, f.timestamp, [*f.objects, *extra.get(k, [])], f.image_size) for k, f in enumerate(frames)]
