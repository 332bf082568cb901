"""transforms.py's quaternion conversions are scipy's Rotation to the bit (without importing scipy.spatial)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loss_slam_cli.transforms import matrix_to_quaternion, pose_matrix, poses_to_tq, quaternion_to_matrix, tq_to_poses


@pytest.fixture(scope="module")
def quaternions():
    rng = np.random.default_rng(20261217)
    q = rng.standard_normal((1_000_000, 4)) * rng.uniform(0.1, 10.0, (1_000_000, 1))  # not normalised
    q[:4] = [[0, 0, 0, 1], [1, 0, 0, 0], [0, 0.7, 0, -0.7], [0.5, -0.5, 0.5, -0.5]]  # exact cases and ties
    return q


def test_quaternion_to_matrix_is_scipys(quaternions):
    np.testing.assert_array_equal(quaternion_to_matrix(quaternions), Rotation.from_quat(quaternions).as_matrix())
    for q in quaternions[:500]:  # one at a time, as pose_matrix takes them
        np.testing.assert_array_equal(quaternion_to_matrix(q), Rotation.from_quat(q).as_matrix())


def test_matrix_to_quaternion_is_scipys(quaternions):
    m = Rotation.from_quat(quaternions).as_matrix()
    np.testing.assert_array_equal(matrix_to_quaternion(m), Rotation.from_matrix(m).as_quat())
    products = np.einsum("nij,njk->nik", m[:50_000], m[50_000:100_000])  # composed poses: orthogonal to rounding
    np.testing.assert_array_equal(matrix_to_quaternion(products), Rotation.from_matrix(products).as_quat())
    rng = np.random.default_rng(3)
    skewed = m[:20_000] + rng.standard_normal((20_000, 3, 3)) * 1e-6  # not orthogonal: projected first
    np.testing.assert_array_equal(matrix_to_quaternion(skewed), Rotation.from_matrix(skewed).as_quat())
    for r in m[:500]:
        np.testing.assert_array_equal(matrix_to_quaternion(r), Rotation.from_matrix(r).as_quat())


def test_poses_round_trip_and_bad_rotations_fail():
    rng = np.random.default_rng(5)
    t, q = rng.standard_normal((30, 3)), rng.standard_normal((30, 4))
    poses = tq_to_poses(t, q)
    np.testing.assert_array_equal(poses[7], pose_matrix(t[7], q[7]))
    t2, q2 = poses_to_tq(poses)
    np.testing.assert_array_equal(t2, t)
    np.testing.assert_allclose(np.abs(np.sum(q2 * q / np.linalg.norm(q, axis=1, keepdims=True), axis=1)), 1.0, atol=1e-12)
    with pytest.raises(ValueError, match="zero norm"):
        quaternion_to_matrix(np.zeros(4))
    with pytest.raises(ValueError, match="determinant"):
        matrix_to_quaternion(-np.eye(3))


def test_reading_and_writing_poses_imports_no_scipy_spatial(tmp_path):
    path = tmp_path / "t.tum"
    path.write_text("1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0.38268343 0.92387953\n")
    code = ("import sys; from loss_slam_cli.trajectory import read_tum, write_tum; "
            f"t = read_tum({str(path)!r}); write_tum({str(tmp_path / 'out.tum')!r}, t); "
            "print('scipy.spatial' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
