import numpy as np
import pytest

from loss_slam_cli.errors import InputError
from loss_slam_cli.trajectory import Trajectory, format_tum, parse_tum, read_tum, write_tum
from loss_slam_cli.transforms import invert, pose_matrix, poses_to_tq, tq_to_poses


def random_trajectory(n=20, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return Trajectory(1305031102.175304 + np.arange(n) * 0.2, rng.normal(size=(n, 3)), q)


def test_tum_roundtrip_keeps_values(tmp_path):
    traj = random_trajectory()
    path = tmp_path / "t.tum"
    write_tum(path, traj, header="made by a test")
    back = read_tum(path)
    np.testing.assert_allclose(back.timestamps, traj.timestamps, atol=5e-7, rtol=0)  # 6 decimals, double ULP at 1e9 s
    np.testing.assert_allclose(back.positions, traj.positions, atol=1e-9)
    np.testing.assert_allclose(back.quaternions, traj.quaternions, atol=1e-8)
    text = path.read_text()
    assert text.startswith("# made by a test\n")
    line = text.splitlines()[1]
    assert len(line.split(" ")) == 8 and "  " not in line
    assert line.split(" ")[0] == "1305031102.175304"


def test_tum_written_file_is_read_by_evo(tmp_path):
    from evo.tools import file_interface as evo_io
    traj = random_trajectory()
    path = tmp_path / "t.tum"
    write_tum(path, traj)
    evo_traj = evo_io.read_tum_trajectory_file(str(path))
    np.testing.assert_allclose(evo_traj.positions_xyz, traj.positions, atol=1e-9)
    # evo keeps w first
    np.testing.assert_allclose(evo_traj.orientations_quat_wxyz[:, 1:], traj.quaternions[:, :3], atol=1e-8)


def test_parse_normalises_quaternions_and_skips_comments():
    traj = parse_tum("# c\n\n1.0 0 0 0 0 0 0 2\n2.0 1 2 3 0 0 3 0\n")
    np.testing.assert_allclose(traj.quaternions, [[0, 0, 0, 1], [0, 0, 1, 0]])
    assert len(traj) == 2


@pytest.mark.parametrize(
    "text, problem",
    [
        ("1 0 0 0 0 0 1\n", "expected 8"),
        ("1,0,0,0,0,0,0,1\n", "comma"),
        ("1 0 0 x 0 0 0 1\n", "non-numeric"),
        ("1 0 0 0 0 0 0 0\n", "zero quaternion"),
        ("1 0 0 nan 0 0 0 1\n", "NaN"),
        ("2 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", "not sorted"),
        ("# only a comment\n", "no poses"),
    ],
)
def test_malformed_tum_names_source_and_problem(text, problem):
    with pytest.raises(InputError) as err:
        parse_tum(text, "traj.txt")
    assert "traj.txt" in str(err.value) and problem in str(err.value)
    assert "\n" not in str(err.value)


def test_read_missing_and_binary_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_tum(tmp_path / "nope.txt")
    binary = tmp_path / "b.txt"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(InputError, match="UTF-8"):
        read_tum(binary)


def test_pose_conversions_roundtrip():
    traj = random_trajectory(5)
    poses = traj.poses()
    t, q = poses_to_tq(poses)
    np.testing.assert_allclose(tq_to_poses(t, q), poses, atol=1e-12)
    T = pose_matrix(traj.positions[0], traj.quaternions[0])
    np.testing.assert_allclose(T @ invert(T), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(invert(poses) @ poses, np.tile(np.eye(4), (5, 1, 1)), atol=1e-12)


def test_format_tum_is_deterministic():
    traj = random_trajectory()
    assert format_tum(traj) == format_tum(random_trajectory())


def test_atomic_writes_get_the_usual_permissions(tmp_path):
    import os
    import stat

    path = tmp_path / "t.tum"
    write_tum(path, random_trajectory(3))
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
