"""Training images for `train-encoder`, from the sources a user names on the command line:

- a folder of images (png / jpg / jpeg / bmp / tif, searched recursively);
- any dataset `open_sequence` reads (TUM folder, ROS1/ROS2 bag, MCAP): its RGB frames, evenly subsampled;
- `sim:A-B` (or `sim:A-B:N`): N rendered frames (default 8) from each sim world of seeds A..B;
- `skimage`: the photos bundled in scikit-image's `skimage.data` (`pip install loss-slam[train]`).

Every image is resized so that its smaller side is `side` pixels (area interpolation) and kept as RGB uint8.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from loss_slam_cli.errors import InputError, UsageError

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}
# skimage.data photos that ship inside the wheel (no download); grayscale ones are repeated to RGB
SKIMAGE_PHOTOS = (
    "astronaut", "brick", "camera", "cat", "cell", "chelsea", "clock", "coffee", "coins", "colorwheel",
    "grass", "gravel", "hubble_deep_field", "immunohistochemistry", "moon", "page", "retina", "rocket", "text",
)
SIM_SPEC = re.compile(r"^sim:(\d+)-(\d+)(?::(\d+))?$")


@dataclass
class TrainingImages:
    images: list[np.ndarray] = field(default_factory=list)
    sources: list[dict[str, object]] = field(default_factory=list)  # what each DATA argument gave (manifest)

    def add(self, source: str, images: list[np.ndarray]) -> None:
        if not images:
            raise InputError(source, "gave no images")
        self.images.extend(images)
        self.sources.append({"source": source, "images": len(images)})


def resize_smaller_side(rgb: np.ndarray, side: int) -> np.ndarray:
    if rgb.ndim == 2:
        rgb = np.repeat(rgb[:, :, None], 3, axis=2)
    if rgb.shape[2] == 4:
        rgb = rgb[:, :, :3]
    h, w = rgb.shape[:2]
    scale = side / min(h, w)
    size = (max(side, round(w * scale)), max(side, round(h * scale)))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC
    return np.ascontiguousarray(cv2.resize(np.ascontiguousarray(rgb), size, interpolation=interp))


def skimage_photos(side: int) -> list[np.ndarray]:
    try:
        import skimage.data
    except ImportError:
        raise UsageError("the 'skimage' source needs scikit-image: pip install 'loss-slam[train]'") from None
    out = []
    for name in SKIMAGE_PHOTOS:
        im = np.asarray(getattr(skimage.data, name)())
        if im.dtype != np.uint8:
            im = (np.clip(im, 0, 1) * 255).astype(np.uint8) if im.dtype.kind == "f" else im.astype(np.uint8)
        out.append(resize_smaller_side(im, side))
    return out


def sim_frames(first_seed: int, last_seed: int, per_world: int, side: int) -> list[np.ndarray]:
    """`per_world` frames evenly along one loop of each world, rendered directly at side x 4/3 side."""
    from loss_slam_cli.sim.path import loop_trajectory
    from loss_slam_cli.sim.render import default_intrinsics, render
    from loss_slam_cli.sim.world import make_world

    if last_seed < first_seed or per_world < 1:
        raise UsageError(f"sim:{first_seed}-{last_seed}:{per_world}: need A <= B and N >= 1")
    h, w = side, round(side * 4 / 3)
    K = default_intrinsics(w, h)
    out = []
    for seed in range(first_seed, last_seed + 1):
        world = make_world(seed)
        poses = loop_trajectory(max(per_world, 2), loops=1).poses()[:per_world]
        rng = np.random.default_rng([seed, 7])
        for T in poses:
            rgb, _, _ = render(world, T, K, w, h, rng)
            out.append(rgb)
    return out


def folder_images(folder: Path, side: int, limit: int) -> list[np.ndarray]:
    files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if len(files) > limit:
        files = [files[i] for i in np.linspace(0, len(files) - 1, limit).round().astype(int)]
    out = []
    for p in files:
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is None:
            raise InputError(p, "not a readable image")
        out.append(resize_smaller_side(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), side))
    return out


def dataset_frames(path: Path, side: int, limit: int) -> list[np.ndarray]:
    from loss_slam_cli.datasets import open_sequence

    seq = open_sequence(path)
    n = len(seq)
    picks = range(n) if n <= limit else np.linspace(0, n - 1, limit).round().astype(int)
    return [resize_smaller_side(seq[int(i)].rgb, side) for i in picks]


def is_image_folder(path: Path) -> bool:
    """A folder that no dataset reader claims but that holds images."""
    if (path / "rgb.txt").exists() or (path / "metadata.yaml").exists():
        return False
    return any(p.suffix.lower() in IMAGE_SUFFIXES for p in path.rglob("*"))


def collect(sources: list[str], side: int, max_per_source: int) -> TrainingImages:
    """Read every DATA argument; an unreadable one is an InputError naming it."""
    if not sources:
        raise UsageError("train-encoder needs at least one DATA source (a folder, a dataset, sim:A-B, skimage)")
    out = TrainingImages()
    for src in sources:
        m = SIM_SPEC.match(src)
        if src == "skimage":
            out.add(src, skimage_photos(side))
        elif m:
            out.add(src, sim_frames(int(m.group(1)), int(m.group(2)), int(m.group(3) or 8), side))
        elif src.startswith("sim:"):
            raise UsageError(f"'{src}': a sim source is sim:FIRST-LAST or sim:FIRST-LAST:FRAMES, e.g. sim:1000-1099:8")
        else:
            path = Path(src)
            if not path.exists():
                raise InputError(path, "no such file or folder")
            if path.is_dir() and is_image_folder(path):
                out.add(src, folder_images(path, side, max_per_source))
            else:
                out.add(src, dataset_frames(path, side, max_per_source))
    return out
