"""`loss-slam sim` end to end: every format, what lands in OUT, byte-identical reruns, one-line errors."""

import hashlib
import json
import subprocess
import sys
import types
from pathlib import Path

import cv2
import numpy as np
import pytest

from loss_slam_cli.config import SimConfig
from loss_slam_cli.datasets import open_sequence
from loss_slam_cli.detections import read_detections
from loss_slam_cli.errors import UsageError
from loss_slam_cli.sim.generate import FORMATS, check_options, SEQUENCE_NAMES, generate, render_frames, robot_trajectory
from loss_slam_cli.sim.render import default_intrinsics
from loss_slam_cli.sim.world import make_world, read_world
from loss_slam_cli.trajectory import read_tum

TINY = dict(frames=6, width=64, height=48, objects=10)


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "loss_slam_cli", *args], capture_output=True, text=True, cwd=cwd)


def digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def expected_frames():
    cfg = SimConfig(seed=3, **TINY)
    world = make_world(cfg.seed, cfg.objects)
    gt = robot_trajectory(world, cfg)
    frames = render_frames(world, gt, default_intrinsics(cfg.width, cfg.height), cfg, None)
    assert isinstance(frames, types.GeneratorType)  # lazy: one frame at a time
    return list(frames), gt


@pytest.mark.parametrize("fmt", FORMATS)
def test_cli_writes_every_format_and_it_reads_back_as_rendered(tmp_path, fmt, expected_frames):
    out = tmp_path / "world"
    r = run_cli("sim", str(out), "--seed", "3", "--frames", "6", "--width", "64", "--height", "48",
                "--objects", "10", "--format", fmt, "--odom-noise", "2")
    assert r.returncode == 0, r.stderr
    assert "oracle detections" in r.stdout
    for name in ("groundtruth.txt", "odometry.txt", "objects.json", "masks.txt", "detections_oracle.jsonl"):
        assert (out / name).is_file()
    frames, gt = expected_frames
    seq = open_sequence(out / SEQUENCE_NAMES[fmt])
    assert len(seq) == len(frames)
    for want, got in zip(frames, seq):
        assert got.timestamp == pytest.approx(want.timestamp, abs=1e-6)
        assert np.array_equal(got.rgb, want.rgb)
        assert np.array_equal(got.depth, want.depth, equal_nan=True)
        assert np.allclose(got.K, want.K)
    assert np.allclose(read_tum(out / "groundtruth.txt").poses(), gt.poses(), atol=1e-8)
    assert np.allclose(seq.groundtruth.poses(), gt.poses(), atol=1e-8)
    odom = read_tum(out / "odometry.txt")
    assert np.allclose(seq.odometry.positions, odom.positions, atol=1e-8)
    assert not np.allclose(odom.positions, gt.positions, atol=1e-4)
    # masks: one uint16 PNG per keyframe, the object ids of the world
    world = read_world(out / "objects.json")
    ids = {o.id for o in world.objects}
    masks = sorted((out / "masks").glob("*.png"))
    assert len(masks) == len(frames)
    mask = cv2.imread(str(masks[0]), cv2.IMREAD_UNCHANGED)
    assert mask.dtype == np.uint16 and mask.shape == (48, 64)
    assert set(np.unique(mask)) - {0} <= ids


def test_outputs_match_the_world_masks_and_oracle(tmp_path):
    cfg = SimConfig(seed=4, frames=12, width=160, height=120, objects=12)
    res = generate(tmp_path / "w", cfg)
    out = res.out
    doc = json.loads((out / "objects.json").read_text())
    assert doc["camera"]["K"] == np.round(default_intrinsics(160, 120), 9).tolist()
    assert len(doc["objects"]) == 12 and doc["repeated_pairs"] and doc["close_pairs"]
    stamps = [float(line.split()[0]) for line in (out / "masks.txt").read_text().splitlines() if not line.startswith("#")]
    assert np.allclose(stamps, res.groundtruth.timestamps, atol=1e-6)
    dets = read_detections(out / "detections_oracle.jsonl")
    assert dets.header["source"] == "oracle" and len(dets.frames) == 12
    assert res.detections > 0
    for i, f in enumerate(dets.frames):
        mask = cv2.imread(str(out / f"masks/{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        for d in f.objects:
            u, v = d.pixel
            assert (mask == d.gt_object_id).sum() == d.area  # the oracle used the rendered masks
            x0, y0, x1, y1 = d.bbox
            assert mask[y0:y1, x0:x1].max() > 0


def test_640x480_is_possible(tmp_path):
    res = generate(tmp_path / "vga", SimConfig(seed=1, frames=2, width=640, height=480, objects=10))
    frame = open_sequence(res.out)[1]
    assert frame.rgb.shape == (480, 640, 3) and frame.K[0, 0] == 525.0
    assert cv2.imread(str(res.out / "masks/000001.png"), cv2.IMREAD_UNCHANGED).shape == (480, 640)


def test_same_seed_same_bytes_different_seed_different(tmp_path):
    for fmt in ("tum", "rosbag2"):
        cfg = SimConfig(seed=5, format=fmt, **TINY)
        a = digest(generate(tmp_path / f"a_{fmt}", cfg).out)
        b = digest(generate(tmp_path / f"b_{fmt}", cfg).out)
        assert a == b
        c = digest(generate(tmp_path / f"c_{fmt}", SimConfig(seed=6, format=fmt, **TINY)).out)
        assert set(c) == set(a)
        changed = {k for k in a if a[k] != c[k]}
        assert {"objects.json", "groundtruth.txt", "detections_oracle.jsonl"} <= changed
        assert any(k.startswith(("rgb/", "sequence/")) for k in changed)


def test_one_line_errors(tmp_path):
    out = tmp_path / "w"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    for args in (["--frames", "4"], ["--format", "avi"]):
        r = run_cli("sim", str(out), "--width", "32", "--height", "24", *args)
        assert r.returncode == 2, (args, r.stderr)
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    for bad in (dict(frames=1), dict(loops=0), dict(width=8), dict(odom_noise=-1.0)):
        with pytest.raises(UsageError):
            check_options(SimConfig(**bad))
    with pytest.raises(UsageError):
        generate(tmp_path / "crowded", SimConfig(objects=70, frames=3))
    assert (out / "keep.txt").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["w"]  # no temporary folder left behind
    r = run_cli("sim", str(out), "--force", "--frames", "3", "--width", "32", "--height", "24", "--objects", "10")
    assert r.returncode == 0, r.stderr
    assert not (out / "keep.txt").exists() and (out / "rgb.txt").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["w"]


def test_any_keyframe_renders_alone_as_in_the_whole_run():
    from loss_slam_cli.sim.generate import render_params
    from loss_slam_cli.sim.keyframes import render_keyframe

    cfg = SimConfig(seed=8, frames=8, width=64, height=48, objects=10)
    world = make_world(cfg.seed, cfg.objects)
    gt = robot_trajectory(world, cfg)
    K = default_intrinsics(64, 48)
    frames = list(render_frames(world, gt, K, cfg, None))
    rgb, depth, _ = render_keyframe(world, gt.poses()[5], K, 64, 48, cfg.seed, 5, render_params(cfg))
    assert np.array_equal(rgb, frames[5].rgb) and np.array_equal(depth, frames[5].depth, equal_nan=True)
    assert not np.array_equal(frames[4].rgb, frames[5].rgb)
