"""`loss-slam sim`: render a world along the robot's loops and write it as a dataset with its ground truth.

OUT holds, when done:

    the sequence          OUT itself for TUM (rgb/, depth/, rgb.txt, depth.txt, calibration.txt ...), else
                          OUT/sequence.bag (rosbag1), OUT/sequence/ (rosbag2: sqlite3 storage, or mcap storage
                          for rosbag2-mcap), OUT/sequence.mcap (mcap); written by datasets/write.py
    groundtruth.txt       TUM trajectory of the camera optical frame in the world
    odometry.txt          the paper's noisy odometry (std 0.001 x odom_noise per axis on each keyframe step)
    objects.json          the world: room, appearances, objects, repeated / close pairs, camera, options
    masks/NNNNNN.png      uint16 instance ids per pixel (0 = room, else the object id), one per keyframe
    masks.txt             `timestamp masks/NNNNNN.png` per keyframe (like TUM's rgb.txt)
    detections_oracle.jsonl  ground-truth objects as detections (sim/oracle.py), for the back end

Frames are rendered lazily while the writer consumes them: one image is in memory at a time (the oracle
then reads the masks back; at the time of writing it holds them all, ~150 kB per 320x240 keyframe).
Everything is written into a temporary folder beside OUT and renamed into place at the end.
Deterministic: the same options give byte-identical files.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from loss_slam_cli.config import SimConfig
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.frame import Frame
from loss_slam_cli.sim.keyframes import render_keyframes
from loss_slam_cli.odometry.noisy_gt import add_odometry_noise
from loss_slam_cli.sim.path import loop_trajectory
from loss_slam_cli.sim.render import RenderParams, default_intrinsics
from loss_slam_cli.sim.world import World, make_world
from loss_slam_cli.trajectory import Trajectory, write_tum

FORMATS = ("tum", "rosbag1", "rosbag2", "rosbag2-mcap", "mcap")
SEQUENCE_NAMES = {"tum": ".", "rosbag1": "sequence.bag", "rosbag2": "sequence", "rosbag2-mcap": "sequence",
                  "mcap": "sequence.mcap"}
MASKS_DIR, MASKS_LIST = "masks", "masks.txt"
WORLD_FILE, ORACLE_FILE = "objects.json", "detections_oracle.jsonl"
GROUNDTRUTH_FILE, ODOMETRY_FILE = "groundtruth.txt", "odometry.txt"

Progress = Callable[[str, int, int], None]  # (stage, done, total)


@dataclass
class SimResult:
    out: Path
    sequence: Path
    world: World
    groundtruth: Trajectory
    frames: int
    detections: int
    visible_objects: int


ROBOT_LAYOUTS = ("", "tf", "odometry")
TF_RATE = 50.0  # Hz of odom -> base_link in robot bags
NEW_OPTIONS = {"rate": 5.0, "robot": "", "drive": 1.0, "room_texture": "plain", "mocap": False}  # recorded in objects.json only when not at these values


def keyframe_every(cfg: SimConfig) -> int:
    """Frames per 5 Hz keyframe (oracle detections and masks are written at keyframes)."""
    return max(1, int(round(cfg.rate / 5.0)))


def check_options(cfg: SimConfig) -> None:
    if not 1.0 <= cfg.rate <= 120.0 or abs(cfg.rate / keyframe_every(cfg) - 5.0) > 1e-9 and cfg.rate > 5.0:
        raise UsageError(f"--rate must be 1..5 Hz or a multiple of 5 Hz up to 120 (got {cfg.rate:g})")
    if not 0.0 < cfg.drive <= 1.0:
        raise UsageError(f"--drive must be in (0, 1] (got {cfg.drive:g})")
    if cfg.room_texture not in ("plain", "photo"):
        raise UsageError(f"--room-texture must be plain or photo (got {cfg.room_texture!r})")
    if cfg.robot not in ROBOT_LAYOUTS:
        raise UsageError(f"--robot must be tf or odometry (got {cfg.robot!r})")
    if cfg.mocap and not cfg.robot:
        raise UsageError("--mocap needs --robot tf or odometry (motion capture joins the robot's TF tree)")
    if cfg.robot and cfg.format == "tum":
        raise UsageError("--robot needs a bag or MCAP --format (a TUM folder has no TF tree)")
    if cfg.format not in FORMATS:
        raise UsageError(f"--format must be one of {', '.join(FORMATS)} (got {cfg.format!r})")
    if cfg.frames < 2:
        raise UsageError(f"--frames must be at least 2 (got {cfg.frames})")
    if cfg.loops < 1:
        raise UsageError(f"--loops must be at least 1 (got {cfg.loops})")
    if not (16 <= cfg.width <= 4096 and 16 <= cfg.height <= 4096):
        raise UsageError(f"image size {cfg.width}x{cfg.height} is outside 16..4096 pixels")
    if cfg.odom_noise < 0:
        raise UsageError(f"--odom-noise must be >= 0 (got {cfg.odom_noise})")
    if not 0.05 <= cfg.camera_height < 2.5:
        raise UsageError(f"camera height {cfg.camera_height} m is outside the room (0.05 .. 2.5 m)")
    if cfg.image_noise < 0 or cfg.max_range <= 0.5:
        raise UsageError("image noise must be >= 0 and max range > 0.5 m")


def render_params(cfg: SimConfig) -> RenderParams:
    return RenderParams(rgb_noise=cfg.image_noise, max_range=cfg.max_range)


def mask_file(index: int) -> str:
    return f"{index:06d}.png"


def mask_name(index: int) -> str:
    """Path of keyframe index's mask, relative to OUT."""
    return f"{MASKS_DIR}/{mask_file(index)}"


def _png(image: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


class MaskFolder:
    """The instance masks of a generated world, read lazily: `masks[i]` -> (H, W) uint16."""

    def __init__(self, out: str | Path, count: int):
        self.out, self.count = Path(out), count

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, index: int) -> np.ndarray:
        import cv2

        if not 0 <= index < self.count:
            raise IndexError(index)
        mask = cv2.imread(str(self.out / mask_name(index)), cv2.IMREAD_UNCHANGED)
        if mask is None:
            raise InputError(self.out / mask_name(index), "cannot read the instance mask")
        return mask


def robot_trajectory(world: World, cfg: SimConfig) -> Trajectory:
    """The ground-truth keyframe poses of the camera for this world and these options."""
    return _drive(world, cfg, cfg.frames, cfg.rate)


def _drive(world: World, cfg: SimConfig, frames: int, rate: float) -> Trajectory:
    """The same drive (path and speed) sampled with `frames` poses at `rate` Hz; the first `cfg.drive` of it."""
    phase = float(np.random.default_rng((world.seed, 0x9A7)).uniform(0.0, 2 * np.pi))
    total = int(round(frames / cfg.drive))
    full = loop_trajectory(total, cfg.loops, axes=world.loop, height=cfg.camera_height, rate=rate, weave_phase=phase)
    return full if total == frames else full.subset(np.arange(frames))


def render_frames(world: World, gt: Trajectory, K: np.ndarray, cfg: SimConfig, masks_dir: Path | None,
                  progress: Progress | None = None) -> Iterator[Frame]:
    """Render frame after frame (lazily); writes each keyframe's instance mask into masks_dir as it goes."""
    views = render_keyframes(world, gt.poses(), K, cfg.width, cfg.height, cfg.seed, render_params(cfg))
    every = keyframe_every(cfg)
    for i, (t, (rgb, depth, ids)) in enumerate(zip(gt.timestamps, views)):
        if masks_dir is not None and i % every == 0:
            (masks_dir / mask_file(i // every)).write_bytes(_png(ids))
        if progress:
            progress("render", i + 1, len(gt))
        if cfg.robot:
            depth = _driver_holes(depth)
        yield Frame(float(t), rgb, depth, K.copy())


def _driver_holes(depth: np.ndarray) -> np.ndarray:
    """Holes as a depth driver writes them: 65535 ("too far", +inf here) in the upper half, 0 below."""
    out = depth.copy()
    upper = np.zeros(depth.shape, dtype=bool)
    upper[: depth.shape[0] // 2] = True
    out[np.isnan(depth) & upper] = np.inf
    return out


def world_document(world: World, cfg: SimConfig, K: np.ndarray, gt: Trajectory) -> dict:
    doc = world.to_json()
    doc["camera"] = {
        "width": cfg.width,
        "height": cfg.height,
        "K": np.round(K, 9).tolist(),
        "frame": "optical: x right, y down, z forward; groundtruth.txt is T_world_camera",
        "height_above_floor": cfg.camera_height,
    }
    doc["sequence"] = {
        "format": cfg.format,
        "path": SEQUENCE_NAMES[cfg.format],
        "frames": len(gt),
        "loops": cfg.loops,
        "rate_hz": cfg.rate,
        "first_stamp": round(float(gt.timestamps[0]), 6),
    }
    if keyframe_every(cfg) > 1:
        doc["sequence"]["keyframe_every"] = keyframe_every(cfg)
    doc["odometry"] = {"file": ODOMETRY_FILE, "multiplier": cfg.odom_noise, "base_std": 0.001, "seed": cfg.seed,
                       "protocol": "noisy keyframe steps, see loss_slam_cli/sim/noisy_odometry.py"}
    doc["render"] = asdict(render_params(cfg))
    doc["options"] = {k: v for k, v in asdict(cfg).items() if k not in NEW_OPTIONS or v != NEW_OPTIONS[k]}
    return doc


def _stage(out: Path, force: bool) -> Path:
    """A fresh temporary folder beside `out` to build everything in."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise UsageError(f"{out} is not empty; pass --force to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))


def _replace(built: Path, out: Path, stage: Path) -> None:
    if out.exists():
        out.rename(stage / ".replaced")
    built.rename(out)


def _write(sequence: Path, frames: Iterator[Frame], world: World, cfg: SimConfig, K: np.ndarray, gt: Trajectory,
           odometry: Trajectory) -> None:
    """The dataset: camera poses as odometry, or (cfg.robot) a robot's recording with its TF tree."""
    from loss_slam_cli.datasets.write import write_sequence

    if not cfg.robot:
        write_sequence(sequence, frames, cfg.format, K, groundtruth=gt, odometry=odometry)
        return
    from loss_slam_cli.sim import robot

    dense = _drive(world, cfg, int(round(cfg.frames * TF_RATE / cfg.rate)), TF_RATE)
    transforms, base_odometry = robot.robot_transforms(dense, cfg.camera_height, cfg.odom_noise, cfg.seed, TF_RATE)
    options = dict(rgb_encoding="jpeg", depth_encoding="16UC1", camera_frame=robot.OPTICAL)
    mocap = [robot.mocap_transform(dense, base_odometry, cfg.camera_height)] if cfg.mocap else []
    truth = None if cfg.mocap else gt  # motion capture on /tf instead of a /groundtruth topic
    if cfg.robot == "tf":
        write_sequence(sequence, frames, cfg.format, K, groundtruth=truth, transforms=transforms + mocap, **options)
    else:  # nav_msgs/Odometry of the base on /odom, the mounting on /tf_static
        write_sequence(sequence, frames, cfg.format, K, groundtruth=truth, odometry=base_odometry,
                       odometry_child=robot.BASE, transforms=transforms[1:] + mocap, **options)


def generate(out: str | Path, cfg: SimConfig, force: bool = False, progress: Progress | None = None) -> SimResult:
    """Make the world `cfg.seed` and write everything listed in the module docstring into `out`."""
    from loss_slam_cli.detections import write_detections
    from loss_slam_cli.sim.oracle import DEFAULT_LATENT_DIM, oracle_detections, oracle_header

    check_options(cfg)
    out = Path(out)
    world = make_world(cfg.seed, cfg.objects, room_texture=cfg.room_texture)
    gt = robot_trajectory(world, cfg)
    K = default_intrinsics(cfg.width, cfg.height)
    keyframes = gt.subset(np.arange(0, len(gt), keyframe_every(cfg)))
    odometry = add_odometry_noise(gt, cfg.odom_noise, seed=cfg.seed) if cfg.rate == 5.0 else \
        add_odometry_noise(gt, cfg.odom_noise, seed=cfg.seed, base_std=0.001 / np.sqrt(keyframe_every(cfg)))
    stage = _stage(out, force)
    try:
        root = stage / "world"
        if cfg.format == "tum":  # the TUM writer makes the folder itself; the masks join it afterwards
            masks_dir = stage / MASKS_DIR
            sequence = root
        else:
            root.mkdir()
            masks_dir = root / MASKS_DIR
            sequence = root / SEQUENCE_NAMES[cfg.format]
        masks_dir.mkdir()
        frames = render_frames(world, gt, K, cfg, masks_dir, progress)
        _write(sequence, frames, world, cfg, K, gt, odometry)
        if cfg.format == "tum":
            masks_dir.rename(root / MASKS_DIR)
        write_tum(root / GROUNDTRUTH_FILE, gt, header="ground truth: T_world_camera (camera optical frame), loss-slam sim")
        write_tum(root / ODOMETRY_FILE, odometry,
                  header=f"noisy odometry: keyframe steps + N(0, (0.001 x {cfg.odom_noise:g})^2) per axis, seed {cfg.seed}")
        (root / MASKS_LIST).write_text(
            "# instance masks: uint16, 0 = room, else the object id in objects.json\n# timestamp filename\n"
            + "".join(f"{t:.6f} {mask_name(i)}\n" for i, t in enumerate(keyframes.timestamps)),
            encoding="utf-8",
        )
        (root / WORLD_FILE).write_text(json.dumps(world_document(world, cfg, K, gt), indent=1) + "\n", encoding="utf-8")
        if progress:
            progress("oracle", 0, 1)
        detections = oracle_detections(world.objects, keyframes.timestamps, keyframes.poses(), K, (cfg.width, cfg.height),
                                       seed=cfg.seed, visibility=MaskFolder(root, len(keyframes)))
        write_detections(root / ORACLE_FILE, detections, DEFAULT_LATENT_DIM, "oracle", **oracle_header(K),
                         world=WORLD_FILE)
        if progress:
            progress("oracle", 1, 1)
        _replace(root, out, stage)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    seen = {d.gt_object_id for f in detections for d in f.objects}
    return SimResult(out, out / SEQUENCE_NAMES[cfg.format], world, gt, len(gt),
                     sum(len(f.objects) for f in detections), len(seen))
