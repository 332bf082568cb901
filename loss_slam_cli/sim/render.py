"""Ray-cast RGB-D rendering of a `World` (numpy, vectorised over pixels).

One ray per pixel centre: pixel (u, v) looks along K^-1 [u, v, 1] in the camera optical frame
(x right, y down, z forward). The ray directions are kept with a camera-z component of 1, so the ray
parameter of a hit *is* its depth z. Each object is tested only against the rays inside the image box of
its bounding sphere, and the nearest hit wins. Then, per pixel: the surface normal, the albedo of the
procedural texture (object frame for objects, world frame for the room), Lambertian shading from one
fixed directional light plus ambient, 8-bit image noise; depth gets the Kinect noise model
sigma(z) = a + b (z - z0)^2, then the steps of a disparity sensor (depth = b f / d, d in 1/8 px), holes
(random dropout, object outlines, grazing angles, outside [min_range, max_range]), and is finally
quantised to multiples of 1/depth_scale m, so that TUM 16-bit PNGs (depth_scale 5000) and 32-bit float
bag images hold it exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from loss_slam_cli.sim.world import PHOTO, Appearance, SimObject, World
from loss_slam_cli.transforms import invert


@dataclass(frozen=True)
class RenderParams:
    ambient: float = 0.5
    light_direction: tuple[float, float, float] = (0.4, 0.25, 1.0)  # towards the light, world frame
    rgb_noise: float = 2.0  # std of the image noise, 8-bit levels
    depth_noise: tuple[float, float, float] = (0.0012, 0.0019, 0.4)  # a, b, z0 of sigma(z) = a + b (z - z0)^2
    min_range: float = 0.4  # m; nearer is a hole (as on a Kinect)
    max_range: float = 6.0  # m; farther is a hole
    grazing_angle: float = 80.0  # degrees between the ray and the normal beyond which depth is a hole
    dropout: float = 0.01  # probability of a random depth hole
    edge_dropout: float = 0.5  # probability of a hole on an object's outline
    # a structured-light sensor measures disparity in steps of disparity_step px; depth = baseline_focal / disparity
    # (Kinect: 7.5 cm x 580 px, 1/8 px), so depth comes in steps of ~z^2 / 350 m. 0 = no disparity steps.
    disparity_step: float = 0.125
    baseline_focal: float = 43.5  # m px
    depth_scale: float = 5000.0  # depth is a multiple of 1 / depth_scale m


DEFAULT_PARAMS = RenderParams()


def quantise_depth(z: np.ndarray, depth_scale: float = 5000.0) -> np.ndarray:
    """Round metres to multiples of 1/depth_scale; float32, exactly what uint16 / depth_scale reads back as."""
    k = np.round(np.asarray(z, dtype=np.float64) * depth_scale).astype(np.float32)  # exact: k < 2^24
    return k / np.float32(depth_scale)  # float32 division, as the readers divide


@lru_cache(maxsize=8)
def _camera_rays(fx: float, fy: float, cx: float, cy: float, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """x and y of the camera-frame ray through each pixel centre (z = 1), float32 (H, W) each."""
    u = ((np.arange(width, dtype=np.float64) - cx) / fx).astype(np.float32)
    v = ((np.arange(height, dtype=np.float64) - cy) / fy).astype(np.float32)
    rx = np.ascontiguousarray(np.broadcast_to(u[None, :], (height, width)))
    ry = np.ascontiguousarray(np.broadcast_to(v[:, None], (height, width)))
    rx.setflags(write=False)
    ry.setflags(write=False)
    return rx, ry


def camera_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) ray directions in the camera frame, z component 1 (float64)."""
    rx, ry = _camera_rays(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height))
    return np.stack([rx, ry, np.ones_like(rx)], axis=-1).astype(np.float64)


@dataclass
class Rays:
    """World-frame rays of one view: a common origin and per-pixel directions (float32 (H, W) per axis,
    unnormalised: the camera-z component is 1, so a ray parameter is a depth)."""

    origin: tuple[float, float, float]
    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray

    @classmethod
    def of_view(cls, T_world_cam: np.ndarray, K: np.ndarray, width: int, height: int) -> "Rays":
        rx, ry = _camera_rays(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height))
        R = [[float(v) for v in row] for row in T_world_cam[:3, :3]]
        d = [R[i][0] * rx + R[i][1] * ry + np.float32(R[i][2]) for i in range(3)]
        o = tuple(float(v) for v in T_world_cam[:3, 3])
        return cls(o, d[0], d[1], d[2])  # type: ignore[arg-type]

    def window(self, box: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v0, v1, u0, u1 = box
        return self.dx[v0:v1, u0:u1], self.dy[v0:v1, u0:u1], self.dz[v0:v1, u0:u1]


# ---------------------------------------------------------------------------------------------
# intersections, in the object frame: origin o (3 floats), directions (x, y, z) arrays; inf = no hit


def _hit_box(o: tuple[float, float, float], d: tuple[np.ndarray, ...], half: np.ndarray) -> np.ndarray:
    t_near = t_far = None
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(3):
            inv = 1.0 / d[k]
            t1 = (float(-half[k]) - o[k]) * inv
            t2 = (float(half[k]) - o[k]) * inv
            lo, hi = np.fmin(t1, t2), np.fmax(t1, t2)
            t_near = lo if t_near is None else np.fmax(t_near, lo)
            t_far = hi if t_far is None else np.fmin(t_far, hi)
    assert t_near is not None and t_far is not None
    return np.where((t_far >= t_near) & (t_near > 0), t_near, np.float32(np.inf))


def _hit_cylinder(o: tuple[float, float, float], d: tuple[np.ndarray, ...], radius: float, half_h: float) -> np.ndarray:
    dx, dy, dz = d
    a = dx * dx + dy * dy
    b = 2.0 * (o[0] * dx + o[1] * dy)
    c = o[0] ** 2 + o[1] ** 2 - radius**2
    disc = b * b - 4.0 * c * a
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-b - np.sqrt(disc)) / (2.0 * a)
        side_ok = (disc >= 0) & (t_side > 0) & (np.abs(o[2] + t_side * dz) <= half_h)
        t = np.where(side_ok, t_side, np.float32(np.inf))
        if abs(o[2]) <= half_h:  # the eye is level with the side: no cap faces it
            return t
        # the cap that faces the eye: the top one when the eye is above it
        cap_z = half_h if o[2] > half_h else -half_h
        t_cap = (cap_z - o[2]) / dz
        xc, yc = o[0] + t_cap * dx, o[1] + t_cap * dy
        cap_ok = (t_cap > 0) & (xc * xc + yc * yc <= radius**2) & (t_cap < t)
    return np.where(cap_ok, t_cap, t)


def _hit_sphere(o: tuple[float, float, float], d: tuple[np.ndarray, ...], radius: float) -> np.ndarray:
    dx, dy, dz = d
    a = dx * dx + dy * dy + dz * dz
    b = 2.0 * (o[0] * dx + o[1] * dy + o[2] * dz)
    c = o[0] ** 2 + o[1] ** 2 + o[2] ** 2 - radius**2
    disc = b * b - 4.0 * c * a
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / (2.0 * a)
    return np.where((disc >= 0) & (t > 0), t, np.float32(np.inf))


def _to_object_frame(obj: SimObject, origin: tuple[float, float, float], dx: np.ndarray, dy: np.ndarray,
                     dz: np.ndarray) -> tuple[tuple[float, float, float], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    ox, oy, oz = (origin[k] - float(obj.center[k]) for k in range(3))
    o = (c * ox + s * oy, -s * ox + c * oy, oz)
    return o, (c * dx + s * dy, -s * dx + c * dy, dz)


def intersect(obj: SimObject, o_world: tuple[float, float, float], dx: np.ndarray, dy: np.ndarray,
              dz: np.ndarray) -> np.ndarray:
    """Ray parameter of each ray's first hit with the object (inf where none)."""
    o, d = _to_object_frame(obj, o_world, dx, dy, dz)
    h = obj.half_size
    if obj.shape == "box":
        return _hit_box(o, d, h)
    if obj.shape == "cylinder":
        return _hit_cylinder(o, d, float(h[0]), float(h[2]))
    return _hit_sphere(o, d, float(h[0]))


def object_normals(obj: SimObject, p_local: np.ndarray) -> np.ndarray:
    """Outward unit normals (object frame) at surface points (N,3) in the object frame."""
    h = obj.half_size
    if obj.shape == "box":
        axis = np.argmax(np.abs(p_local) / h, axis=1)
        n = np.zeros_like(p_local)
        rows = np.arange(len(p_local))
        n[rows, axis] = np.sign(p_local[rows, axis])
        return n
    if obj.shape == "cylinder":
        radial = np.hypot(p_local[:, 0], p_local[:, 1]) / h[0]
        on_cap = np.abs(p_local[:, 2]) / h[2] > radial
        n = p_local.copy()
        n[:, 2] = 0.0
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        n[on_cap] = 0.0
        n[on_cap, 2] = np.sign(p_local[on_cap, 2])
        return n
    return p_local / np.linalg.norm(p_local, axis=1, keepdims=True)


# room faces: 2 * axis + (1 where the ray runs towards +axis): 0 west, 1 east, 2 south, 3 north, 4 floor, 5 ceiling
FLOOR, CEILING = 4, 5


def _room_hit(rays: Rays, room: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exit distance of every ray from inside the room box, and the face it leaves through."""
    lo = (-room[0] / 2, -room[1] / 2, 0.0)
    hi = (room[0] / 2, room[1] / 2, room[2])
    ts = []
    with np.errstate(divide="ignore", invalid="ignore"):
        for k, d in enumerate((rays.dx, rays.dy, rays.dz)):
            bound = np.where(d > 0, np.float32(hi[k] - rays.origin[k]), np.float32(lo[k] - rays.origin[k]))
            ts.append(np.abs(bound / d))
    tx, ty, tz = ts
    t = np.minimum(np.minimum(tx, ty), tz)
    axis = np.where((tx <= ty) & (tx <= tz), 0, np.where(ty <= tz, 1, 2)).astype(np.uint8)
    d_axis = np.where(axis == 0, rays.dx, np.where(axis == 1, rays.dy, rays.dz))
    face = 2 * axis + (d_axis > 0).astype(np.uint8)
    return t, face


def _image_box(obj: SimObject, T_cam_world: np.ndarray, K: np.ndarray, width: int, height: int,
               near: float = 1e-3) -> tuple[int, int, int, int] | None:
    """Pixel rows/cols [v0, v1) x [u0, u1) that may see the object (its bounding sphere), or None."""
    c = T_cam_world[:3, :3] @ obj.center + T_cam_world[:3, 3]
    r = obj.bounding_radius
    if c[2] + r <= 0:
        return None
    if c[2] - r <= near:
        return 0, height, 0, width
    xs = np.array([(c[0] - r) / (c[2] - r), (c[0] - r) / (c[2] + r), (c[0] + r) / (c[2] - r), (c[0] + r) / (c[2] + r)])
    ys = np.array([(c[1] - r) / (c[2] - r), (c[1] - r) / (c[2] + r), (c[1] + r) / (c[2] - r), (c[1] + r) / (c[2] + r)])
    u0 = max(0, math.floor(K[0, 0] * xs.min() + K[0, 2]))
    u1 = min(width, math.ceil(K[0, 0] * xs.max() + K[0, 2]) + 1)
    v0 = max(0, math.floor(K[1, 1] * ys.min() + K[1, 2]))
    v1 = min(height, math.ceil(K[1, 1] * ys.max() + K[1, 2]) + 1)
    if u0 >= u1 or v0 >= v1:
        return None
    return v0, v1, u0, u1


@dataclass
class Hits:
    """Noise-free geometry of one view: depth z (= ray parameter, float32 (H, W)), owner (uint16: 0 room, else
    the object id), the room face behind each pixel, the rays and each visible object's image box."""

    z: np.ndarray
    owner: np.ndarray
    face: np.ndarray
    rays: Rays
    boxes: dict[int, tuple[int, int, int, int]]


def cast(world: World, T_world_cam: np.ndarray, K: np.ndarray, width: int, height: int) -> Hits:
    """The nearest surface along every pixel's ray."""
    rays = Rays.of_view(T_world_cam, K, width, height)
    z, face = _room_hit(rays, world.room)
    owner = np.zeros((height, width), dtype=np.uint16)
    T_cam_world = invert(T_world_cam)
    boxes = {}
    for obj in world.objects:
        box = _image_box(obj, T_cam_world, K, width, height)
        if box is None:
            continue
        v0, v1, u0, u1 = box
        t_obj = intersect(obj, rays.origin, *rays.window(box))
        z_sub, owner_sub = z[v0:v1, u0:u1], owner[v0:v1, u0:u1]
        nearer = t_obj < z_sub
        if nearer.any():
            z_sub[nearer] = t_obj[nearer]
            owner_sub[nearer] = obj.id
            boxes[obj.id] = box
    return Hits(z, owner, face, rays, boxes)


def _light(params: RenderParams) -> np.ndarray:
    light = np.asarray(params.light_direction, dtype=np.float64)
    return light / np.linalg.norm(light)


def _face_shades(params: RenderParams) -> np.ndarray:
    """(6,) Lambertian shade of each room face (see FLOOR, CEILING) under the fixed light."""
    light = _light(params)
    out = np.zeros(6, dtype=np.float32)
    for f in range(6):
        axis, positive = divmod(f, 2)
        normal_dot_light = -light[axis] if positive else light[axis]
        out[f] = params.ambient + (1.0 - params.ambient) * max(0.0, normal_dot_light)
    return out


def _photo_albedo(app: Appearance, u: np.ndarray, v: np.ndarray, texel_m: np.ndarray) -> np.ndarray:
    """(N, 3) albedo of a photo texture at surface coordinates (u, v) m; texel_m: metres one pixel covers."""
    from loss_slam_cli.sim.photo import photo_pyramid, sample_photo

    width = photo_pyramid(app.image)[0].shape[1]
    g = sample_photo(app.image, u, v, app.scale, texel_m * (width / app.scale))[:, None]
    c0, c1 = app.colors.astype(np.float32)
    return c0 + (c1 - c0) * g


def _albedo(app: Appearance, p: tuple[np.ndarray, ...], uv: tuple[np.ndarray, np.ndarray], texel_m: np.ndarray) -> np.ndarray:
    if app.pattern == PHOTO:
        return _photo_albedo(app, uv[0], uv[1], texel_m)
    return np.where(app.select(*p)[:, None], app.colors[1], app.colors[0]).astype(np.float32)


def _photo_room_radiance(world: World, hits: Hits, params: RenderParams, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`_room_radiance` for a room with photographed surfaces (and a rug on the floor)."""
    ra = world.room_appearance
    assert ra is not None
    r = hits.rays
    p = [r.origin[k] + hits.z * d for k, d in enumerate((r.dx, r.dy, r.dz))]
    face = hits.face
    d_norm = np.sqrt(r.dx * r.dx + r.dy * r.dy + r.dz * r.dz)
    axis = face >> 1
    d_axis = np.where(axis == 0, r.dx, np.where(axis == 1, r.dy, r.dz))
    cos_inc = np.abs(d_axis) / d_norm
    # metres of surface one pixel spans: distance / focal length, stretched by the incidence
    texel_m = hits.z * d_norm / float(K[0, 0]) / np.maximum(cos_inc, 0.05)
    albedo = np.zeros(face.shape + (3,), dtype=np.float32)
    on_floor = face == FLOOR
    if ra.carpet is not None and ra.carpet_box is not None:
        x0, y0, x1, y1 = ra.carpet_box
        on_carpet = on_floor & (p[0] >= x0) & (p[0] <= x1) & (p[1] >= y0) & (p[1] <= y1)
        on_floor &= ~on_carpet
    else:
        on_carpet = np.zeros(face.shape, dtype=bool)
    groups = [(on_floor, ra.floor, (0, 1)), (on_carpet, ra.carpet, (0, 1)), (face == CEILING, ra.ceiling, (0, 1)),
              (axis == 0, ra.walls, (1, 2)), (axis == 1, ra.walls, (0, 2))]
    for sel, app, (a, b) in groups:
        if app is None or not sel.any():
            continue
        pts = tuple(c[sel] for c in p)
        albedo[sel] = _albedo(app, pts, (pts[a], pts[b]), texel_m[sel])
    shade = _face_shades(params)[face][..., None]
    return albedo * shade * np.float32(255.0), cos_inc


def _room_radiance(world: World, hits: Hits, params: RenderParams, K: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Shaded colour (H, W, 3, 0..255 float32) and cos(incidence) of the room behind every pixel."""
    ra = world.room_appearance
    assert ra is not None
    if ra.photographic and K is not None:
        return _photo_room_radiance(world, hits, params, K)
    r = hits.rays
    px, py, pz = (r.origin[k] + hits.z * d for k, d in enumerate((r.dx, r.dy, r.dz)))
    face = hits.face
    floor = face == FLOOR
    ceiling = face == CEILING
    sel = np.where(floor, ra.floor.select(px, py, pz),
                   np.where(ceiling, ra.ceiling.select(px, py, pz), ra.walls.select(px, py, pz)))
    light = _light(params)
    lut = np.zeros((12, 3), dtype=np.float32)
    for f in range(6):
        axis, positive = divmod(f, 2)
        normal_dot_light = -light[axis] if positive else light[axis]
        shade = params.ambient + (1.0 - params.ambient) * max(0.0, normal_dot_light)
        app = ra.floor if f == FLOOR else ra.ceiling if f == CEILING else ra.walls
        lut[2 * f] = app.colors[0] * shade * 255.0
        lut[2 * f + 1] = app.colors[1] * shade * 255.0
    color = lut[2 * face + sel]
    d_norm = np.sqrt(r.dx * r.dx + r.dy * r.dy + r.dz * r.dz)
    axis = face >> 1
    d_axis = np.where(axis == 0, r.dx, np.where(axis == 1, r.dy, r.dz))
    return color, np.abs(d_axis) / d_norm


def _paint_objects(world: World, hits: Hits, params: RenderParams, color: np.ndarray, cos_inc: np.ndarray) -> None:
    """Overwrite the pixels that see objects with their shaded texture and incidence."""
    light = _light(params)
    r = hits.rays
    for oid, (v0, v1, u0, u1) in hits.boxes.items():
        rows, cols = np.nonzero(hits.owner[v0:v1, u0:u1] == oid)
        if not len(rows):
            continue
        rows += v0
        cols += u0
        obj = world.object(oid)
        d = np.stack([r.dx[rows, cols], r.dy[rows, cols], r.dz[rows, cols]], axis=1).astype(np.float64)
        p = np.asarray(r.origin) + hits.z[rows, cols, None].astype(np.float64) * d
        R = obj.rotation()
        p_local = (p - obj.center) @ R
        n = object_normals(obj, p_local) @ R.T
        albedo = world.appearance(obj.appearance_id).albedo(p_local, obj.half_size)
        shade = params.ambient + (1.0 - params.ambient) * np.clip(n @ light, 0.0, None)
        color[rows, cols] = albedo * (shade[:, None] * 255.0)
        cos_inc[rows, cols] = np.abs(np.einsum("ij,ij->i", n, d)) / np.linalg.norm(d, axis=1)


def render(
    world: World,
    T_world_cam: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    rng: np.random.Generator,
    params: RenderParams = DEFAULT_PARAMS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One RGB-D view: rgb (H,W,3) uint8, depth (H,W) float32 metres (NaN = hole), instance ids (H,W) uint16
    (0 = room, else the object id). Noise comes from `rng` in a fixed order, whatever the view shows."""
    hits = cast(world, T_world_cam, K, width, height)
    color, cos_inc = _room_radiance(world, hits, params, K)
    _paint_objects(world, hits, params, color, cos_inc)
    color += rng.standard_normal((height, width, 3), dtype=np.float32) * np.float32(params.rgb_noise)
    rgb = np.clip(np.rint(color), 0, 255).astype(np.uint8)

    z = hits.z
    a, b, z0 = params.depth_noise
    noisy = z + (a + b * (z - z0) ** 2) * rng.standard_normal((height, width), dtype=np.float32)
    hole = (z < params.min_range) | (z > params.max_range)
    hole |= cos_inc < math.cos(math.radians(params.grazing_angle))
    hole |= rng.random((height, width), dtype=np.float32) < params.dropout
    hole |= _outline(hits.owner) & (rng.random((height, width), dtype=np.float32) < params.edge_dropout)
    if params.disparity_step > 0:
        step = np.float32(params.disparity_step)
        bf = np.float32(params.baseline_focal)
        with np.errstate(divide="ignore", invalid="ignore"):
            noisy = bf / (np.maximum(np.rint(bf / noisy / step), 1) * step)
    depth = quantise_depth(noisy, params.depth_scale)
    depth[hole] = np.nan
    return rgb, depth, hits.owner


def _outline(owner: np.ndarray) -> np.ndarray:
    """Pixels whose right or lower neighbour belongs to another surface (either side of the edge)."""
    edge = np.zeros(owner.shape, dtype=bool)
    dx = owner[:, 1:] != owner[:, :-1]
    dy = owner[1:, :] != owner[:-1, :]
    edge[:, 1:] |= dx
    edge[:, :-1] |= dx
    edge[1:, :] |= dy
    edge[:-1, :] |= dy
    return edge


def default_intrinsics(width: int, height: int) -> np.ndarray:
    """A Kinect-like pinhole (TUM's 525 px focal length at 640 px wide, ~62 deg horizontal field of view)."""
    f = 525.0 * width / 640.0
    return np.array([[f, 0.0, width / 2 - 0.5], [0.0, f, height / 2 - 0.5], [0.0, 0.0, 1.0]])
