"""World constraints of make_world: inside the room, on the floor, apart, clear of the loop, the two DA situations."""

import itertools
import json

import numpy as np
import pytest

from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.sim.world import (
    CLOSE_GAP,
    OBJECT_GAP,
    PATH_CLEARANCE,
    REPEAT_MIN_DISTANCE,
    World,
    _ellipse_distance,
    make_world,
)

CASES = [(0, 20), (1, 10), (2, 30), (7, 15)]


@pytest.mark.parametrize("seed,n", CASES)
def test_objects_inside_room_standing_on_floor_and_apart(seed, n):
    w = make_world(seed, n)
    assert len(w.objects) == n
    assert sorted(o.id for o in w.objects) == list(range(1, n + 1))
    close = {frozenset(p) for p in w.close_pairs}
    for o in w.objects:
        r = o.footprint_radius
        assert abs(o.center[0]) + r <= w.room[0] / 2
        assert abs(o.center[1]) + r <= w.room[1] / 2
        assert o.center[2] == pytest.approx(o.size[2] / 2)  # lowest point on the floor
        assert o.size[2] < w.room[2]
        assert _ellipse_distance(o.center, *w.loop) >= r + PATH_CLEARANCE - 1e-9
        if o.shape in ("cylinder", "sphere"):
            assert o.size[0] == o.size[1]
        if o.shape == "sphere":
            assert o.size[0] == o.size[2]
    for a, b in itertools.combinations(w.objects, 2):
        gap = np.linalg.norm(a.center[:2] - b.center[:2]) - a.footprint_radius - b.footprint_radius
        if frozenset((a.id, b.id)) in close:
            assert CLOSE_GAP[0] - 1e-9 <= gap <= CLOSE_GAP[1] + 1e-9
        else:
            assert gap >= OBJECT_GAP - 1e-9


@pytest.mark.parametrize("seed,n", CASES)
def test_repeated_appearances_far_apart_and_close_pairs_differ(seed, n):
    w = make_world(seed, n)
    assert len(w.repeated_pairs) >= 1 and len(w.close_pairs) >= 1
    uses: dict[int, list[int]] = {}
    for o in w.objects:
        uses.setdefault(o.appearance_id, []).append(o.id)
    shared = {tuple(sorted(ids)) for ids in uses.values() if len(ids) > 1}
    assert shared == {tuple(sorted(p)) for p in w.repeated_pairs}  # only the recorded pairs share an appearance
    assert all(len(ids) <= 2 for ids in uses.values())
    for i, j in w.repeated_pairs:
        a, b = w.object(i), w.object(j)
        assert a.appearance_id == b.appearance_id
        assert np.linalg.norm(a.center[:2] - b.center[:2]) >= REPEAT_MIN_DISTANCE
    for i, j in w.close_pairs:
        a, b = w.object(i), w.object(j)
        assert a.appearance_id != b.appearance_id
        assert np.linalg.norm(a.center[:2] - b.center[:2]) < 1.2


def test_appearances_are_distinct_textures_and_salient():
    w = make_world(3, 30)
    keys = {(a.pattern, tuple(np.round(a.colors.ravel(), 3))) for a in w.appearances}
    assert len(keys) == len(w.appearances)
    assert len({a.pattern for a in w.appearances}) >= 4  # textures, not only flat colours
    import colorsys

    for a in w.appearances:
        sat = max(colorsys.rgb_to_hsv(*c)[1] for c in a.colors)
        assert sat >= 0.8
    ra = w.room_appearance
    for room_app in (ra.floor, ra.walls, ra.ceiling):
        assert max(colorsys.rgb_to_hsv(*c)[1] for c in room_app.colors) < 0.15  # the background is muted
        assert np.abs(room_app.colors[0] - room_app.colors[1]).max() < 0.1  # and low-contrast


def test_same_seed_same_world_and_json_round_trip():
    a, b = make_world(5, 20), make_world(5, 20)
    assert json.dumps(a.to_json()) == json.dumps(b.to_json())
    assert json.dumps(make_world(6, 20).to_json()) != json.dumps(a.to_json())
    back = World.from_json(json.loads(json.dumps(a.to_json())))
    assert json.dumps(back.to_json()) == json.dumps(a.to_json())
    doc = a.to_json()
    assert doc["repeated_pairs"][0]["distance"] >= REPEAT_MIN_DISTANCE
    assert set(doc["close_pairs"][0]) == {"objects", "appearance_ids", "distance"}


def test_bad_requests_are_usage_errors():
    with pytest.raises(UsageError):
        make_world(0, 0)
    with pytest.raises(UsageError):
        make_world(0, 4, n_repeated_pairs=2, n_close_pairs=2)
    with pytest.raises(UsageError):
        make_world(0, 60, room=(4.0, 3.0, 2.5), loop=(1.0, 0.6))
    with pytest.raises(InputError):
        World.from_json({"schema": "something else"})


@pytest.mark.parametrize("seed,n", CASES)
def test_every_object_is_in_the_forward_cameras_view_from_part_of_the_loop(seed, n):
    from loss_slam_cli.sim.world import MIN_VIEW_FRACTION, view_fraction

    w = make_world(seed, n)
    for o in w.objects:
        assert view_fraction(o.center, w.loop) >= MIN_VIEW_FRACTION
    assert view_fraction(np.zeros(2), w.loop) == 0.0  # the room's centre is always to the side


def test_all_three_shapes_in_equal_shares():
    from collections import Counter

    for seed, n in CASES:
        counts = Counter(o.shape for o in make_world(seed, n).objects)
        assert set(counts) == {"box", "cylinder", "sphere"}
        assert max(counts.values()) - min(counts.values()) <= 1


def test_the_pair_distances_can_be_asked_for():
    w = make_world(11, 14, close_gap=(0.0, 0.01), repeat_min_distance=5.0)
    for i, j in w.close_pairs:
        a, b = w.object(i), w.object(j)
        gap = np.linalg.norm(a.center[:2] - b.center[:2]) - a.footprint_radius - b.footprint_radius
        assert 0.0 <= gap <= 0.01 + 1e-9
    for i, j in w.repeated_pairs:
        assert np.linalg.norm(w.object(i).center[:2] - w.object(j).center[:2]) >= 5.0
