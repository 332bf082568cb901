"""`loss-slam view` and views/: the .rrd read back with rerun's own reader, map.mcap with mcap's reader
(Foxglove schemas, message counts = the run), and the top view's plane and shared scale."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from loss_slam_cli.config import SimConfig
from loss_slam_cli.sim.generate import generate
from loss_slam_cli.trajectory import Trajectory, read_tum
from loss_slam_cli.views.frames import map_plane
from loss_slam_cli.views.scene import CHI2_3D_95
from bad_input_helpers import run_cli

FOXGLOVE_SCHEMAS = {
    "foxglove.FrameTransforms",
    "foxglove.PosesInFrame",
    "foxglove.SceneUpdate",
    "foxglove.CompressedImage",
    "foxglove.CameraCalibration",
    "foxglove.ImageAnnotations",
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A 24-keyframe sim world and its slam run with oracle detections (seed 5, not a default or bench seed)."""
    from loss_slam_cli.cli import main

    root = tmp_path_factory.mktemp("views")
    dataset = root / "world"
    generate(dataset, SimConfig(seed=5, frames=24, width=160, height=120, objects=8))
    run_dir = root / "run"
    with pytest.raises(SystemExit) as done:
        main(["slam", str(dataset), "--detections", "oracle", "--odometry", "noisy-gt:2", "--run", str(run_dir), "--no-progress"])
    assert done.value.code in (0, None)
    return run_dir


def _run_facts(run_dir: Path):
    report = json.loads((run_dir / "report.json").read_text())
    landmarks = json.loads((run_dir / "landmarks.json").read_text())["landmarks"]
    lines = (Path(report["detections"]["path"])).read_text().splitlines()[1:]
    stamps = set(np.round(read_tum(run_dir / "trajectory.tum").timestamps, 4))
    frames = [json.loads(l) for l in lines if l.strip()]
    detections = sum(len(f["objects"]) for f in frames if round(f["timestamp"], 4) in stamps)
    objects = json.loads((Path(report["dataset"]) / "objects.json").read_text())["objects"]
    return report, landmarks, detections, objects


def _rrd_columns(path: Path):
    import rerun.chunk as chunk

    rows: dict[str, list[dict]] = defaultdict(list)
    for c in chunk.RrdReader(path).stream().to_chunks():
        for row in c.to_record_batch().to_pylist():
            rows[c.entity_path].append(row)
    return rows


def test_rrd_reads_back_with_rerun_and_holds_the_run(run, tmp_path, capsys):
    code, out, err = run_cli(capsys, "view", run, "--rrd", tmp_path / "run.rrd")
    assert code == 0, err
    assert "rerun" in out
    report, landmarks, n_detections, objects = _run_facts(run)
    keyframes = report["keyframes"]["used"]
    rows = _rrd_columns(tmp_path / "run.rrd")
    for entity in ("/world/groundtruth", "/world/odometry", "/world/estimate"):
        assert rows[entity], entity
        last = max(rows[entity], key=lambda r: r["keyframe"])
        assert len(last["LineStrips3D:strips"][0]) == keyframes if entity != "/world/groundtruth" else True
    assert len([r for r in rows["/world/camera"] if r.get("Transform3D:translation")]) == keyframes
    images = [r for r in rows["/world/camera/image"] if r.get("EncodedImage:blob")]
    assert len(images) == keyframes and images[0]["EncodedImage:media_type"] == ["image/jpeg"]
    boxes = [r for r in rows["/world/camera/image/detections"]]
    assert sum(len(r["Boxes2D:labels"] or []) for r in boxes) == n_detections
    final = max(rows["/world/landmarks"], key=lambda r: r["keyframe"])
    assert sorted(final["Points3D:labels"]) == sorted(f"L{lm['id']}" for lm in landmarks)
    ellipsoids = max(rows["/world/landmarks/ellipsoids"], key=lambda r: r["keyframe"])
    by_id = {lm["id"]: lm for lm in landmarks}
    for cid, half in zip(ellipsoids["Ellipsoids3D:class_ids"], ellipsoids["Ellipsoids3D:half_sizes"]):
        expected = np.sqrt(CHI2_3D_95 * np.clip(np.linalg.eigvalsh(np.array(by_id[cid]["covariance"])), 0, None))
        assert np.allclose(sorted(half), sorted(expected), rtol=1e-5, atol=1e-7)
    lines = [strip for r in rows["/world/associations"] for strip in (r["LineStrips3D:strips"] or [])]
    # every oracle detection is drawn to its landmark, except those of landmarks that never confirmed (not on the map)
    assert len(lines) == n_detections - report["da_quality"]["detections_off_map"]
    # ... the landmark the back end chose (associations.jsonl), drawn at its position in landmarks.json
    recorded = [json.loads(line) for line in (run / "associations.jsonl").read_text().splitlines()[1:]]
    chosen = {(a["keyframe"], a["detection"]): a["landmark"] for a in recorded if a["on_map"]}
    drawn = {}
    for r in rows["/world/associations"]:
        for strip, label in zip(r["LineStrips3D:strips"] or [], r["LineStrips3D:labels"] or []):
            det, landmark = label.removeprefix("det ").split(" -> L")
            drawn[(r["keyframe"], int(det))] = int(landmark)
            assert np.allclose(strip[1], by_id[int(landmark)]["position"], atol=1e-5)
    assert drawn == chosen
    [boxes3d] = rows["/world/objects"]
    assert len(boxes3d["Boxes3D:labels"]) == len(objects)


def test_map_mcap_has_foxglove_schemas_and_the_run_counts(run, capsys):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    code, out, err = run_cli(capsys, "view", run, "--mcap")
    assert code == 0, err
    report, landmarks, n_detections, objects = _run_facts(run)
    keyframes = report["keyframes"]["used"]
    with open(run / "map.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert schema.name in FOXGLOVE_SCHEMAS and schema.encoding == "protobuf", channel.topic
        last = {}
        boxes = 0
        for _, channel, _, message in reader.iter_decoded_messages():
            last[channel.topic] = message
            if channel.topic == "/camera/annotations":
                boxes += len(message.points)
    per_keyframe = ["/tf", "/paths/estimate", "/paths/odometry", "/paths/groundtruth", "/landmarks", "/camera/image",
                    "/camera/calibration", "/camera/annotations"]
    assert {t: counts[t] for t in per_keyframe} == {t: keyframes for t in per_keyframe}
    assert counts["/objects"] == 1 and len(last["/objects"].entities) == len(objects)
    assert boxes == n_detections
    assert len(last["/paths/estimate"].poses) == keyframes
    ids = sorted(e.id for e in last["/landmarks"].entities if e.id.startswith("landmark/"))
    assert ids == sorted(f"landmark/{lm['id']}" for lm in landmarks)
    assert last["/tf"].transforms[0].parent_frame_id == "world" and last["/tf"].transforms[0].child_frame_id == "camera"
    final = read_tum(run / "trajectory.tum").positions[-1]
    t = last["/tf"].transforms[0].translation
    assert np.allclose([t.x, t.y, t.z], final, atol=1e-9)


def test_png_of_two_runs_share_one_plane_and_scale(run, tmp_path, capsys):
    import shutil

    from loss_slam_cli.views.map_png import layers_of_run, shared_view
    from loss_slam_cli.views.run_folder import RunFolder

    other = tmp_path / "other"
    shutil.copytree(run, other)
    shifted = read_tum(other / "trajectory.tum")
    from loss_slam_cli.trajectory import write_tum

    write_tum(other / "trajectory.tum", Trajectory(shifted.timestamps, shifted.positions * 1.5, shifted.quaternions))
    code, out, err = run_cli(capsys, "view", run, other, "--png")
    assert code == 0, err
    assert (run / "map.png").stat().st_size > 10_000 and (other / "map.png").stat().st_size > 10_000
    layers = [layers_of_run(RunFolder(p)) for p in (run, other)]
    both = shared_view(layers)
    alone = shared_view(layers[:1])
    # the window holds the larger run; each run alone would have been drawn at another scale
    assert both.extent != alone.extent and np.allclose(both.plane.up, alone.plane.up)
    assert layers[0].objects and both.plane.source == "gravity"  # the sim knows z is up


def _camera_poses(positions: np.ndarray, up_axis_in_camera: int = 1) -> np.ndarray:
    """Optical-frame cameras (y down) looking along the motion on a horizontal circle of the world x-z plane."""
    poses = np.tile(np.eye(4), (len(positions), 1, 1))
    world_down = np.array([0.0, 1.0, 0.0])  # a camera-frame recording: the world's y points down
    for i, p in enumerate(positions):
        forward = positions[(i + 1) % len(positions)] - p
        forward /= np.linalg.norm(forward)
        right = np.cross(world_down, forward)
        poses[i, :3, :3] = np.stack([right, world_down, forward], axis=1)
        poses[i, :3, 3] = p
    return poses


def test_top_view_of_a_camera_frame_recording_looks_down_not_sideways():
    s = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    positions = np.stack([3 * np.cos(s), 0.05 * np.sin(3 * s), 1.5 * np.sin(s)], axis=1)  # moves in x-z, y ~ height
    traj = Trajectory.from_poses(np.arange(80) / 10, _camera_poses(positions))
    plane = map_plane(traj)
    assert plane.source == "motion" and abs(plane.up @ np.array([0.0, -1.0, 0.0])) > 0.99
    assert plane.up[1] < 0  # seen from above: the cameras' up (-y) side
    uv = plane.project(positions)
    assert np.ptp(uv[:, 0]) > 5.5 and np.ptp(uv[:, 1]) > 2.5  # the whole loop, not its edge
    # walking a straight corridor: no plane in the motion, the cameras' up axis decides
    line = np.stack([np.linspace(0, 5, 50), np.zeros(50), np.zeros(50)], axis=1) + np.array([0, 0.001, 0]) * np.sin(np.arange(50))[:, None]
    poses = np.tile(np.eye(4), (50, 1, 1))
    poses[:, :3, 3] = line
    assert map_plane(Trajectory.from_poses(np.arange(50.0), poses)).source == "camera"


def test_view_errors_are_one_line(run, tmp_path, capsys):
    code, _, err = run_cli(capsys, "view", tmp_path / "missing")
    assert code == 1 and "no such run folder" in err and len(err.strip().splitlines()) == 1
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = run_cli(capsys, "view", empty, "--mcap")
    assert code == 1 and "trajectory.tum" in err
    code, _, err = run_cli(capsys, "view", run, run, "--rrd", tmp_path / "x.rrd")
    assert code == 2 and "one RUN" in err


def test_a_report_older_than_the_trajectory_is_not_this_runs(run, tmp_path):
    import os
    import shutil

    from loss_slam_cli.views.run_folder import RunFolder

    copy = tmp_path / "rerun"
    shutil.copytree(run, copy)
    assert RunFolder(copy).dataset is not None and RunFolder(copy).objects
    stamp = (copy / "trajectory.tum").stat().st_mtime
    os.utime(copy / "report.json", (stamp - 60, stamp - 60))  # slam is rewriting the run: the report is stale
    stale = RunFolder(copy)
    assert stale.report is None and stale.dataset == RunFolder(run).dataset  # the dataset: run.json, this run's record
    (copy / "run.json").unlink()
    stale = RunFolder(copy)
    assert stale.report is None and stale.dataset is None and stale.objects is None


def test_map_png_is_the_picture_of_matplotlibs_own_layout_and_best_legend(run):
    # map.png lays the figure out once and pins the legend where loc="best" put it; the pixels must be those
    # of the figure laid out by matplotlib's constrained-layout engine at every draw
    import io

    import cv2
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from loss_slam_cli.views.map_png import draw_map, layers_of_run, map_png_bytes, shared_view
    from loss_slam_cli.views.run_folder import RunFolder

    layers = layers_of_run(RunFolder(run))
    fig = Figure(figsize=(7.5, 6.5), layout="constrained")
    FigureCanvasAgg(fig)
    draw_map(fig.add_subplot(1, 1, 1), layers, shared_view([layers]))
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    expected, got = (cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR) for png in (buffer.getvalue(), map_png_bytes(layers)))
    assert expected.shape == got.shape == (715, 825, 3)
    assert np.array_equal(expected, got)


def test_matplotlib_can_be_imported_ahead_on_a_thread_of_its_own():
    """slam starts matplotlib's import on a daemon thread so that map.png, drawn last, does not wait for it."""
    import subprocess
    import sys

    script = ("import sys\nfrom loss_slam_cli.views.map_png import import_matplotlib_in_background\n"
              "assert 'matplotlib.figure' not in sys.modules\nthread = import_matplotlib_in_background()\n"
              "thread.join(120)\nprint(thread.daemon, 'matplotlib.figure' in sys.modules, "
              "'matplotlib.backends.backend_agg' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "True", "True"]
