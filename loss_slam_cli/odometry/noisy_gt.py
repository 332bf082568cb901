"""Noisy odometry by the paper's protocol: ground-truth keyframe steps plus Gaussian noise, chained.

For consecutive keyframes i-1, i the ground-truth step is D_i = T_{i-1}^-1 T_i (in keyframe i-1's frame).
The odometry step is D_i N_i, where N_i is a rigid motion with translation (x, y, z) and rotation
R = Rz(yaw) Ry(pitch) Rx(roll) (scipy's extrinsic "xyz" Euler order; rotations about the frame's own axes),
all six drawn independently from N(0, (base_std * multiplier)^2) (metres; radians). The odometry
starts at the first ground-truth pose and chains the noisy steps: O_0 = T_0, O_i = O_{i-1} D_i N_i.
So `inv(D_i) inv(O_{i-1}) O_i` is exactly N_i: the relative-motion error of every step has the requested
std per axis. The noise is drawn as standard normals and then scaled, so the same seed gives the same
realisation at every multiplier (the errors simply grow with it); multiplier 0 is the ground truth.
"""

from __future__ import annotations

import numpy as np

from loss_slam_cli.trajectory import Trajectory
from loss_slam_cli.transforms import invert


def step_noise(n_steps: int, std: float, seed: int) -> np.ndarray:
    """(n_steps, 4, 4) noise motions N_i; columns of the draw: x, y, z, roll, pitch, yaw."""
    from scipy.spatial.transform import Rotation  # here: ~0.7 s to import

    draw = np.random.default_rng(seed).standard_normal((n_steps, 6)) * std
    N = np.tile(np.eye(4), (n_steps, 1, 1))
    if n_steps:
        N[:, :3, :3] = Rotation.from_euler("xyz", draw[:, 3:]).as_matrix()
        N[:, :3, 3] = draw[:, :3]
    return N


def add_odometry_noise(gt: Trajectory, multiplier: float, seed: int, base_std: float = 0.001) -> Trajectory:
    """The paper's noisy odometry for `gt` (std base_std x multiplier per axis on every keyframe step)."""
    if multiplier < 0 or base_std < 0:
        raise ValueError("the noise multiplier and base std must be >= 0")
    if multiplier == 0 or len(gt) < 2:
        return Trajectory(gt.timestamps.copy(), gt.positions.copy(), gt.quaternions.copy())
    poses = gt.poses()
    steps = np.einsum("nij,njk->nik", invert(poses[:-1]), poses[1:])
    noisy_steps = np.einsum("nij,njk->nik", steps, step_noise(len(steps), base_std * multiplier, seed))
    out = np.empty_like(poses)
    out[0] = poses[0]
    for i, step in enumerate(noisy_steps, start=1):
        out[i] = out[i - 1] @ step
    return Trajectory.from_poses(gt.timestamps.copy(), out)
