"""TUM RGB-D folders: rgb.txt, depth.txt, groundtruth.txt, odometry.txt, calibration.txt.

Layout (https://cvg.cit.tum.de/data/datasets/rgbd-dataset/file_formats):
`rgb.txt` / `depth.txt` list `timestamp filename` per line (`#` comments), images are PNG
(RGB 8-bit; depth uint16 = metres x 5000, 0 = no measurement). `groundtruth.txt` and the optional
`odometry.txt` are TUM trajectory files. RGB and depth are paired one-to-one by nearest stamp
(associate.py semantics); a frame's stamp is its RGB stamp.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.datasets.depth_units import TUM_UNITS_PER_METRE, depth_from_units
from loss_slam_cli.datasets.intrinsics import (
    CALIBRATION_FILE,
    GIVEN_INTRINSICS,
    PUBLISHED_TUM_INTRINSICS,
    intrinsics_from_values,
    intrinsics_matrix,
    published_tum_camera,
    read_calibration_file,
)
from loss_slam_cli.datasets.sequence import IndexedSequence, Stream
from loss_slam_cli.datasets.sync import associate_one_to_one, poses_at
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.input_files import is_present, read_text
from loss_slam_cli.frame import Frame
from loss_slam_cli.trajectory import Trajectory, read_tum

# options that name a recording's topics or TF frames: on a TUM folder they would be silently ignored
RECORDING_OPTIONS = ("rgb_topic", "depth_topic", "camera_info_topic", "odometry_topic", "odometry_frames",
                     "groundtruth_topic", "groundtruth_frames", "groundtruth_frame", "typestore")
RGB_LIST, DEPTH_LIST = "rgb.txt", "depth.txt"
GROUNDTRUTH_FILE, ODOMETRY_FILE = "groundtruth.txt", "odometry.txt"


def format_stamp(t: float) -> str:
    """A TUM timestamp: seconds with 6 decimals, as in the benchmark's files."""
    return f"{t:.6f}"


def format_image_list(entries: list[tuple[float, str]], what: str) -> str:
    lines = [f"# {what}", "# timestamp filename"]
    lines += [f"{format_stamp(t)} {name}" for t, name in entries]
    return "\n".join(lines) + "\n"


def read_image_list(path: Path) -> tuple[np.ndarray, list[str]]:
    """Stamps and relative file names of an rgb.txt / depth.txt; every listed file must exist."""
    text = read_text(path)
    stamps: list[float] = []
    names: list[str] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) != 2:
            raise InputError(path, f"line {lineno}: expected 2 columns 'timestamp filename', got {len(fields)}")
        try:
            t = float(fields[0])
        except ValueError:
            raise InputError(path, f"line {lineno}: timestamp {fields[0]!r} is not a number") from None
        if not np.isfinite(t):
            raise InputError(path, f"line {lineno}: timestamp is NaN or infinite")
        if stamps and t < stamps[-1]:
            raise InputError(path, f"line {lineno}: timestamps are not sorted ({fields[0]} is earlier than the line before)")
        if not (path.parent / fields[1]).is_file():
            raise InputError(path, f"line {lineno}: {fields[1]} does not exist")
        stamps.append(t)
        names.append(fields[1])
    if not stamps:
        raise InputError(path, "lists no images")
    return np.array(stamps, dtype=np.float64), names


def read_rgb_png(path: Path) -> np.ndarray:
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(path, "cannot read the image (missing, corrupt or not an image)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_depth_png(path: Path, units_per_metre: float = TUM_UNITS_PER_METRE) -> np.ndarray:
    """Depth in metres (float32), NaN where the PNG holds 0 or 65535."""
    import cv2

    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise InputError(path, "cannot read the depth image (missing, corrupt or not an image)")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        channels = 1 if raw.ndim == 2 else raw.shape[2]
        raise InputError(path, f"depth PNG must be 16-bit single-channel (metres x 5000), got {raw.dtype} with {channels} channel(s)")
    return depth_from_units(raw, units_per_metre)


def _intrinsics(folder: Path, cfg: DatasetConfig) -> tuple[np.ndarray, str]:
    """K and where it came from: --intrinsics, calibration.txt, the published TUM calibration."""
    if cfg.intrinsics:
        return intrinsics_from_values(cfg.intrinsics), GIVEN_INTRINSICS
    calibration = folder / CALIBRATION_FILE
    if is_present(calibration):
        return read_calibration_file(calibration), CALIBRATION_FILE
    camera = published_tum_camera(folder.resolve().name)
    if camera is not None:
        return intrinsics_matrix(*PUBLISHED_TUM_INTRINSICS[camera]), f"published TUM {camera} calibration"
    raise InputError(
        folder,
        f"no intrinsics: no {CALIBRATION_FILE} ('fx fy cx cy') and the folder name names no TUM camera "
        "(freiburg1/2/3); pass --intrinsics fx,fy,cx,cy",
    )


def _optional_trajectory(path: Path) -> Trajectory | None:
    """A trajectory file the folder may hold: None when there is none; one there (a folder too) must read."""
    return read_tum(path) if is_present(path) else None


class TumSequence(IndexedSequence):
    """A TUM RGB-D benchmark folder (or anything in its layout)."""

    format = "tum"

    def __init__(self, path: Path, cfg: DatasetConfig | None = None):
        super().__init__(path)
        cfg = cfg or DatasetConfig()
        folder = self.path
        if not folder.is_dir():
            raise InputError(folder, "not a folder (a TUM dataset is a folder with rgb.txt and depth.txt)")
        _refuse_recording_options(folder, cfg)
        rgb_stamps, rgb_names = read_image_list(folder / RGB_LIST)
        depth_stamps, depth_names = read_image_list(folder / DEPTH_LIST)
        pairs = associate_one_to_one(rgb_stamps, depth_stamps, cfg.sync_tolerance)
        if len(pairs) == 0:
            raise InputError(
                folder,
                f"no RGB image has a depth image within {cfg.sync_tolerance} s "
                f"(rgb.txt {rgb_stamps[0]:.6f}..{rgb_stamps[-1]:.6f}, depth.txt {depth_stamps[0]:.6f}..{depth_stamps[-1]:.6f})",
            )
        self._counts = (len(rgb_stamps), len(depth_stamps))
        self._tolerance = cfg.sync_tolerance
        self._stamps = rgb_stamps[pairs[:, 0]]
        self._rgb = [folder / rgb_names[i] for i in pairs[:, 0]]
        self._depth = [folder / depth_names[j] for j in pairs[:, 1]]
        self._groundtruth = _optional_trajectory(folder / GROUNDTRUTH_FILE)
        self.groundtruth_source = f"file {GROUNDTRUTH_FILE} (T_world_cam as stored)" if self._groundtruth is not None else ""
        self._odometry = _optional_trajectory(folder / ODOMETRY_FILE)
        self._frame_odometry = (
            poses_at(self._odometry, self._stamps, cfg.sync_tolerance) if self._odometry is not None else None
        )
        self._K, self.intrinsics_source = _intrinsics(folder, cfg)
        self._units_per_metre = cfg.depth_scale or TUM_UNITS_PER_METRE
        self._max_depth = cfg.max_depth
        first = self._load(0)
        self._size = (first.rgb.shape[1], first.rgb.shape[0])

    def __len__(self) -> int:
        return len(self._stamps)

    def _load(self, index: int) -> Frame:
        rgb = read_rgb_png(self._rgb[index])
        depth = read_depth_png(self._depth[index], self._units_per_metre)
        if depth.shape != rgb.shape[:2]:
            raise InputError(
                self._depth[index],
                f"depth is {depth.shape[1]}x{depth.shape[0]} but its RGB image {self._rgb[index].name} "
                f"is {rgb.shape[1]}x{rgb.shape[0]}",
            )
        return self._frame(index, rgb, depth)

    def streams(self) -> list[Stream]:
        out = [
            Stream(RGB_LIST, "RGB PNG list", self._counts[0], "rgb"),
            Stream(DEPTH_LIST, "depth PNG list (uint16 / 5000)", self._counts[1], "depth"),
        ]
        if self._groundtruth is not None:
            out.append(Stream(GROUNDTRUTH_FILE, "TUM trajectory", len(self._groundtruth), "groundtruth"))
        if self._odometry is not None:
            out.append(Stream(ODOMETRY_FILE, "TUM trajectory", len(self._odometry), "odometry"))
        if self.intrinsics_source == CALIBRATION_FILE:
            out.append(Stream(CALIBRATION_FILE, "fx fy cx cy", 1, "camera_info"))
        return out

    def sync_summary(self) -> dict[str, Any]:
        return {
            "rgb": self._counts[0],
            "depth": self._counts[1],
            "pairs": len(self),
            "tolerance_s": self._tolerance,
        }


def _refuse_recording_options(folder: Path, cfg: DatasetConfig) -> None:
    given = [key for key in RECORDING_OPTIONS if getattr(cfg, key)]
    if given:
        key = given[0]
        raise UsageError(f"{folder}: --{key.replace('_', '-')} ([dataset] {key}) needs a recording (bag or MCAP); a TUM "
                         f"folder has no topics or TF: its images are listed in {RGB_LIST}, its ground truth is {GROUNDTRUTH_FILE}")
