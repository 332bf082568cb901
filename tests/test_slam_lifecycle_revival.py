"""Dormant landmarks (slam/revival.py) on worlds made for them: an object seen once per lap reaches the map, a
one-off detection does not, and a look-alike 1 m away or another-looking detection at the same place
revives nothing."""

import dataclasses

import numpy as np
import pytest

from loss_slam_cli.config import SimConfig
from loss_slam_cli.detections import FrameDetections
from loss_slam_cli.sim.generate import robot_trajectory
from loss_slam_cli.sim.oracle import oracle_detections
from loss_slam_cli.sim.world import make_world
from slam_helpers import HEIGHT, K, LATENT_DIM, WIDTH, corridor, landmark_of, noisy_odometry, obj, run, with_extra

FRAMES, LOOPS = 120, 4  # 6 s per lap at 5 Hz, like the sample's


def once_per_lap(seed: int = 3, n_objects: int = 10):
    """The sim's room and robot loops (oracle detections); the object seen in the most keyframes is kept only
    in the first keyframe of each lap that sees it: seen once per lap, 6 s apart, past the 2 s window."""
    world = make_world(seed, n_objects)
    gt = robot_trajectory(world, SimConfig(seed=seed, frames=FRAMES, loops=LOOPS, objects=n_objects))
    dets = oracle_detections(world.objects, gt.timestamps, gt.poses(), K, (WIDTH, HEIGHT), seed=seed, max_range=6.0)
    seen = [o.gt_object_id for f in dets for o in f.objects]
    target = max(sorted(set(seen)), key=seen.count)
    kept, laps = [], set()
    for k, f in enumerate(dets):
        lap = k * LOOPS // FRAMES
        objs = []
        for o in f.objects:
            if o.gt_object_id == target:
                if lap in laps:
                    continue
                laps.add(lap)
            objs.append(o)
        kept.append(FrameDetections(f.frame_index, f.timestamp, objs, f.image_size))
    return gt, kept, target


@pytest.fixture(scope="module")
def lap_world():
    return once_per_lap()


def _mapped(result, oid: int) -> list:
    """Map landmarks all of whose detections are of object `oid`."""
    mine = {o.landmark for o in result.observations if o.gt_object_id == oid}
    return [lm for lm in result.landmarks if lm.id in mine
            and all(o.gt_object_id == oid for o in result.observations if o.landmark == lm.id)]


def test_an_object_seen_once_per_lap_is_mapped(lap_world):
    gt, dets, target = lap_world
    odometry = noisy_odometry(gt, 3, seed=1)
    off = run(dets, odometry, "em", revive_window=0.0)
    assert _mapped(off, target) == []  # each lap's sighting expired alone
    result = run(dets, odometry, "em")
    (lm,) = _mapped(result, target)
    assert lm.observations == LOOPS and result.lifecycle["revived"] >= 1
    assert all(r["gt_object_revived"] == r["gt_object_into"] for r in result.revivals)
    # the other objects' map is what it was: one more landmark, the one of the object seen once per lap
    assert len(result.landmarks) == len(off.landmarks) + 1
    assert {o.landmark for o in result.observations if o.gt_object_id == target} == {lm.id}


def test_a_one_off_detection_near_a_dormant_landmark_revives_nothing(lap_world):
    gt, dets, target = lap_world
    odometry = noisy_odometry(gt, 3, seed=1)
    first = next(k for k, f in enumerate(dets) if any(o.gt_object_id == target for o in f.objects))
    sighting = next(o for o in dets[first].objects if o.gt_object_id == target)
    # 4 s later (dormant by then), a detection at the same world point with a latent unlike the object's
    T = gt.poses()
    world = T[first][:3, :3] @ sighting.point + T[first][:3, 3]
    p = T[first + 20][:3, :3].T @ (world - T[first + 20][:3, 3])
    v = np.random.default_rng(7).standard_normal(LATENT_DIM)
    v -= (v @ sighting.latent) * sighting.latent
    other = dataclasses.replace(sighting, latent=v / np.linalg.norm(v), point=p, bearing=p / np.linalg.norm(p),
                                range=float(np.linalg.norm(p)), gt_object_id=None)
    result = run(with_extra(dets, {first + 20: [other]}), odometry, "em")
    assert result.lifecycle["discarded_unconfirmed"] >= 1
    spurious = {o.landmark for o in result.observations if o.gt_object_id is None}
    assert spurious.isdisjoint(lm.id for lm in result.landmarks)  # the one-off detection is not on the map
    assert all(r["gt_object_revived"] == r["gt_object_into"] for r in result.revivals)
    (lm,) = _mapped(result, target)
    assert lm.observations == LOOPS


def test_a_look_alike_1m_away_does_not_revive_the_dormant_landmark():
    # one appearance, 1 m apart, each seen in one keyframe, 4 s apart: the position gate tells them apart
    A, B = obj(1, 5, 0.5, 2.5), obj(2, 5, 1.5, 2.5)
    gt, dets = corridor([A, B], 60, step=0.05, visible=lambda i, o: (o.id, i) in ((1, 10), (2, 30)))
    odometry = noisy_odometry(gt, 2, seed=0)
    result = run(dets, odometry, "em")
    assert result.landmarks == [] and result.revivals == [] and result.lifecycle["discarded_unconfirmed"] == 2
    # the same object seen at keyframes 10 and 30 is revived (the control: the gates are not closed)
    gt, dets = corridor([A], 60, step=0.05, visible=lambda i, o: i in (10, 30))
    result = run(dets, odometry, "em")
    assert len(result.landmarks) == 1 and landmark_of(result, 1) == {result.landmarks[0].id}
    (revival,) = result.revivals
    assert revival["gt_object_revived"] == revival["gt_object_into"] == 1


def test_a_dormant_landmark_is_forgotten_after_the_revive_window():
    A = obj(1, 5, 0.5, 2.5)
    gt, dets = corridor([A], 60, step=0.05, visible=lambda i, o: i in (10, 30))  # 4 s apart
    odometry = noisy_odometry(gt, 2, seed=0)
    assert run(dets, odometry, "em", revive_window=1.5).landmarks == []  # discarded at 2 s, forgotten at 3.5 s
    assert len(run(dets, odometry, "em", revive_window=2.5).landmarks) == 1
