"""Hand-painted RGB-D frames with ground truth for the segment tests.

A textured background wall (id -1) and floor (id -2), with fronto-parallel textured objects (ids > 0),
rectangles and disks, each at a constant true depth, so that the true 3-D surface is known exactly.
Depth gets Gaussian noise of DEPTH_SIGMA and a few random holes (NaN).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loss_slam_cli.feature_store import FeatureStore, FrameFeatures
from loss_slam_cli.frame import Frame
from loss_slam_cli.segment.oracle_features import oracle_features

DEPTH_SIGMA = 0.005
WALL, FLOOR = -1, -2


@dataclass
class PaintedObject:
    id: int
    shape: str  # "rect" | "disk"
    box: tuple[int, int, int, int]  # x0, y0, x1, y1 (disk: its bounding box)
    color: tuple[int, int, int]
    depth: float


@dataclass
class PaintedFrame:
    rgb: np.ndarray
    depth: np.ndarray
    ids: np.ndarray
    K: np.ndarray
    objects: list[PaintedObject]
    true_depth: np.ndarray


def intrinsics(width: int, height: int) -> np.ndarray:
    f = 1.1 * width
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


def default_objects() -> list[PaintedObject]:
    """For a 320x240 frame: three objects inside the image, one cut by the right border."""
    return [
        PaintedObject(1, "rect", (30, 40, 110, 120), (200, 40, 40), 1.5),
        PaintedObject(2, "disk", (150, 60, 220, 130), (40, 60, 210), 1.2),
        PaintedObject(3, "rect", (90, 150, 190, 205), (230, 200, 30), 1.8),
        PaintedObject(4, "rect", (270, 30, 320, 110), (40, 190, 60), 1.4),  # touches the border
    ]


def paint_frame(
    width: int = 320, height: int = 240, objects: list[PaintedObject] | None = None, seed: int = 0,
    hole_fraction: float = 0.02,
) -> PaintedFrame:
    rng = np.random.default_rng(seed)
    objects = default_objects() if objects is None else objects
    yy, xx = np.mgrid[0:height, 0:width]
    floor_row = int(height * 0.8)
    ids = np.where(yy >= floor_row, FLOOR, WALL).astype(np.int32)
    rgb = np.zeros((height, width, 3), np.float64)
    rgb[ids == WALL] = (150, 150, 140)
    rgb[ids == FLOOR] = (110, 80, 60)
    true_depth = np.where(ids == WALL, 3.0, 2.6).astype(np.float64)
    for obj in sorted(objects, key=lambda o: -o.depth):  # far to near: nearer objects occlude
        x0, y0, x1, y1 = obj.box
        if obj.shape == "rect":
            inside = (xx >= x0) & (xx < x1) & (yy >= y0) & (yy < y1)
        else:
            cx, cy = (x0 + x1 - 1) / 2, (y0 + y1 - 1) / 2
            inside = ((xx - cx) / ((x1 - x0) / 2)) ** 2 + ((yy - cy) / ((y1 - y0) / 2)) ** 2 <= 1.0
        ids[inside] = obj.id
        rgb[inside] = obj.color
        stripes = ((xx + 2 * yy) // 6) % 2 == 0  # a texture that stays within the object's colour
        rgb[inside & stripes] *= 0.8
        true_depth[inside] = obj.depth
    rgb += rng.normal(0.0, 6.0, rgb.shape)
    depth = (true_depth + rng.normal(0.0, DEPTH_SIGMA, true_depth.shape)).astype(np.float32)
    depth[rng.random(depth.shape) < hole_fraction] = np.nan
    return PaintedFrame(
        rgb=np.clip(np.rint(rgb), 0, 255).astype(np.uint8),
        depth=depth,
        ids=ids,
        K=intrinsics(width, height),
        objects=objects,
        true_depth=true_depth,
    )


def features_for(frame: PaintedFrame, frame_index: int = 0, timestamp: float = 0.0, **kw) -> FrameFeatures:
    return oracle_features(frame.ids, frame_index=frame_index, timestamp=timestamp, seed=frame_index, **kw)


def write_store(run_dir, frames: list[PaintedFrame], dataset_path=None, dataset_format="tum", **kw) -> FeatureStore:
    """A feature store as `extract` writes it (manifest + one npz per frame) with oracle features."""
    store = FeatureStore(run_dir)
    for i, f in enumerate(frames):
        store.write(features_for(f, frame_index=i, timestamp=float(i) * 0.2, **kw))
    manifest = {
        "encoder": {"name": "oracle"},
        "frames": list(range(len(frames))),
    }
    if dataset_path is not None:
        manifest["dataset"] = {"path": str(dataset_path), "format": dataset_format}
    store.write_manifest(manifest)
    return store


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / union if union else 0.0


class MemorySequence:
    """An in-memory dataset: what `segment` needs of datasets.Sequence (len, [i] -> Frame, timestamps)."""

    def __init__(self, frames: list[PaintedFrame], dt: float = 0.2):
        self.frames = frames
        self.dt = dt

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, index: int) -> Frame:
        f = self.frames[index]
        return Frame(timestamp=index * self.dt, rgb=f.rgb, depth=f.depth, K=f.K)

    @property
    def timestamps(self) -> np.ndarray:
        return np.arange(len(self.frames)) * self.dt
