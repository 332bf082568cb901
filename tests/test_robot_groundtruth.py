"""Ground truth from a recording: a TF chain (motion capture), a pose topic, or the automatic choice; always
the camera's pose, named in info and report.json, and one-line errors for what cannot serve.

The sim writes a ROS1 robot bag with motion capture on /tf (`--mocap`: world -> odom, so that world -> camera
is the true camera pose) and no /groundtruth topic; small bags written here hold TUM's layout (world -> kinect
in a tree of its own), a nav_msgs/Odometry ground truth of the base, a localisation under a static world.
"""

import json

import numpy as np
import pytest
from bad_input_helpers import assert_clean_error, run_cli
from datasets_helpers import K, synthetic
from scipy.spatial.transform import Rotation

from loss_slam_cli.config import Config, DatasetConfig, SimConfig
from loss_slam_cli.datasets import open_sequence
from loss_slam_cli.datasets.write import TransformStream, write_sequence
from loss_slam_cli.errors import UsageError
from loss_slam_cli.pipeline.layout import RunLayout
from loss_slam_cli.pipeline.run_inputs import record_inputs, settle_inputs
from loss_slam_cli.sim.generate import generate
from loss_slam_cli.trajectory import Trajectory, read_tum
from loss_slam_cli.transforms import pose_matrix

CAMERA = "openni_rgb_optical_frame"
CHAIN = "world -> odom -> base_link -> camera_link -> camera_color_optical_frame"


@pytest.fixture(scope="module")
def mocap_world(tmp_path_factory):
    root = tmp_path_factory.mktemp("mocap") / "world"
    generate(root, SimConfig(seed=37, frames=80, loops=1, objects=10, format="rosbag1", robot="tf", odom_noise=4.0,
                             mocap=True))
    return root


def _at(traj: Trajectory, stamps: np.ndarray) -> np.ndarray:
    idx = np.searchsorted(traj.timestamps, stamps)
    assert np.all(traj.timestamps[idx] == stamps)
    return traj.poses()[idx]


def test_the_mocap_chain_is_the_camera_ground_truth(mocap_world):
    truth = read_tum(mocap_world / "groundtruth.txt")
    with open_sequence(mocap_world / "sequence.bag") as seq:  # no flag: the automatic choice
        assert "groundtruth" not in {s.name.strip("/") for s in seq.streams()}  # no /groundtruth topic
        assert seq.groundtruth_source == f"tf {CHAIN} (the chain ends at the camera frame)"
        np.testing.assert_allclose(_at(seq.groundtruth, truth.timestamps), truth.poses(), atol=1e-6)
        assert len(seq.groundtruth) > len(truth)  # the 50 Hz TF samples too


def test_slam_with_groundtruth_frame_reports_the_ape_eval_gives(mocap_world, tmp_path, capsys):
    run = tmp_path / "run"
    r = run_cli(capsys, "slam", mocap_world / "sequence.bag", "--backend", "em", "--detections", "oracle",
                "--groundtruth-frame", "world", "--run", run, "--no-progress")
    assert r.code == 0, r.stderr
    assert f"loss-slam: note: ground truth: tf {CHAIN}" in r.stderr
    report = json.loads((run / "report.json").read_text())
    assert report["groundtruth"].startswith(f"tf {CHAIN}")
    ape = report["ape_vs_groundtruth"]["estimate"]
    for flags, key in (((), "unaligned_rmse_m"), (("-a",), "se3_rmse_m")):
        r = run_cli(capsys, "eval", run / "trajectory.tum", mocap_world / "groundtruth.txt", *flags, "--json", tmp_path / "e.json")
        assert r.code == 0, r.stderr
        rmse = json.loads((tmp_path / "e.json").read_text())["results"][0]["ape"]["statistics"]["rmse"]
        assert ape[key] == pytest.approx(rmse, abs=1e-6)
    # eval takes the bag itself as the reference, with the same option
    r = run_cli(capsys, "eval", run / "trajectory.tum", mocap_world / "sequence.bag", "--groundtruth-frame", "world",
                "--json", tmp_path / "b.json")
    assert r.code == 0, r.stderr
    assert json.loads((tmp_path / "b.json").read_text())["results"][0]["ape"]["statistics"]["rmse"] == pytest.approx(ape["unaligned_rmse_m"], abs=1e-6)


def test_info_names_the_ground_truth(mocap_world, capsys):
    r = run_cli(capsys, "info", mocap_world / "sequence.bag", "--json")
    assert r.code == 0, r.stderr
    gt = json.loads(r.stdout)["groundtruth"]
    assert gt["source"] == "/tf" and gt["choice"].startswith(f"tf {CHAIN}")
    r = run_cli(capsys, "info", mocap_world / "sequence.bag")
    assert "ground truth" in r.stdout and "world -> odom" in r.stdout


# --- small bags -------------------------------------------------------------------------------------------


def _moving(parent, child, stamps, seed=0):
    rng = np.random.default_rng(seed)
    poses = np.array([pose_matrix(rng.normal(size=3), Rotation.random(random_state=seed + i).as_quat())
                      for i in range(len(stamps))])
    return TransformStream(parent, child, Trajectory.from_poses(np.asarray(stamps, dtype=float), poses))


def _static(parent, child, T, t0):
    return TransformStream(parent, child, Trajectory.from_poses(np.array([t0]), np.asarray(T)[None]), static=True)


MOUNT = pose_matrix(np.array([0.1, -0.02, 0.3]), Rotation.from_euler("xyz", [-90, 0, -90], degrees=True).as_quat())


def _bag(tmp_path, transforms=(), name="r.bag", **kw):
    data = synthetic(n=5, seed=9)
    path = write_sequence(tmp_path / name, data.frames(with_odometry=False), "rosbag1", K, camera_frame=CAMERA,
                          transforms=transforms, **kw)
    return path, data.stamps


def _tum_style(tmp_path, shift=0.0):
    """TUM's layout: mocap world -> kinect in a tree of its own, the camera under openni_camera."""
    stamps = synthetic(n=5, seed=9).stamps
    mocap = _moving("world", "kinect", np.linspace(stamps[0] - 0.1, stamps[-1] + 0.1, 60) + shift, seed=3)
    bag, _ = _bag(tmp_path, [mocap, _static("openni_camera", CAMERA, MOUNT, stamps[0])])
    return bag, mocap


def test_a_tum_style_mocap_tree_is_taken_with_its_convention_said(tmp_path):
    bag, mocap = _tum_style(tmp_path)
    with open_sequence(bag) as seq:
        assert seq.groundtruth_source == (f"tf world -> kinect (kinect is not linked to the camera frame {CAMERA} in "
                                          "the TF tree: its poses are taken as the camera's)")
        gt = seq.groundtruth
        samples = mocap.trajectory
        np.testing.assert_allclose(_at(gt, samples.timestamps), samples.poses(), atol=1e-9)
    with open_sequence(bag, DatasetConfig(groundtruth_frame="world,kinect")) as seq:  # the same, named
        np.testing.assert_allclose(seq.groundtruth.poses(), gt.poses(), atol=0)


def test_an_odometry_topic_of_the_base_is_composed_with_the_mounting(tmp_path):
    stamps = synthetic(n=5, seed=9).stamps
    base = _moving("world", "base_link", np.linspace(stamps[0], stamps[-1], 30), seed=5).trajectory
    bag, _ = _bag(tmp_path, [_static("base_link", CAMERA, MOUNT, stamps[0])], odometry=base,
                  topics={"odometry": "/mocap/odom"}, odometry_child="base_link")
    with open_sequence(bag, DatasetConfig(groundtruth_topic="/mocap/odom")) as seq:
        assert seq.groundtruth_source == f"topic /mocap/odom (TF base_link -> {CAMERA})"
        np.testing.assert_allclose(seq.groundtruth.poses(), base.poses() @ MOUNT, atol=1e-9)


def test_a_localisation_under_a_static_world_is_no_ground_truth(tmp_path):
    stamps = synthetic(n=5, seed=9).stamps
    bag, _ = _bag(tmp_path, [_static("world", "map", np.eye(4), stamps[0]), _moving("map", "odom", stamps, seed=1),
                             _static("odom", CAMERA, MOUNT, stamps[0])])
    with open_sequence(bag) as seq:
        assert seq.groundtruth is None and seq.groundtruth_source == ""
    with open_sequence(bag, DatasetConfig(groundtruth_frame="world")) as seq:  # unless asked for
        assert seq.groundtruth_source.startswith(f"tf world -> map -> odom -> {CAMERA}")


def test_a_ground_truth_chain_that_does_not_connect(tmp_path, capsys):
    bag, _ = _tum_style(tmp_path)
    line = assert_clean_error(run_cli(capsys, "info", bag, "--groundtruth-frame", "world"), str(bag), "topic /tf")
    assert f"no TF chain from world to {CAMERA}" in line
    assert f"frames: kinect, openni_camera, {CAMERA}, world" in line
    line = assert_clean_error(run_cli(capsys, "info", bag, "--groundtruth-frame", "mocap,kinect"), str(bag))
    assert "no frame 'mocap' in the TF tree" in line and "world" in line


def test_a_ground_truth_chain_outside_the_images(tmp_path, capsys):
    bag, _ = _tum_style(tmp_path, shift=-100.0)
    line = assert_clean_error(run_cli(capsys, "info", bag, "--groundtruth-frame", "world,kinect"), str(bag), "topic /tf")
    assert "the TF chain world -> kinect spans" in line and "outside every image stamp" in line
    with open_sequence(bag) as seq:  # the automatic choice: no ground truth, and a notice says why
        assert seq.groundtruth is None


def test_a_static_ground_truth_chain(tmp_path, capsys):
    stamps = synthetic(n=5, seed=9).stamps
    bag, _ = _bag(tmp_path, [_static("world", CAMERA, MOUNT, stamps[0])])
    line = assert_clean_error(run_cli(capsys, "info", bag, "--groundtruth-frame", "world"), str(bag))
    assert f"the TF chain world -> {CAMERA} is all static" in line


def test_a_ground_truth_topic_missing_or_of_another_type(tmp_path, capsys):
    bag, _ = _tum_style(tmp_path)
    line = assert_clean_error(run_cli(capsys, "info", bag, "--groundtruth-topic", "/vicon/pose"), str(bag), "/vicon/pose")
    assert "no such topic" in line
    line = assert_clean_error(run_cli(capsys, "info", bag, "--groundtruth-topic", "/camera/rgb/camera_info"),
                              "/camera/rgb/camera_info", "sensor_msgs/msg/CameraInfo")
    assert "expected" in line


def test_bad_groundtruth_options(tmp_path, capsys):
    bag, _ = _tum_style(tmp_path)
    assert_clean_error(run_cli(capsys, "info", bag, "--groundtruth-frame", "world,"), "--groundtruth-frame")
    assert_clean_error(run_cli(capsys, "info", bag, "--groundtruth-frame", "world", "--groundtruth-topic", "/tf"),
                       "--groundtruth-frame world", "--groundtruth-topic /tf")
    tum = tmp_path / "tum"
    write_sequence(tum, synthetic(n=3, seed=2).frames(), "tum", K)
    assert_clean_error(run_cli(capsys, "info", tum, "--groundtruth-frame", "world"), str(tum), "--groundtruth-frame")


def test_the_run_record_takes_a_new_ground_truth_without_a_conflict(tmp_path):
    layout = RunLayout(tmp_path / "run")
    layout.root.mkdir()
    cfg = Config()
    cfg.dataset = DatasetConfig(groundtruth_topic="/groundtruth", rgb_topic="/cam")
    record_inputs(layout, tmp_path / "r.bag", "rosbag1", cfg, ["extract"])
    _, settled = settle_inputs(layout, None, Config(), {"dataset": {"groundtruth_frame": "world"}})
    assert settled.dataset.groundtruth_frame == "world" and settled.dataset.groundtruth_topic == ""
    assert settled.dataset.rgb_topic == "/cam"
    _, carried = settle_inputs(layout, None, Config(), {})
    assert carried.dataset.groundtruth_topic == "/groundtruth"
    with pytest.raises(UsageError, match="--rgb-topic"):  # the other dataset options still bind the run
        settle_inputs(layout, None, Config(), {"dataset": {"rgb_topic": "/other"}})
