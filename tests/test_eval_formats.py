"""`loss-slam eval` on what evo users feed it: evo's flag spellings, KITTI, EuRoC, bag / MCAP topics and TF
chains, RPE alone, TSV output and evo's result zip, each checked against evo's own readers and metrics."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eval_helpers import assert_close, assert_stats_equal, evo_result, ground_truth, perturbed, write_pair, Scenario
from loss_slam_cli.cli import main
from loss_slam_cli.trajectory import Trajectory, write_tum
from loss_slam_cli.transforms import pose_matrix

STATS = ("rmse", "mean", "median", "std", "min", "max", "sse")


def run_eval(capsys, *args):
    with pytest.raises(SystemExit) as exit_info:
        main(["eval", *map(str, args)])
    out, err = capsys.readouterr()
    return exit_info.value.code, out, err


def tsv_rows(text: str) -> list[dict]:
    return list(csv.DictReader(io.StringIO(text), delimiter="\t"))


def tsv_stats(row: dict) -> dict:
    return {k: float(row[k]) for k in STATS}


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    gt = ground_truth(160, seed=21)
    est = perturbed(gt, seed=22, scale=0.7)
    est = Trajectory(est.timestamps + 0.004, est.positions, est.quaternions)
    return write_pair(tmp_path_factory.mktemp("fmt"), Scenario("s", gt, est))


def test_evo_spellings_give_evo_numbers_and_tsv(pair, capsys):
    gt, est = pair
    code, out, err = run_eval(
        capsys, est, gt, "--t_max_diff", "0.02", "--pose_relation", "angle_deg", "--align_origin",
        "--rpe", "--delta_unit", "m", "--delta=0.25", "--all_pairs", "--format", "tsv",
    )
    assert code == 0, err
    ape_row, rpe_row = tsv_rows(out)
    assert ape_row["metric"] == "APE" and rpe_row["metric"] == "RPE" and ape_row["unit"] == "deg"
    theirs = evo_result(gt, est, relation="rotation_angle_deg", t_max_diff=0.02, align_origin=True)
    assert_stats_equal(tsv_stats(ape_row), theirs.stats, "APE")
    theirs_rpe = evo_result(
        gt, est, relation="rotation_angle_deg", t_max_diff=0.02, align_origin=True,
        rpe={"delta": 0.25, "delta_unit": "m", "all_pairs": True},
    )
    assert_stats_equal(tsv_stats(rpe_row), theirs_rpe.stats, "RPE")
    assert int(rpe_row["count"]) == len(theirs_rpe.np_arrays["error_array"])
    # the same run with our spellings prints the same line
    code, ours, _ = run_eval(
        capsys, est, gt, "--t-max-diff", "0.02", "-r", "rot", "--align-origin", "--rpe", "-u", "m", "-d", "0.25",
        "--all-pairs", "--format", "tsv",
    )
    assert code == 0 and ours == out


def test_no_ape_is_rpe_alone_and_equals_evo_rpe(pair, capsys):
    gt, est = pair
    code, out, err = run_eval(capsys, est, gt, "-a", "--no-ape", "--n_to_align", "50", "-d", "5", "--format", "tsv")
    assert code == 0, err
    [row] = tsv_rows(out)
    assert row["metric"] == "RPE"
    theirs = evo_result(gt, est, align=True, n_to_align=50, rpe={"delta": 5})
    assert_stats_equal(tsv_stats(row), theirs.stats, "RPE alone")


def test_save_results_loads_in_evo_result_reader(pair, tmp_path, capsys):
    from evo.tools import file_interface

    gt, est = pair
    out_zip = tmp_path / "res" / "ape.zip"
    code, _, err = run_eval(capsys, est, gt, "-as", "--save_results", out_zip)
    assert code == 0, err
    loaded = file_interface.load_res_file(out_zip, load_trajectories=True)
    theirs = evo_result(gt, est, align=True, correct_scale=True)
    assert_stats_equal(loaded.stats, theirs.stats, "zip")
    for name in ("error_array", "timestamps", "seconds_from_start", "distances_from_start", "distances"):
        assert np.allclose(loaded.np_arrays[name], theirs.np_arrays[name], rtol=1e-9, atol=1e-9), name
    assert np.allclose(loaded.np_arrays["alignment_transformation_sim3"], theirs.np_arrays["alignment_transformation_sim3"])
    assert loaded.info["label"] == theirs.info["label"] == "APE (m)"
    assert loaded.info["title"] == theirs.info["title"]
    assert len(loaded.trajectories) == 2
    # APE and RPE of two estimates: one zip each, named after the estimate and the metric
    other = tmp_path / "other.txt"
    write_tum(other, perturbed(ground_truth(160, seed=21), seed=23))
    code, _, err = run_eval(capsys, est, other, gt, "-a", "--rpe", "--save-results", tmp_path / "all.zip")
    assert code == 0, err
    written = sorted(p.name for p in tmp_path.glob("all_*.zip"))
    assert written == ["all_other_ape.zip", "all_other_rpe.zip", "all_s_est_ape.zip", "all_s_est_rpe.zip"]
    rpe = file_interface.load_res_file(tmp_path / "all_s_est_rpe.zip")
    assert_stats_equal(rpe.stats, evo_result(gt, est, align=True, rpe={"delta": 1}).stats, "rpe zip")


def _write_kitti(path, traj: Trajectory) -> None:
    rows = traj.poses()[:, :3, :].reshape(-1, 12)
    path.write_text("".join(" ".join(f"{v:.9e}" for v in row) + "\n" for row in rows))


def test_kitti_files_equal_evo_kitti(tmp_path, capsys):
    from evo.core import metrics
    from evo.main_ape import ape
    from evo.tools import file_interface

    gt = ground_truth(120, seed=31)
    _write_kitti(tmp_path / "gt.kitti", gt)
    _write_kitti(tmp_path / "est.kitti", perturbed(gt, seed=32, scale=1.3))
    code, out, err = run_eval(capsys, tmp_path / "est.kitti", tmp_path / "gt.kitti", "-as", "--format", "tsv")
    assert code == 0, err
    [row] = tsv_rows(out)
    ref = file_interface.read_kitti_poses_file(str(tmp_path / "gt.kitti"))
    est = file_interface.read_kitti_poses_file(str(tmp_path / "est.kitti"))
    theirs = ape(ref, est, metrics.PoseRelation.translation_part, align=True, correct_scale=True)
    assert_stats_equal(tsv_stats(row), theirs.stats, "KITTI")
    assert int(row["matched_poses"]) == 120
    # a KITTI file has no stamps: against a TUM file, or of another length, it is a one-line error
    write_tum(tmp_path / "gt.txt", gt)
    code, _, err = run_eval(capsys, tmp_path / "est.kitti", tmp_path / "gt.txt")
    assert code == 2 and "KITTI" in err and len(err.strip().splitlines()) == 1
    _write_kitti(tmp_path / "short.kitti", gt.subset(np.arange(100)))
    code, _, err = run_eval(capsys, tmp_path / "short.kitti", tmp_path / "gt.kitti")
    assert code == 1 and "100 KITTI poses" in err


def _write_euroc(path, traj: Trajectory) -> None:
    ns = np.round(traj.timestamps * 1e9).astype(np.int64)
    lines = ["#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_x"]
    for t, p, q in zip(ns, traj.positions, traj.quaternions):
        lines.append(",".join([str(t), *(f"{v:.9f}" for v in p), *(f"{v:.9f}" for v in (q[3], q[0], q[1], q[2])), "0.1"]))
    path.write_text("\n".join(lines) + "\n")


def test_euroc_ground_truth_equals_evo_euroc(tmp_path, capsys):
    from evo.core import metrics, sync
    from evo.main_ape import ape
    from evo.tools import file_interface

    gt = ground_truth(150, seed=41)
    _write_euroc(tmp_path / "data.csv", gt)
    est = perturbed(gt, seed=42)
    write_tum(tmp_path / "est.txt", Trajectory(np.round(est.timestamps, 6) + 0.003, est.positions, est.quaternions))
    code, out, err = run_eval(capsys, tmp_path / "est.txt", tmp_path / "data.csv", "-a", "--format", "tsv")
    assert code == 0, err
    [row] = tsv_rows(out)
    ref = file_interface.read_euroc_csv_trajectory(str(tmp_path / "data.csv"))
    mine_est = file_interface.read_tum_trajectory_file(str(tmp_path / "est.txt"))
    ref, mine_est = sync.associate_trajectories(ref, mine_est, max_diff=0.01)
    theirs = ape(ref, mine_est, metrics.PoseRelation.translation_part, align=True)
    assert_stats_equal(tsv_stats(row), theirs.stats, "EuRoC")
    assert int(row["matched_poses"]) == 150


def test_unknown_text_format_says_what_formats_look_like(pair, tmp_path, capsys):
    gt, _ = pair
    bad = tmp_path / "bad.csv"
    bad.write_text("1.0,2.0,3.0,0,0,0,1,5\n")  # a comma TUM line: not taken for EuRoC (no ns stamps, no header)
    code, _, err = run_eval(capsys, bad, gt)
    assert code == 1 and "not an EuRoC CSV" in err and "--est-format" in err
    code, out, err = run_eval(capsys, bad, gt, "--est-format", "euroc", "--format", "tsv")
    assert code == 1 and "against" in err  # read as EuRoC when told: its one pose at 1 ns matches nothing


# --- recordings --------------------------------------------------------------------------------


def _tf_store(ros1: bool):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in store.types:
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    return store


def _messages(store, traj: Trajectory, odom_in_map: np.ndarray):
    """(topic, ns, msg): /pose (PoseStamped, map frame), /tf_static map->odom, /tf odom->base_link."""
    T = store.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Vector3, Quat, Point = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Point"]
    Pose, PoseStamped = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/PoseStamped"]
    Transform, TransformStamped = T["geometry_msgs/msg/Transform"], T["geometry_msgs/msg/TransformStamped"]
    TFMessage = T["tf2_msgs/msg/TFMessage"]

    def header(t, frame, seq=0):
        sec = int(t)
        stamp = Time(sec=sec, nanosec=int(round((t - sec) * 1e9)))
        return Header(seq=seq, stamp=stamp, frame_id=frame) if "seq" in Header.__dataclass_fields__ else Header(stamp=stamp, frame_id=frame)

    def transform(M):
        q = Rotation.from_matrix(M[:3, :3]).as_quat()
        return Transform(translation=Vector3(x=M[0, 3], y=M[1, 3], z=M[2, 3]), rotation=Quat(x=q[0], y=q[1], z=q[2], w=q[3]))

    t0 = traj.timestamps[0]
    static = TransformStamped(header=header(t0, "map"), child_frame_id="odom", transform=transform(odom_in_map))
    out = [("/tf_static", int(t0 * 1e9), TFMessage(transforms=[static]))]
    for k, (t, M) in enumerate(zip(traj.timestamps, traj.poses())):
        ns = int(round(t * 1e9))
        q = Rotation.from_matrix(M[:3, :3]).as_quat()
        pose = Pose(position=Point(x=M[0, 3], y=M[1, 3], z=M[2, 3]), orientation=Quat(x=q[0], y=q[1], z=q[2], w=q[3]))
        out.append(("/pose", ns, PoseStamped(header=header(t, "map", k), pose=pose)))
        in_odom = np.linalg.inv(odom_in_map) @ M
        tf = TransformStamped(header=header(t, "odom", k), child_frame_id="base_link", transform=transform(in_odom))
        out.append(("/tf", ns, TFMessage(transforms=[tf])))
    return out


def write_bag(path, traj: Trajectory, odom_in_map: np.ndarray, ros1: bool) -> None:
    store = _tf_store(ros1)
    types = {"/pose": "geometry_msgs/msg/PoseStamped", "/tf": "tf2_msgs/msg/TFMessage", "/tf_static": "tf2_msgs/msg/TFMessage"}
    if ros1:
        from rosbags.rosbag1 import Writer

        with Writer(path) as writer:
            conns = {t: writer.add_connection(t, m, typestore=store) for t, m in types.items()}
            for topic, ns, msg in _messages(store, traj, odom_in_map):
                writer.write(conns[topic], ns, store.serialize_ros1(msg, types[topic]))
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
            conns = {t: writer.add_connection(t, m, typestore=store) for t, m in types.items()}
            for topic, ns, msg in _messages(store, traj, odom_in_map):
                writer.write(conns[topic], ns, store.serialize_cdr(msg, types[topic]))


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bags")
    gt = ground_truth(120, seed=51)
    est = perturbed(gt, seed=52, rigid=False)
    est = Trajectory(np.round(est.timestamps, 6), est.positions, est.quaternions)
    odom_in_map = pose_matrix(np.array([0.5, -1.0, 0.0]), Rotation.from_euler("z", 0.3).as_quat())
    write_bag(folder / "est.bag", est, odom_in_map, ros1=True)
    write_bag(folder / "est_ros2", est, odom_in_map, ros1=False)
    write_tum(folder / "gt.txt", gt)
    return folder, est


def test_pose_topic_and_tf_chain_of_a_bag_equal_evo_bag(recordings, capsys):
    from evo.core import metrics, sync
    from evo.main_ape import ape
    from evo.tools import file_interface
    from rosbags.rosbag1 import Reader

    folder, _ = recordings
    gt = folder / "gt.txt"
    with Reader(folder / "est.bag") as reader:
        est = file_interface.read_bag_trajectory(reader, "/pose")
    ref = file_interface.read_tum_trajectory_file(str(gt))
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.01)
    theirs = ape(ref, est, metrics.PoseRelation.translation_part, align=True)
    # evo's own TF reader needs ROS's tf2_py; the chain map -> odom -> base_link holds the same poses as /pose
    for topic in ("/pose", "map,base_link", "/tf:map.base_link"):
        code, out, err = run_eval(capsys, folder / "est.bag", gt, "-a", "--est-topic", topic, "--format", "tsv")
        assert code == 0, err
        [row] = tsv_rows(out)
        assert_stats_equal(tsv_stats(row), theirs.stats, f"bag {topic}")
        assert int(row["matched_poses"]) == 120


def test_ros2_bag_and_mcap_topic_and_chain_match_the_ros1_bag(recordings, capsys):
    folder, est = recordings
    gt = folder / "gt.txt"
    lines = []
    [mcap] = (folder / "est_ros2").glob("*.mcap")  # the bag's storage file, read alone as an MCAP file
    for path, topic in (
        (folder / "est.bag", "/pose"),
        (folder / "est_ros2", "/pose"),
        (folder / "est_ros2", "/tf:map,base_link"),
        (mcap, "map,base_link"),
    ):
        code, out, err = run_eval(capsys, path, gt, "--est-topic", topic, "--format", "tsv")
        assert code == 0, err
        lines.append(tsv_rows(out)[0])
    for row in lines[1:]:
        for k in STATS:
            assert_close(float(row[k]), float(lines[0][k]), k)
    # as the reference too: the bag against its own TUM export has zero error
    write_tum(folder / "est.txt", est)
    code, out, err = run_eval(capsys, folder / "est.txt", folder / "est_ros2", "--ref-topic", "map,base_link", "--format", "tsv")
    assert code == 0, err
    assert float(tsv_rows(out)[0]["rmse"]) < 1e-6


def test_bad_topics_are_one_line_errors(recordings, capsys):
    folder, _ = recordings
    gt = folder / "gt.txt"
    cases = [
        ((folder / "est.bag", gt), "--est-topic"),  # a recording without a topic
        ((folder / "est.bag", gt, "--est-topic", "/nope"), "pose topics: /pose"),
        ((folder / "est.bag", gt, "--est-topic", "/tf"), "PARENT,CHILD"),
        ((folder / "est.bag", gt, "--est-topic", "map,camera"), "no tf chain map -> camera"),
    ]
    for args, expected in cases:
        code, _, err = run_eval(capsys, *args)
        assert code != 0 and expected in err and len(err.strip().splitlines()) == 1, err


def test_output_and_nothing_to_compute_are_one_line_errors(pair, capsys):
    gt, est = pair
    code, _, err = run_eval(capsys, est, gt, "--no-ape", "--no-rpe")
    assert code == 2 and "nothing to compute" in err
    code, _, err = run_eval(capsys, est, gt, "--format", "csv")
    assert code == 2 and "choose table or tsv" in err
    code, out, err = run_eval(capsys, est, gt, "--format", "tum")  # the old meaning: a dataset reader
    assert code == 0 and "APE w.r.t." in out
