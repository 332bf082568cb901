"""sample_data/sim_room is what its README's command makes: re-render keyframes and compare with the files."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from loss_slam_cli.config import SimConfig
from loss_slam_cli.datasets import open_sequence
from loss_slam_cli.sim.generate import render_params, robot_trajectory, world_document
from loss_slam_cli.sim.keyframes import render_keyframe
from loss_slam_cli.sim.render import cast, default_intrinsics
from loss_slam_cli.sim.world import make_world
from loss_slam_cli.odometry.noisy_gt import add_odometry_noise
from loss_slam_cli.trajectory import read_tum

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "sim_room"


def sample_config() -> SimConfig:
    return SimConfig(**json.loads((SAMPLE / "objects.json").read_text())["options"])


def test_readme_command_matches_the_recorded_options():
    readme = (SAMPLE.parent / "README.md").read_text()
    cfg = sample_config()
    for flag, value in [("--seed", cfg.seed), ("--frames", cfg.frames), ("--loops", cfg.loops), ("--width", cfg.width),
                        ("--height", cfg.height), ("--objects", cfg.objects), ("--format", cfg.format),
                        ("--odom-noise", f"{cfg.odom_noise:g}"), ("--image-noise", f"{cfg.image_noise:g}"),
                        ("--max-range", f"{cfg.max_range:g}"), ("--camera-height", f"{cfg.camera_height:g}")]:
        assert f"{flag} {value}" in readme
    size = sum(p.stat().st_size for p in SAMPLE.rglob("*") if p.is_file())
    assert size <= 15e6


def test_sample_is_what_the_renderer_makes_now():
    cfg = sample_config()
    world = make_world(cfg.seed, cfg.objects)
    gt = robot_trajectory(world, cfg)
    K = default_intrinsics(cfg.width, cfg.height)
    doc = json.loads((SAMPLE / "objects.json").read_text())
    assert json.loads(json.dumps(world_document(world, cfg, K, gt))) == doc
    assert np.allclose(read_tum(SAMPLE / "groundtruth.txt").poses(), gt.poses(), atol=1e-8)
    odom = add_odometry_noise(gt, cfg.odom_noise, seed=cfg.seed)
    assert np.allclose(read_tum(SAMPLE / "odometry.txt").positions, odom.positions, atol=1e-8)
    seq = open_sequence(SAMPLE)
    assert len(seq) == cfg.frames
    params = render_params(cfg)
    for i in (0, cfg.frames // 2, cfg.frames - 1):  # every keyframe has its own noise stream: any can be checked
        rgb, depth, _ = render_keyframe(world, gt.poses()[i], K, cfg.width, cfg.height, cfg.seed, i, params)
        stored = seq[i]
        assert np.array_equal(stored.rgb, rgb)
        assert np.array_equal(stored.depth, depth, equal_nan=True)
        mask = cv2.imread(str(SAMPLE / f"masks/{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(mask, cast(world, gt.poses()[i], K, cfg.width, cfg.height).owner)
