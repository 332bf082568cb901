"""A synthetic room with objects on its floor: the ground truth the sim renders.

World frame: x east, y north, z up; the floor is z = 0 and the room spans
[-Lx/2, Lx/2] x [-Ly/2, Ly/2] x [0, Lz]. Each object stands on the floor (its lowest point at z = 0)
and is turned about the vertical by `yaw`. Its appearance is a procedural *solid* texture evaluated
in the object's own frame (origin at the object's centre, axes turned by yaw), so the pattern stays
attached to the object whatever the camera does.

`make_world` places objects so that the two situations the paper's data association is about are
present on purpose, and records them:
- `repeated_pairs`: two objects with the same appearance, at least `repeat_min_distance` apart;
- `close_pairs`: two objects with different appearances whose footprints are only a few cm apart.
Objects stay clear of the robot's loop (see `path.py`) and of each other, and each stands where the
robot's forward-looking camera has it in view from a good part of the loop.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from loss_slam_cli.errors import InputError, UsageError

Shape = Literal["box", "cylinder", "sphere"]
SHAPES: tuple[str, ...] = ("box", "cylinder", "sphere")
PATTERNS: tuple[str, ...] = ("stripes", "checker", "blobs", "gradient", "dots")
PHOTO = "photo"  # a room surface only: a tinted photograph (sim/photo.py), `image` names it
ROOM_TEXTURES: tuple[str, ...] = ("plain", "photo")

WORLD_SCHEMA = "loss-slam/sim-world"
WORLD_VERSION = 1


def _odd(k: np.ndarray) -> np.ndarray:
    """k (whole numbers stored as floats) is odd."""
    return (k - 2.0 * np.floor(k * 0.5)) > 0.5


@dataclass
class Appearance:
    """A procedural texture: albedo (RGB in [0, 1]) as a function of a point in the object frame.

    pattern: stripes | checker | blobs | gradient | dots; colors: 2 RGB triples;
    scale: pattern period in metres; direction: unit 3-vector (stripes, gradient);
    waves: K x 4 rows (fx, fy, fz, phase) of the sinusoids whose sum makes the blobs.
    """

    id: int
    pattern: str
    colors: np.ndarray
    scale: float
    direction: np.ndarray
    waves: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    image: str = ""  # photo pattern: the photograph's name (sim/photo.py PHOTOS)

    def __post_init__(self) -> None:
        self.colors = np.asarray(self.colors, dtype=np.float64).reshape(2, 3)
        self.direction = np.asarray(self.direction, dtype=np.float64).reshape(3)
        self.waves = np.asarray(self.waves, dtype=np.float64).reshape(-1, 4)
        if self.pattern not in PATTERNS and not (self.pattern == PHOTO and self.image):
            raise ValueError(f"unknown pattern {self.pattern!r}")

    @property
    def binary(self) -> bool:
        """True for two-colour patterns (everything but the gradient and photographs)."""
        return self.pattern not in ("gradient", PHOTO)

    def select(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Which of the two colours (bool: the second) a binary pattern shows at points (x, y, z), any shape."""
        if self.pattern == "stripes":
            dx, dy, dz = (float(c) for c in self.direction)
            return _odd(np.floor((x * dx + y * dy + z * dz) * (1.0 / self.scale)))
        if self.pattern == "checker":
            inv = 1.0 / self.scale
            return _odd(np.floor(x * inv) + np.floor(y * inv) + np.floor(z * inv))
        if self.pattern == "blobs":
            total = np.zeros(np.shape(x), dtype=np.result_type(x, np.float32))
            for fx, fy, fz, phase in self.waves.tolist():
                total += np.sin(x * fx + y * fy + z * fz + phase)
            return total > 0
        if self.pattern == "dots":  # a 3-D lattice of balls; on a surface they show as discs
            r2 = 0.0
            for c in (x, y, z):
                f = c / self.scale
                r2 = r2 + (f - np.floor(f) - 0.5) ** 2
            return r2 < 0.16
        raise ValueError(f"{self.pattern} is not a two-colour pattern")

    def albedo(self, p: np.ndarray, half_size: np.ndarray | None = None) -> np.ndarray:
        """(N,3) points in the object (or room) frame -> (N,3) albedo.

        half_size scales the gradient so that it spans the object whatever its size.
        """
        c0, c1 = self.colors
        if self.pattern == "gradient":
            extent = 1.0 if half_size is None else float(np.abs(half_size) @ np.abs(self.direction))
            s = np.clip(0.5 + 0.5 * (p @ self.direction) / max(extent, 1e-9), 0.0, 1.0)[:, None]
            return c0 + (c1 - c0) * s
        sel = self.select(p[:, 0], p[:, 1], p[:, 2])
        return np.where(sel[:, None], c1, c0)

    def to_json(self) -> dict[str, Any]:
        out = {
            "id": self.id,
            "pattern": self.pattern,
            "colors": np.round(self.colors, 6).tolist(),
            "scale": round(float(self.scale), 6),
            "direction": np.round(self.direction, 9).tolist(),
            "waves": np.round(self.waves, 9).tolist(),
        }
        if self.image:
            out["image"] = self.image
        return out

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "Appearance":
        return cls(int(d["id"]), d["pattern"], np.array(d["colors"]), float(d["scale"]),
                   np.array(d["direction"]), np.array(d.get("waves", [])), str(d.get("image", "")))


@dataclass
class SimObject:
    """One object. size: full extents (x, y, z) in metres in the object frame; for a cylinder x = y is the
    diameter, for a sphere x = y = z. center: world position of the object's centre; yaw: rad about z."""

    id: int
    appearance_id: int
    shape: str
    center: np.ndarray
    size: np.ndarray
    yaw: float

    def __post_init__(self) -> None:
        self.center = np.asarray(self.center, dtype=np.float64).reshape(3)
        self.size = np.asarray(self.size, dtype=np.float64).reshape(3)
        self.yaw = float(self.yaw)
        if self.shape not in SHAPES:
            raise ValueError(f"unknown shape {self.shape!r}")
        if self.id <= 0 or self.id > 65535:
            raise ValueError("object ids are 1..65535 (0 is the background in instance masks)")

    @property
    def half_size(self) -> np.ndarray:
        return self.size / 2.0

    @property
    def bounding_radius(self) -> float:
        """Radius of a sphere about `center` that holds the whole object."""
        h = self.half_size
        if self.shape == "box":
            return float(np.linalg.norm(h))
        if self.shape == "cylinder":
            return float(math.hypot(h[0], h[2]))
        return float(h[0])

    @property
    def footprint_radius(self) -> float:
        """Radius of a vertical cylinder about `center` that holds the whole object."""
        h = self.half_size
        return float(math.hypot(h[0], h[1])) if self.shape == "box" else float(h[0])

    def rotation(self) -> np.ndarray:
        """R_world_object (3x3)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "appearance_id": self.appearance_id,
            "shape": self.shape,
            "center": np.round(self.center, 9).tolist(),
            "size": np.round(self.size, 9).tolist(),
            "yaw": round(self.yaw, 9),
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "SimObject":
        return cls(int(d["id"]), int(d["appearance_id"]), d["shape"], np.array(d["center"]),
                   np.array(d["size"]), float(d["yaw"]))


@dataclass
class RoomAppearance:
    """The less salient textures of the room (in world coordinates); two-colour patterns only."""

    floor: Appearance
    walls: Appearance
    ceiling: Appearance
    carpet: Appearance | None = None  # a rug lying on the floor over carpet_box
    carpet_box: tuple[float, float, float, float] | None = None  # x0, y0, x1, y1 (world, m)

    @property
    def photographic(self) -> bool:
        return any(a is not None and a.pattern == PHOTO for a in (self.floor, self.walls, self.ceiling, self.carpet))


@dataclass
class World:
    """Objects in a room. room: (Lx, Ly, Lz) in metres. loop: (a, b) semi-axes of the robot's loop
    (an ellipse about the origin) that objects keep clear of."""

    objects: list[SimObject]
    room: np.ndarray
    appearances: list[Appearance]
    seed: int
    room_appearance: RoomAppearance | None = None
    loop: tuple[float, float] = (2.4, 1.6)
    repeated_pairs: list[tuple[int, int]] = field(default_factory=list)
    close_pairs: list[tuple[int, int]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.room = np.asarray(self.room, dtype=np.float64).reshape(3)
        if self.room_appearance is None:
            self.room_appearance = default_room_appearance(np.random.default_rng(self.seed))

    def appearance(self, appearance_id: int) -> Appearance:
        return self._by_id()[appearance_id]

    def _by_id(self) -> dict[int, Appearance]:
        return {a.id: a for a in self.appearances}

    def object(self, object_id: int) -> SimObject:
        for o in self.objects:
            if o.id == object_id:
                return o
        raise KeyError(object_id)

    def to_json(self) -> dict[str, Any]:
        def dist(i: int, j: int) -> float:
            return round(float(np.linalg.norm(self.object(i).center[:2] - self.object(j).center[:2])), 6)

        ra = self.room_appearance
        assert ra is not None
        return {
            "schema": WORLD_SCHEMA,
            "version": WORLD_VERSION,
            "seed": self.seed,
            "frame": "world: x, y horizontal, z up; floor z = 0; room centred on the origin",
            "room": {"size": np.round(self.room, 9).tolist(), "floor": ra.floor.to_json(),
                     "walls": ra.walls.to_json(), "ceiling": ra.ceiling.to_json(),
                     **({} if ra.carpet is None else {"carpet": ra.carpet.to_json(),
                                                       "carpet_box": [round(v, 9) for v in ra.carpet_box or ()]})},
            "loop": [round(self.loop[0], 9), round(self.loop[1], 9)],
            "appearances": [a.to_json() for a in self.appearances],
            "objects": [o.to_json() for o in self.objects],
            "repeated_pairs": [{"objects": [i, j], "appearance_id": self.object(i).appearance_id,
                                "distance": dist(i, j)} for i, j in self.repeated_pairs],
            "close_pairs": [{"objects": [i, j],
                             "appearance_ids": [self.object(i).appearance_id, self.object(j).appearance_id],
                             "distance": dist(i, j)} for i, j in self.close_pairs],
        }

    @classmethod
    def from_json(cls, d: dict[str, Any], source: str = "<world>") -> "World":
        if d.get("schema") != WORLD_SCHEMA:
            raise InputError(source, f"not a {WORLD_SCHEMA} file")
        if d.get("version") != WORLD_VERSION:
            raise InputError(source, f"unsupported world version {d.get('version')} (this build reads {WORLD_VERSION})")
        try:
            room = d["room"]
            return cls(
                objects=[SimObject.from_json(o) for o in d["objects"]],
                room=np.array(room["size"]),
                appearances=[Appearance.from_json(a) for a in d["appearances"]],
                seed=int(d["seed"]),
                room_appearance=RoomAppearance(
                    Appearance.from_json(room["floor"]), Appearance.from_json(room["walls"]),
                    Appearance.from_json(room["ceiling"]),
                    Appearance.from_json(room["carpet"]) if "carpet" in room else None,
                    tuple(float(v) for v in room["carpet_box"]) if "carpet" in room else None,  # type: ignore[arg-type]
                ),
                loop=(float(d["loop"][0]), float(d["loop"][1])),
                repeated_pairs=[tuple(p["objects"]) for p in d["repeated_pairs"]],  # type: ignore[misc]
                close_pairs=[tuple(p["objects"]) for p in d["close_pairs"]],  # type: ignore[misc]
            )
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise InputError(source, f"malformed world ({type(exc).__name__}: {exc})") from None


def read_world(path) -> World:
    """Read `objects.json` written by `loss-slam sim`."""
    import json
    from pathlib import Path

    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(path, "no such world file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not JSON ({exc})") from None
    return World.from_json(data, str(path))


# ---------------------------------------------------------------------------------------------
# appearances


def _saturated(hue: float, value: float = 0.95) -> np.ndarray:
    return np.array(colorsys.hsv_to_rgb(hue % 1.0, 0.9, value))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def make_appearances(n: int, rng: np.random.Generator) -> list[Appearance]:
    """n distinct, saturated textures. Patterns cycle so neighbours in id differ in pattern; hues are spread
    over the colour wheel (golden-ratio steps) so no two appearances share both pattern and colours."""
    out = []
    hue0 = rng.uniform()
    for i in range(n):
        pattern = PATTERNS[i % len(PATTERNS)]
        hue = hue0 + i * 0.618034
        first = _saturated(hue)
        # the second colour: a far hue, or a dark/white version, so the pattern has strong contrast
        kind = i // len(PATTERNS) % 3
        if kind == 0:
            second = _saturated(hue + 0.5, 0.85)
        elif kind == 1:
            second = np.array([0.08, 0.08, 0.08]) + 0.1 * first
        else:
            second = np.array([0.97, 0.97, 0.95])
        if pattern in ("stripes", "gradient"):
            direction = _unit(rng.normal(size=3)) if pattern == "stripes" else np.array([0.0, 0.0, 1.0])
        else:
            direction = np.array([0.0, 0.0, 1.0])
        waves = np.zeros((0, 4))
        if pattern == "blobs":
            k = 4
            dirs = rng.normal(size=(k, 3))
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            freq = rng.uniform(14.0, 26.0, size=(k, 1))  # rad/m: blobs of ~10-20 cm
            waves = np.hstack([dirs * freq, rng.uniform(0, 2 * math.pi, size=(k, 1))])
        scale = float(rng.uniform(0.06, 0.14))
        out.append(Appearance(i + 1, pattern, np.stack([first, second]), scale, direction, waves))
    return out


def default_room_appearance(rng: np.random.Generator) -> RoomAppearance:
    """Muted, low-contrast textures: the background must not look like an object."""
    floor = Appearance(-1, "checker", np.array([[0.46, 0.44, 0.41], [0.52, 0.50, 0.47]]), 0.5,
                       np.array([0.0, 0.0, 1.0]))
    k = 3
    dirs = rng.normal(size=(k, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    waves = np.hstack([dirs * rng.uniform(2.0, 4.0, size=(k, 1)), rng.uniform(0, 2 * math.pi, size=(k, 1))])
    walls = Appearance(-2, "blobs", np.array([[0.72, 0.70, 0.66], [0.66, 0.65, 0.62]]), 1.0,
                       np.array([0.0, 0.0, 1.0]), waves)
    ceiling = Appearance(-3, "stripes", np.array([[0.80, 0.80, 0.79], [0.84, 0.84, 0.83]]), 0.6,
                         np.array([1.0, 0.0, 0.0]))
    return RoomAppearance(floor, walls, ceiling)


def photo_room_appearance(rng: np.random.Generator, room: np.ndarray) -> RoomAppearance:
    """Room surfaces like real ones: photographed gravel / brick floors and walls, and a coloured rug
    (grass photo, tinted) on the floor, in muted and in strong colours. The ceiling stays plain."""
    floor_photo, wall_photo = rng.choice(["gravel", "brick"]), rng.choice(["brick", "gravel"])
    warm = rng.uniform(0.85, 1.15, size=3) * np.array([0.48, 0.42, 0.36])
    floor = Appearance(-1, PHOTO, np.stack([0.45 * warm, 1.45 * warm]), float(rng.uniform(0.8, 1.6)),
                       np.array([0.0, 0.0, 1.0]), image=str(floor_photo))
    tint = rng.uniform(0.85, 1.15, size=3) * np.array([0.70, 0.56, 0.48])
    walls = Appearance(-2, PHOTO, np.stack([0.55 * tint, 1.3 * tint]), float(rng.uniform(1.0, 2.0)),
                       np.array([0.0, 0.0, 1.0]), image=str(wall_photo))
    ceiling = Appearance(-3, "stripes", np.array([[0.80, 0.80, 0.79], [0.84, 0.84, 0.83]]), 0.6,
                         np.array([1.0, 0.0, 0.0]))
    rug = _saturated(float(rng.uniform()), 0.7)
    carpet = Appearance(-4, PHOTO, np.stack([0.35 * rug, rug]), float(rng.uniform(0.5, 1.0)),
                        np.array([0.0, 0.0, 1.0]), image="grass")
    cx, cy = rng.uniform(-0.25, 0.25, size=2) * room[:2]
    hx, hy = rng.uniform(0.6, 1.2), rng.uniform(0.4, 0.9)
    return RoomAppearance(floor, walls, ceiling, carpet, (float(cx - hx), float(cy - hy), float(cx + hx), float(cy + hy)))


# ---------------------------------------------------------------------------------------------
# placement

ROOM_SIZE = (8.0, 6.0, 2.6)
LOOP_AXES = (2.4, 1.6)
PATH_CLEARANCE = 0.45  # m between the loop and any object footprint (half the robot plus a margin)
WALL_MARGIN = 0.1
OBJECT_GAP = 0.25  # m between footprints of unrelated objects
CLOSE_GAP = (0.04, 0.12)  # m between the footprints of a close pair
REPEAT_MIN_DISTANCE = 3.0  # m between the centres of a repeated pair
# an object must be in the forward camera's view (within VIEW_HALF_ANGLE of the heading, VIEW_RANGE away)
# from at least MIN_VIEW_FRACTION of the loop, so that every object is seen
VIEW_HALF_ANGLE = math.radians(24.0)  # the camera's half field of view is ~31 deg; keep a margin
VIEW_RANGE = (0.8, 5.0)
MIN_VIEW_FRACTION = 0.06


def _ellipse_distance(p: np.ndarray, a: float, b: float) -> float:
    """Distance from a 2-D point to the ellipse x^2/a^2 + y^2/b^2 = 1 (sampled; accurate to ~1 mm)."""
    th = np.linspace(0.0, 2 * math.pi, 2048, endpoint=False)
    pts = np.stack([a * np.cos(th), b * np.sin(th)], axis=1)
    return float(np.min(np.linalg.norm(pts - p[:2], axis=1)))


def _loop_samples(a: float, b: float, n: int = 360) -> tuple[np.ndarray, np.ndarray]:
    """Points on the loop and the unit direction of travel there (counter-clockwise)."""
    th = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    pts = np.stack([a * np.cos(th), b * np.sin(th)], axis=1)
    tangent = np.stack([-a * np.sin(th), b * np.cos(th)], axis=1)
    return pts, tangent / np.linalg.norm(tangent, axis=1, keepdims=True)


def view_fraction(xy: np.ndarray, loop: tuple[float, float]) -> float:
    """Share of the loop from which a forward-looking camera has the point xy in view (no occlusion)."""
    pts, fwd = _loop_samples(*loop)
    rel = xy[:2] - pts
    dist = np.linalg.norm(rel, axis=1)
    cos_bearing = np.einsum("ij,ij->i", rel, fwd) / np.maximum(dist, 1e-9)
    seen = (cos_bearing > math.cos(VIEW_HALF_ANGLE)) & (dist > VIEW_RANGE[0]) & (dist < VIEW_RANGE[1])
    return float(seen.mean())


def _random_size(shape: str, rng: np.random.Generator) -> np.ndarray:
    if shape == "box":
        return np.array([rng.uniform(0.25, 0.55), rng.uniform(0.25, 0.55), rng.uniform(0.25, 0.9)])
    if shape == "cylinder":
        d = rng.uniform(0.22, 0.45)
        return np.array([d, d, rng.uniform(0.3, 1.0)])
    d = rng.uniform(0.28, 0.5)
    return np.array([d, d, d])


class _Placer:
    def __init__(self, rng: np.random.Generator, room: np.ndarray, loop: tuple[float, float]):
        self.rng, self.room, self.loop = rng, room, loop
        self.placed: list[tuple[np.ndarray, float]] = []  # (xy, footprint radius)

    def fits(self, xy: np.ndarray, r: float, ignore: int | None = None) -> bool:
        lx, ly = self.room[0] / 2 - WALL_MARGIN, self.room[1] / 2 - WALL_MARGIN
        if abs(xy[0]) + r > lx or abs(xy[1]) + r > ly:
            return False
        if _ellipse_distance(xy, *self.loop) < r + PATH_CLEARANCE:
            return False
        if view_fraction(xy, self.loop) < MIN_VIEW_FRACTION:
            return False
        for k, (q, rq) in enumerate(self.placed):
            if k != ignore and np.linalg.norm(xy - q) < r + rq + OBJECT_GAP:
                return False
        return True

    def random_xy(self) -> np.ndarray:
        lx, ly = self.room[0] / 2, self.room[1] / 2
        return np.array([self.rng.uniform(-lx, lx), self.rng.uniform(-ly, ly)])


def make_world(
    seed: int,
    n_objects: int = 20,
    n_repeated_pairs: int | None = None,
    n_close_pairs: int | None = None,
    room: tuple[float, float, float] = ROOM_SIZE,
    loop: tuple[float, float] = LOOP_AXES,
    close_gap: tuple[float, float] = CLOSE_GAP,
    repeat_min_distance: float = REPEAT_MIN_DISTANCE,
    max_tries: int = 4000,
    room_texture: str = "plain",
) -> World:
    """A random room with n_objects objects standing on the floor (deterministic in `seed`).

    By default n_objects // 7 (at least 1) repeated-appearance pairs (centres at least repeat_min_distance
    apart) and as many close pairs of different appearances (footprints close_gap = (min, max) m apart).
    room_texture: "plain" (procedural, low contrast) or "photo" (photographed floor and walls and a rug,
    sim/photo.py; drawn from a generator of its own, so the objects are those of the plain world).
    Raises UsageError when the objects do not fit.
    """
    if room_texture not in ROOM_TEXTURES:
        raise UsageError(f"--room-texture must be one of {', '.join(ROOM_TEXTURES)} (got '{room_texture}')")
    if not 1 <= n_objects <= 60:
        raise UsageError(f"--objects must be between 1 and 60 (got {n_objects})")
    n_rep = max(1, n_objects // 7) if n_repeated_pairs is None else n_repeated_pairs
    n_close = max(1, n_objects // 7) if n_close_pairs is None else n_close_pairs
    if 2 * (n_rep + n_close) > n_objects:
        raise UsageError(f"{n_objects} objects cannot hold {n_rep} repeated and {n_close} close pairs")
    rng = np.random.default_rng(seed)
    room_arr = np.asarray(room, dtype=np.float64)
    placer = _Placer(rng, room_arr, loop)
    shapes: list[tuple[str, np.ndarray, np.ndarray, float]] = []  # shape, size, xy, yaw

    def add(shape: str, size: np.ndarray, xy: np.ndarray) -> None:
        r = float(math.hypot(size[0], size[1]) / 2) if shape == "box" else float(size[0] / 2)
        placer.placed.append((xy, r))
        shapes.append((shape, size, xy, float(rng.uniform(-math.pi, math.pi))))

    def footprint(shape: str, size: np.ndarray) -> float:
        return float(math.hypot(size[0], size[1]) / 2) if shape == "box" else float(size[0] / 2)

    tries = 0

    def attempt() -> None:
        nonlocal tries
        tries += 1
        if tries > max_tries:
            raise UsageError(f"cannot fit {n_objects} objects in a {room[0]:g} x {room[1]:g} m room; use fewer")

    # shapes in equal shares, shuffled; a failed placement keeps the shape (so small shapes are not favoured)
    plan = [SHAPES[int(k)] for k in rng.permutation(np.arange(n_objects) % len(SHAPES))]
    close_pairs, repeated_pairs = [], []
    for _ in range(n_close):
        s1, s2 = plan[len(shapes)], plan[len(shapes) + 1]
        while True:
            attempt()
            z1, z2 = _random_size(s1, rng), _random_size(s2, rng)
            r1, r2 = footprint(s1, z1), footprint(s2, z2)
            xy1 = placer.random_xy()
            ang = rng.uniform(-math.pi, math.pi)
            xy2 = xy1 + (r1 + r2 + rng.uniform(*close_gap)) * np.array([math.cos(ang), math.sin(ang)])
            if placer.fits(xy1, r1) and placer.fits(xy2, r2):
                add(s1, z1, xy1)
                # the partner is checked against everything except its own close neighbour
                if placer.fits(xy2, r2, ignore=len(placer.placed) - 1):
                    add(s2, z2, xy2)
                    close_pairs.append((len(shapes) - 1, len(shapes)))
                    break
                placer.placed.pop()
                shapes.pop()
    for _ in range(n_rep):
        s1, s2 = plan[len(shapes)], plan[len(shapes) + 1]
        while True:
            attempt()
            z1, z2 = _random_size(s1, rng), _random_size(s2, rng)
            xy1, xy2 = placer.random_xy(), placer.random_xy()
            if np.linalg.norm(xy1 - xy2) < repeat_min_distance:
                continue
            if placer.fits(xy1, footprint(s1, z1)):
                add(s1, z1, xy1)
                if placer.fits(xy2, footprint(s2, z2)):
                    add(s2, z2, xy2)
                    repeated_pairs.append((len(shapes) - 1, len(shapes)))
                    break
                placer.placed.pop()
                shapes.pop()
    while len(shapes) < n_objects:
        attempt()
        shape = plan[len(shapes)]
        size = _random_size(shape, rng)
        xy = placer.random_xy()
        if placer.fits(xy, footprint(shape, size)):
            add(shape, size, xy)

    # appearances: one per object, except that each repeated pair shares one
    n_app = n_objects - n_rep
    appearances = make_appearances(n_app, rng)
    app_ids = list(rng.permutation(np.arange(1, n_app + 1)))
    assignment: dict[int, int] = {}
    for i, j in repeated_pairs:
        a = int(app_ids.pop())
        assignment[i] = assignment[j] = a
    for k in range(1, n_objects + 1):
        if k not in assignment:
            assignment[k] = int(app_ids.pop())

    objects = []
    for k, (shape, size, xy, yaw) in enumerate(shapes, start=1):
        center = np.array([xy[0], xy[1], size[2] / 2])
        objects.append(SimObject(k, assignment[k], shape, center, size, yaw))
    room_appearance = default_room_appearance(rng)
    if room_texture == "photo":
        room_appearance = photo_room_appearance(np.random.default_rng((seed, 0x7E47)), room_arr)
    return World(objects, room_arr, appearances, seed, room_appearance, loop, repeated_pairs, close_pairs)
