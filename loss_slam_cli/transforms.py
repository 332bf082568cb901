"""Rigid transforms as 4x4 numpy matrices, and the quaternion boundary.

Quaternions in this project are always (x, y, z, w), the TUM and scipy order. gtsam's
`Rot3.Quaternion` takes (w, x, y, z); convert with the helpers in slam/, never by hand.

The conversions are scipy's Rotation.from_quat(q).as_matrix() and Rotation.from_matrix(R).as_quat() (scipy 1.17:
normalised quaternions; Markley's largest-pivot method, a matrix that is not orthogonal within 1e-12 first
projected by SVD) in the same float operations, so the same bits (tests/test_transforms.py checks a million of
each against scipy): importing scipy.spatial costs ~0.7 s at the start of every command that reads a pose.
"""

from __future__ import annotations

import numpy as np


def _unit(quaternions: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(quaternions, axis=-1, keepdims=True)
    if np.any(norm == 0):
        raise ValueError("Found zero norm quaternions in `quat`.")
    return quaternions / norm


def quaternion_to_matrix(quaternion_xyzw: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w), normalised here -> (..., 3, 3) rotation matrices."""
    q = _unit(np.asarray(quaternion_xyzw, dtype=float))
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    m = np.stack([x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw),
                  2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw),
                  2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2], axis=-1)
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quaternion(rotations: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (x, y, z, w), the sign as Markley's pivot gives it."""
    m = np.array(rotations, dtype=float)
    if np.any(np.linalg.det(m) <= 0):
        raise ValueError("Non-positive determinant (left-handed or null coordinate frame) in a rotation matrix.")
    orthogonal = np.all(np.isclose(m @ np.swapaxes(m, -1, -2), np.eye(3), atol=1e-12), axis=(-2, -1))
    if not np.all(orthogonal):
        u, _, vt = np.linalg.svd(m[~orthogonal], full_matrices=False)
        m[~orthogonal] = u @ vt
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    pivot = np.argmax(np.stack([m[..., 0, 0], m[..., 1, 1], m[..., 2, 2], trace], axis=-1), axis=-1)
    q = np.empty(m.shape[:-2] + (4,))
    for i in range(3):  # the largest diagonal element
        j, k, on = (i + 1) % 3, (i + 2) % 3, pivot == i
        q[on, i] = 1 - trace[on] + 2 * m[on, i, i]
        q[on, j] = m[on, j, i] + m[on, i, j]
        q[on, k] = m[on, k, i] + m[on, i, k]
        q[on, 3] = m[on, k, j] - m[on, j, k]
    on = pivot == 3  # the trace
    q[on, 0] = m[on, 2, 1] - m[on, 1, 2]
    q[on, 1] = m[on, 0, 2] - m[on, 2, 0]
    q[on, 2] = m[on, 1, 0] - m[on, 0, 1]
    q[on, 3] = 1 + trace[on]
    return _unit(q)


def pose_matrix(translation: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a translation and a (x, y, z, w) quaternion."""
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix(quaternion_xyzw)
    T[:3, 3] = translation
    return T


def poses_to_tq(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,4,4) poses -> (N,3) translations and (N,4) unit quaternions (x, y, z, w)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
    return poses[:, :3, 3].copy(), matrix_to_quaternion(poses[:, :3, :3])


def tq_to_poses(translations: np.ndarray, quaternions_xyzw: np.ndarray) -> np.ndarray:
    """(N,3) translations and (N,4) quaternions (x, y, z, w) -> (N,4,4) poses."""
    n = len(translations)
    poses = np.tile(np.eye(4), (n, 1, 1))
    if n:
        poses[:, :3, :3] = quaternion_to_matrix(np.asarray(quaternions_xyzw, dtype=float).reshape(n, 4))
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
