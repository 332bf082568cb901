"""The renderer against analytic geometry: planes, spheres, masks, back-projection, noise and holes."""

import math

import numpy as np
import pytest

from loss_slam_cli.sim.path import loop_trajectory
from loss_slam_cli.sim.render import RenderParams, default_intrinsics, quantise_depth, render
from loss_slam_cli.sim.world import SimObject, make_world

from sim_helpers import NOISE_FREE, look, one_object_world, pixel_rays, surface_distance

W, H = 160, 120
K = default_intrinsics(W, H)
QUANT = 1 / 5000


def test_wall_and_floor_depth_match_the_planes():
    world = one_object_world(None)
    cam_h = 1.0
    rgb, depth, ids = render(world, look(0.0, 0.0, cam_h), K, W, H, np.random.default_rng(0), NOISE_FREE)
    assert rgb.dtype == np.uint8 and rgb.shape == (H, W, 3)
    assert depth.dtype == np.float32 and ids.dtype == np.uint16 and not ids.any()
    rays = pixel_rays(K, W, H)
    # the camera looks along +x at the east wall x = 4: a plane square to the optical axis has depth 4 everywhere
    # it is seen; the floor z = 0 is 1 m below: depth = cam_h / ray_y where the ray goes down
    wall_x = world.room[0] / 2
    t_floor = np.where(rays[..., 1] > 0, cam_h / np.maximum(rays[..., 1], 1e-12), np.inf)
    t_ceiling = np.where(rays[..., 1] < 0, (world.room[2] - cam_h) / np.maximum(-rays[..., 1], 1e-12), np.inf)
    t_side = np.where(rays[..., 0] != 0, (world.room[1] / 2) / np.abs(rays[..., 0]), np.inf)
    expected = np.minimum.reduce([np.full((H, W), wall_x), t_floor, t_ceiling, t_side])
    assert np.abs(depth - expected).max() <= QUANT
    on_wall = expected == wall_x
    assert on_wall.sum() > 0.3 * W * H and np.all(depth[on_wall] == np.float32(4.0))


def test_sphere_depth_and_mask_match_the_analytic_sphere():
    r = 0.3
    c = np.array([2.0, 0.25, 0.6])
    obj = SimObject(1, 1, "sphere", c, np.full(3, 2 * r), 0.0)
    world = one_object_world(obj)
    T = look(0.0, 0.0, 0.6)
    _, depth, ids = render(world, T, K, W, H, np.random.default_rng(0), NOISE_FREE)
    rays = pixel_rays(K, W, H).reshape(-1, 3) @ T[:3, :3].T
    o = T[:3, 3]
    a = (rays * rays).sum(1)
    b = 2 * rays @ (o - c)
    disc = b * b - 4 * a * ((o - c) @ (o - c) - r * r)
    hit = disc >= 0
    t = np.where(hit, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.nan).reshape(H, W)
    mask = ids == 1
    assert (mask != hit.reshape(H, W)).sum() <= 2  # at most a rim pixel decided by float32 rounding
    both = mask & hit.reshape(H, W)
    assert np.abs(depth[both] - t[both]).max() <= QUANT
    centre_pixel = K @ (T[:3, :3].T @ (c - o))
    u, v = np.rint(centre_pixel[:2] / centre_pixel[2]).astype(int)
    assert mask[v, u]
    # the nearest point of the sphere along the centre's ray; depth is its camera z
    forward = T[:3, 2]
    assert depth[v, u] == pytest.approx((np.linalg.norm(c - o) - r) * forward @ (c - o) / np.linalg.norm(c - o), abs=2e-3)


def test_box_mask_is_the_projected_box():
    from matplotlib.path import Path as Polygon
    from scipy.spatial import ConvexHull

    obj = SimObject(7, 1, "box", np.array([2.5, -0.2, 0.3]), np.array([0.5, 0.3, 0.6]), 0.6)
    world = one_object_world(obj)
    T = look(0.0, 0.0, 0.9)
    _, _, ids = render(world, T, K, W, H, np.random.default_rng(0), NOISE_FREE)
    h = obj.half_size
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    world_pts = corners @ obj.rotation().T + obj.center
    cam = (world_pts - T[:3, 3]) @ T[:3, :3]
    uv = (cam @ K.T)[:, :2] / cam[:, 2:3]
    hull = Polygon(uv[ConvexHull(uv).vertices])
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    projected = hull.contains_points(np.stack([u.ravel(), v.ravel()], axis=1)).reshape(H, W)
    mask = ids == 7
    assert mask.sum() > 300
    assert (mask != projected).sum() <= 0.02 * mask.sum()  # only pixel centres on the outline may differ
    assert set(np.unique(ids)) == {0, 7}


@pytest.mark.parametrize("seed", [0, 1])
def test_back_projected_depth_lands_on_the_object_surface(seed):
    world = make_world(seed, 20)
    poses = loop_trajectory(40, 1, axes=world.loop).poses()
    rng = np.random.default_rng(seed)
    rays = pixel_rays(K, W, H)
    checked = set()
    for T in poses[::4]:
        _, depth, ids = render(world, T, K, W, H, rng)
        for oid in np.unique(ids[ids > 0]):
            sel = (ids == oid) & np.isfinite(depth)
            if sel.sum() < 20:
                continue
            z = depth[sel].astype(float)
            p_cam = rays[sel] * z[:, None]
            p_world = p_cam @ T[:3, :3].T + T[:3, 3]
            sdf = surface_distance(world.object(int(oid)), p_world)
            sigma = 0.0012 + 0.0019 * (z - 0.4) ** 2
            # along the ray the depth error is sigma; the surface distance is at most that (plus quantisation)
            assert np.all(np.abs(sdf) <= 5 * sigma * np.linalg.norm(rays[sel], axis=1) + QUANT + 1e-4)
            assert np.median(np.abs(sdf)) < 2 * np.median(sigma)
            checked.add(int(oid))
    assert len(checked) >= 5


def test_depth_noise_follows_the_kinect_model_and_is_quantised():
    world = one_object_world(None)
    params = RenderParams(dropout=0.0, edge_dropout=0.0, disparity_step=0.0)
    T = look(2.0, 0.0, 1.3)  # 2 m from the east wall
    depths = np.stack([render(world, T, K, W, H, np.random.default_rng(i), params)[1] for i in range(4)])
    centre = depths[:, H // 2 - 10:H // 2 + 10, W // 2 - 10:W // 2 + 10]
    sigma = 0.0012 + 0.0019 * (2.0 - 0.4) ** 2
    assert np.nanstd(centre - 2.0) == pytest.approx(sigma, rel=0.1)
    assert abs(np.nanmean(centre) - 2.0) < 3 * sigma / math.sqrt(centre.size)
    # with the disparity steps (the default): depth sits on the grid b f / (k / 8) and the spread grows a little
    stepped = render(world, T, K, W, H, np.random.default_rng(0), RenderParams(dropout=0.0, edge_dropout=0.0))[1]
    patch = stepped[H // 2 - 20:H // 2 + 20, W // 2 - 20:W // 2 + 20].astype(np.float64)
    k = 43.5 / patch / 0.125
    assert np.all(np.abs(k - np.round(k)) < 0.01)
    step = 2.0**2 * 0.125 / 43.5
    assert np.std(patch - 2.0) == pytest.approx(math.hypot(sigma, step / math.sqrt(12)), rel=0.15)
    k = depths[np.isfinite(depths)].astype(np.float64) * 5000
    assert np.all(np.abs(k - np.round(k)) < 1e-3)
    # exactly what a TUM 16-bit PNG reads back as
    raw = np.round(depths[np.isfinite(depths)] * 5000).astype(np.uint16)
    assert np.array_equal(raw.astype(np.float32) / np.float32(5000), depths[np.isfinite(depths)])
    assert np.array_equal(quantise_depth(np.array([1.23456789])), np.array([1.2346], dtype=np.float32))


def test_holes_beyond_range_at_grazing_angles_and_random():
    world = one_object_world(None)
    T = look(-3.5, 0.0, 1.0)  # 7.5 m from the east wall, floor seen at grazing angles far away
    params = RenderParams(max_range=6.0, dropout=0.0, edge_dropout=0.0, grazing_angle=80.0)
    _, depth, _ = render(world, T, K, W, H, np.random.default_rng(0), NOISE_FREE)
    far = depth > 6.0
    assert far.any()
    _, holes, _ = render(world, T, K, W, H, np.random.default_rng(0), params)
    assert np.all(np.isnan(holes[far]))
    rays = pixel_rays(K, W, H)
    t_floor = np.where(rays[..., 1] > 0, 1.0 / np.maximum(rays[..., 1], 1e-12), np.inf)
    t_walls = np.minimum((world.room[0] / 2 + 3.5) / np.maximum(rays[..., 2], 1e-12),
                         (world.room[1] / 2) / np.maximum(np.abs(rays[..., 0]), 1e-12))
    floor = (t_floor < t_walls - 0.05) & (depth < 6.0)
    incidence = np.degrees(np.arccos(rays[..., 1] / np.linalg.norm(rays, axis=-1)))  # angle to the floor normal
    assert np.all(np.isnan(holes[floor & (incidence > 80.5)]))
    assert np.all(np.isfinite(holes[floor & (incidence < 79.5)]))
    _, dropped, _ = render(world, look(0, 0, 1.0), K, W, H, np.random.default_rng(0),
                           RenderParams(dropout=0.2, edge_dropout=0.0, grazing_angle=90.0))
    assert np.isnan(dropped).mean() == pytest.approx(0.2, abs=0.02)


def test_texture_is_attached_to_the_object():
    """Turn the object and the camera together about the object's axis: its pixels do not change."""
    base = SimObject(1, 1, "box", np.array([1.0, 0.5, 0.3]), np.array([0.4, 0.3, 0.6]), 0.2)
    flat = RenderParams(ambient=1.0, rgb_noise=0.0, dropout=0.0, edge_dropout=0.0)
    images = []
    for turn in (0.0, 0.7):
        obj = SimObject(1, 1, "box", base.center, base.size, base.yaw + turn)
        ang = math.pi + turn
        cam = base.center[:2] + 1.5 * np.array([math.cos(ang), math.sin(ang)])
        T = look(cam[0], cam[1], 0.5, heading=turn)
        rgb, _, ids = render(one_object_world(obj, "stripes"), T, K, W, H, np.random.default_rng(0), flat)
        images.append((rgb, ids))
    (a, ia), (b, ib) = images
    assert (ia == 1).sum() > 500
    same = (ia == 1) & (ib == 1)
    assert (ia != ib).sum() <= 2
    assert np.mean(np.all(a[same] == b[same], axis=1)) > 0.99
    assert len(np.unique(a[same].reshape(-1, 3), axis=0)) >= 2  # the stripes are there


def test_same_rng_same_image_and_noise_depends_on_rng():
    world = make_world(0, 20)
    T = loop_trajectory(10, 1, axes=world.loop).poses()[3]
    a = render(world, T, K, W, H, np.random.default_rng(4))
    b = render(world, T, K, W, H, np.random.default_rng(4))
    c = render(world, T, K, W, H, np.random.default_rng(5))
    for x, y in zip(a, b):
        assert x.tobytes() == y.tobytes()
    assert a[0].tobytes() != c[0].tobytes()
    assert np.array_equal(a[2], c[2])  # the instance ids are noise-free
