"""Photographed room surfaces (scikit-image's bundled brick / grass / gravel) in the sim."""

import json

import numpy as np
import pytest

from loss_slam_cli.errors import UsageError
from loss_slam_cli.sim.path import loop_trajectory
from loss_slam_cli.sim.photo import PHOTOS, photo_pyramid
from loss_slam_cli.sim.render import default_intrinsics, render
from loss_slam_cli.sim.world import World, make_world

W, H = 160, 120


def test_photos_ship_with_scikit_image():
    for name in PHOTOS:
        levels = photo_pyramid(name)
        assert levels[0].shape == (512, 512) and 0.0 <= levels[0].min() < 0.1 and levels[0].max() > 0.9
        assert levels[-1].shape[0] <= 16


def test_photo_world_has_the_plain_worlds_objects_and_round_trips():
    plain, photo = make_world(7), make_world(7, room_texture="photo")
    assert json.dumps([o.to_json() for o in plain.objects]) == json.dumps([o.to_json() for o in photo.objects])
    ra = photo.room_appearance
    assert ra.photographic and ra.floor.image in PHOTOS and ra.carpet is not None and ra.carpet.image == "grass"
    again = World.from_json(json.loads(json.dumps(photo.to_json())))
    assert json.dumps(again.to_json()) == json.dumps(photo.to_json())
    assert "carpet" not in plain.to_json()["room"] and not plain.room_appearance.photographic
    with pytest.raises(UsageError, match="room-texture"):
        make_world(7, room_texture="marble")


def test_photo_room_renders_textured_and_leaves_objects_alone():
    plain, photo = make_world(7), make_world(7, room_texture="photo")
    K = default_intrinsics(W, H)
    pose = loop_trajectory(12, loops=1).poses()[3]
    rgb_p, depth_p, ids_p = render(plain, pose, K, W, H, np.random.default_rng(1))
    rgb_t, depth_t, ids_t = render(photo, pose, K, W, H, np.random.default_rng(1))
    again, _, _ = render(photo, pose, K, W, H, np.random.default_rng(1))
    assert np.array_equal(rgb_t, again)  # deterministic
    assert np.array_equal(ids_p, ids_t) and np.array_equal(depth_p, depth_t, equal_nan=True)
    obj = ids_t > 0
    assert obj.any() and np.array_equal(rgb_p[obj], rgb_t[obj])
    room = ~obj
    # a photograph has far more texture than the procedural room: local contrast on the room's pixels
    grad = lambda im: np.abs(np.diff(im.astype(np.float32).mean(axis=2), axis=1))[room[:, 1:] & room[:, :-1]]
    assert np.median(grad(rgb_t)) > 2 * np.median(grad(rgb_p))
