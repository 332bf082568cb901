"""Rigid transforms as 4x4 numpy matrices, and the quaternion boundary.

Quaternions in this project are always (x, y, z, w), the TUM and scipy order. gtsam's
`Rot3.Quaternion` takes (w, x, y, z); convert with the helpers in slam/, never by hand.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def pose_matrix(translation: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a translation and a (x, y, z, w) quaternion."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(np.asarray(quaternion_xyzw, dtype=float)).as_matrix()
    T[:3, 3] = translation
    return T


def poses_to_tq(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,4,4) poses -> (N,3) translations and (N,4) unit quaternions (x, y, z, w)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
    q = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    return poses[:, :3, 3].copy(), q


def tq_to_poses(translations: np.ndarray, quaternions_xyzw: np.ndarray) -> np.ndarray:
    """(N,3) translations and (N,4) quaternions (x, y, z, w) -> (N,4,4) poses."""
    n = len(translations)
    poses = np.tile(np.eye(4), (n, 1, 1))
    if n:
        poses[:, :3, :3] = Rotation.from_quat(np.asarray(quaternions_xyzw, dtype=float)).as_matrix()
        poses[:, :3, 3] = translations
    return poses


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of one rigid transform (or a stack of them)."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out
