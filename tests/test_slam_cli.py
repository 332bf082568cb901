"""`loss-slam slam` and `loss-slam experiment noise-sweep` end to end on a small sim dataset."""

import json
import shutil
import subprocess
import sys
from dataclasses import dataclass

import pytest

from loss_slam_cli.config import SimConfig
from loss_slam_cli.sim.generate import generate
from loss_slam_cli.trajectory import read_tum


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "loss_slam_cli", *map(str, args)], capture_output=True, text=True, cwd=cwd)


@dataclass
class Outcome:
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def main(capsys):
    """The CLI entry point in-process (one subprocess costs seconds of imports)."""
    from loss_slam_cli import cli as entry

    def call(*args) -> Outcome:
        try:
            entry.main([str(a) for a in args])
            code = 0
        except SystemExit as exc:
            code = int(exc.code or 0)
        out = capsys.readouterr()
        return Outcome(code, out.out, out.err)

    return call


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "room"
    generate(out, SimConfig(seed=2, frames=40, width=160, height=120, objects=10))
    return out


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "tiny"
    generate(out, SimConfig(seed=1, frames=12, width=160, height=120, objects=10))
    return out


def one_line_error(r):
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    return r.stderr


def test_slam_with_oracle_detections_writes_every_output(dataset, tmp_path):
    from evo.tools import file_interface

    run = tmp_path / "run"
    r = cli("slam", dataset, "--detections", "oracle", "--odometry", "noisy-gt:3:1", "--run", run, "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "keyframes" in r.stdout and "DA vs ground truth" in r.stdout
    est = file_interface.read_tum_trajectory_file(str(run / "trajectory.tum"))
    odo = file_interface.read_tum_trajectory_file(str(run / "odometry.tum"))
    assert est.num_poses == odo.num_poses == 40
    assert (est.timestamps == odo.timestamps).all()
    lm = json.loads((run / "landmarks.json").read_text())
    assert lm["schema"] == "loss-slam/landmarks" and lm["version"] == 1 and lm["backend"] == "em"
    first = lm["landmarks"][0]
    assert set(first) >= {"id", "position", "covariance", "latent", "observations", "first_seen", "last_seen", "frames"}
    assert len(first["covariance"]) == 3 and len(first["latent"]) == lm["latent_dim"]
    report = json.loads((run / "report.json").read_text())
    assert report["keyframes"] == {"total": 40, "used": 40, "skipped_no_odometry": 0}
    assert report["keyframes_per_second"] > 0 and report["peak_rss_mb"] > 0
    assert {"loop.association", "loop.isam2_update", "load_detections_and_odometry"} <= set(report["stage_seconds"])
    assert report["da_quality"]["precision"] == 1.0
    completeness, lifecycle = report["map_completeness"], report["lifecycle"]
    # 40 keyframes over 3 laps: some objects are glimpsed in single keyframes 2.8 s apart and never confirm
    assert 0 < completeness["objects_mapped"] <= completeness["objects_detected"] == 10
    assert completeness["spurious_landmarks"] == 0 and completeness["duplicate_landmarks_per_object"] == 0
    assert completeness["discarded_landmarks"] == {"of_objects": lifecycle["discarded_unconfirmed"], "of_nothing": 0}
    assert lifecycle["confirmed"] == report["landmarks"] == len(lm["landmarks"]) == completeness["map_landmarks"]
    assert lifecycle["created"] == sum(lifecycle[k] for k in ("confirmed", "tentative_at_end", "discarded_unconfirmed", "merged"))
    assert set(report["merges"]) == {"counts", "merged"}
    assert report["ape_vs_groundtruth"]["estimate"]["unaligned_rmse_m"] < report["ape_vs_groundtruth"]["odometry"]["unaligned_rmse_m"]
    assert (run / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_slam_is_deterministic_and_reads_the_dataset_odometry(dataset, tmp_path, main):
    outs = []
    for name in ("a", "b"):
        r = main("slam", dataset, "--detections", "oracle", "--backend", "ml", "--run", tmp_path / name,
                "--no-progress", "--no-map-png")
        assert r.returncode == 0, r.stderr
        outs.append((tmp_path / name / "trajectory.tum").read_bytes())
    assert outs[0] == outs[1]
    report = json.loads((tmp_path / "a" / "report.json").read_text())
    assert report["odometry"] == "file" and report["backend"] == "ml"
    # the odometry the run used is the dataset's odometry.txt at the keyframes
    used = read_tum(tmp_path / "a" / "odometry.tum")
    given = read_tum(dataset / "odometry.txt")
    assert abs(used.positions - given.positions).max() < 1e-6


def test_bad_options_are_one_line_errors(dataset, tiny_dataset, tmp_path, main):
    assert "noisy-gt:M" in one_line_error(main("slam", dataset, "--detections", "oracle", "--odometry", "noisy-gt:x", "--run", tmp_path))
    assert "--backend" in one_line_error(main("slam", dataset, "--detections", "oracle", "--backend", "xyz", "--run", tmp_path))
    assert "beta" in one_line_error(main("slam", dataset, "--detections", "oracle", "--beta", "1.5", "--run", tmp_path))
    missing = tmp_path / "none.jsonl"
    assert str(missing) in one_line_error(main("slam", dataset, "--detections", missing, "--run", tmp_path))
    no_oracle = tmp_path / "no_oracle"
    shutil.copytree(tiny_dataset, no_oracle, ignore=shutil.ignore_patterns("detections_oracle.jsonl"))
    assert "no detections_oracle.jsonl" in one_line_error(main("slam", no_oracle, "--detections", "oracle", "--run", tmp_path))


def test_indeterminant_system_is_reported_as_one_line(dataset, tmp_path, monkeypatch, main):
    import gtsam

    import loss_slam_cli.slam.backend as loop

    def bearing_only(pose_key, landmark_key, bearing, measured_range, noise):  # leaves the landmark's depth free
        return gtsam.BearingFactor3D(pose_key, landmark_key, gtsam.Unit3(bearing), gtsam.noiseModel.Isotropic.Sigma(2, 0.01))

    monkeypatch.setattr(loop, "bearing_range_factor", bearing_only)
    err = one_line_error(main("slam", dataset, "--detections", "oracle", "--run", tmp_path, "--no-progress"))
    assert "indeterminant linear system near landmark 0 (first seen at keyframe" in err


def test_noise_sweep_writes_a_table_and_json(dataset, tmp_path, main):
    out = tmp_path / "sweep"
    r = main("experiment", "noise-sweep", dataset, "--detections", "oracle", "--multipliers", "1..2", "--seeds", "2",
            "--variants", "odometry,geometric,ml,em", "--out", out, "--no-progress")
    assert r.returncode == 0, r.stderr
    md = (out / "noise_sweep.md").read_text()
    for row in ("Noisy odometry", "Geometric-only", "Open-set ML", "Open-set EM"):
        assert f"| {row} |" in md
    doc = json.loads((out / "noise_sweep.json").read_text())
    assert doc["schema"] == "loss-slam/noise-sweep" and len(doc["cells"]) == 2 * 2 * 4
    em = doc["summary"]["em"]["2"]
    assert em["ratio_to_odometry"] < 1.0 and em["seeds"] == 2
    assert "multipliers" in one_line_error(main("experiment", "noise-sweep", dataset, "--multipliers", "5..1", "--out", out))


def test_slam_runs_the_front_end_when_the_run_has_no_detections(tiny_dataset, tmp_path, main):
    dataset = tiny_dataset
    cfg = tmp_path / "fast.toml"
    cfg.write_text('[extract]\nencoder = "classic"\npreset = "fast"\n[segment]\npreset = "fast"\n')
    run = tmp_path / "run"
    r = main("--config", cfg, "slam", dataset, "--run", run, "--odometry", "noisy-gt:1", "--no-progress", "--no-map-png")
    assert r.returncode == 0, r.stderr
    assert (run / "features" / "manifest.json").is_file() and (run / "detections.jsonl").is_file()
    report = json.loads((run / "report.json").read_text())
    assert report["detections"]["header_source"] == "segment" and report["keyframes"]["used"] == 12
    cached = sorted((run / "features").glob("frame_*.npz")) + sorted((run / "segments").rglob("frame_*.json"))
    assert len(cached) == 24
    stamps = [p.stat().st_mtime_ns for p in cached]
    trajectory = (run / "trajectory.tum").read_bytes()
    r2 = main("--config", cfg, "slam", dataset, "--run", run, "--odometry", "noisy-gt:1", "--no-progress", "--no-map-png")
    assert r2.returncode == 0, r2.stderr
    # the second run reused every cached feature and segment file, and gave the same trajectory
    assert [p.stat().st_mtime_ns for p in cached] == stamps
    assert (run / "trajectory.tum").read_bytes() == trajectory


def test_slam_front_end_encoder_flag_overrides_the_config(tiny_dataset, tmp_path, main):
    cfg = tmp_path / "fast.toml"
    cfg.write_text('[extract]\nencoder = "dino_vits8"\npreset = "fast"\n[segment]\npreset = "fast"\n')
    run = tmp_path / "run"
    r = main("--config", cfg, "slam", tiny_dataset, "--run", run, "--encoder", "classic",
             "--odometry", "noisy-gt:1", "--no-progress", "--no-map-png")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads((run / "features" / "manifest.json").read_text())["encoder"]["name"] == "classic"
