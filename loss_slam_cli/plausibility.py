"""Plausibility checks: inputs that are well-formed but would give a silently wrong result.

Each check raises an InputError (the result would be wrong) or logs a notice on the `loss_slam_cli.plausibility`
logger (the CLI shows it as a `loss-slam: note:` line) where the input is odd but usable. The pipeline calls
them at the boundaries (after opening a dataset, per frame read, after reading detections or a feature store).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from loss_slam_cli.errors import InputError

_log = logging.getLogger(__name__)

OFF_CENTRE = 0.2  # principal point farther than this fraction of the image size from its centre: a notice


def check_intrinsics(K: np.ndarray, image_size: tuple[int, int], source: str | Path | None = None) -> None:
    """K fits an image of `image_size` (width, height): positive focal lengths, principal point inside.

    A principal point outside the image is an error (a calibration of another camera or resolution lifts
    every pixel along a wrong ray); one far off centre is a notice."""
    w, h = int(image_size[0]), int(image_size[1])
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    where = f"intrinsics fx={fx:g} fy={fy:g} cx={cx:g} cy={cy:g}"
    if not all(np.isfinite([fx, fy, cx, cy])) or fx <= 0 or fy <= 0:
        raise InputError(source, f"{where}: focal lengths must be positive numbers")
    if not (-0.5 <= cx <= w - 0.5 and -0.5 <= cy <= h - 0.5):
        hint = ""
        if cx > w or cy > h:
            hint = f"; a calibration for a {2 * w}x{2 * h} image?" if cx < 2 * w and cy < 2 * h else ""
        raise InputError(source, f"{where}: the principal point lies outside the {w}x{h} image{hint}")
    if abs(cx - (w - 1) / 2) > OFF_CENTRE * w or abs(cy - (h - 1) / 2) > OFF_CENTRE * h:
        _log.warning(f"{source}: {where}: the principal point is far from the centre of the {w}x{h} image; "
                     "check the calibration is for this camera and resolution")


class FrameSizeCheck:
    """Every frame of a sequence has the size of the first (K is for one size)."""

    def __init__(self, source: str | Path | None = None):
        self.source = source
        self.size: tuple[int, int] | None = None
        self.first_index: int | None = None

    def __call__(self, index: int, image: np.ndarray) -> None:
        size = (int(image.shape[1]), int(image.shape[0]))
        if self.size is None:
            self.size, self.first_index = size, index
        elif size != self.size:
            raise InputError(self.source, f"frame {index} is {size[0]}x{size[1]}, frame {self.first_index} is "
                                          f"{self.size[0]}x{self.size[1]}: one sequence, one image size "
                                          "(the intrinsics are for one)")


def check_depth_size(index: int, rgb: np.ndarray, depth: np.ndarray, source: str | Path | None = None) -> None:
    if rgb.shape[:2] != depth.shape[:2]:
        raise InputError(source, f"frame {index}: depth is {depth.shape[1]}x{depth.shape[0]}, colour "
                                 f"{rgb.shape[1]}x{rgb.shape[0]}: depth must be registered to the colour image")


def check_detection_frames(frames: Sequence[Any], latent_dim: int, source: str | Path | None = None) -> None:
    """Detection frames (objects with .latent, .point, .range; frames with .frame_index, .timestamp):
    latents of the header's size and finite, points finite, frames in strictly increasing time order."""
    last = None
    for n, f in enumerate(frames):
        for i, o in enumerate(f.objects):
            latent = np.asarray(o.latent, dtype=np.float64)
            if latent.shape != (latent_dim,):
                raise InputError(source, f"frame {f.frame_index}: object {i}: latent of length {latent.size}, "
                                         f"expected {latent_dim} (features of another descriptor size mixed in?)")
            if not np.all(np.isfinite(latent)) or not np.any(latent):
                raise InputError(source, f"frame {f.frame_index}: object {i}: latent is NaN, infinite or zero "
                                         "(it would match nothing and make every detection a new landmark)")
            if not (np.all(np.isfinite(o.point)) and np.isfinite(o.range)):
                raise InputError(source, f"frame {f.frame_index}: object {i}: NaN or infinite 3-D point")
        if last is not None and not (f.timestamp > last.timestamp and f.frame_index > last.frame_index):
            raise InputError(source, f"frame {f.frame_index} (t = {f.timestamp:.6f}) comes after frame "
                                     f"{last.frame_index} (t = {last.timestamp:.6f}): frames must be in strictly "
                                     "increasing time order (a trajectory from them would be unsorted)")
        last = f


def notice_empty_detections(frames: Sequence[Any], source: str | Path | None = None) -> None:
    """A notice when no frame has an object, and why that may be (depth)."""
    if frames and not any(f.objects for f in frames):
        dropped = sum(int(getattr(f, "dropped_no_depth", 0)) for f in frames)
        why = (f"{dropped} objects were dropped for lack of valid depth (depth all zero or NaN? a wrong depth scale?)"
               if dropped else "check the depth images and the segment parameters")
        _log.warning(f"{source}: no objects in any of {len(frames)} frames; {why}")


def check_depth_readings(index: int, depth: np.ndarray, source: str | Path | None = None) -> bool:
    """True when the depth image has a valid reading; a notice names a frame whose depth is all 0 / NaN."""
    d = np.asarray(depth, dtype=np.float64)
    valid = bool(np.any(np.isfinite(d) & (d > 0)))
    if not valid:
        _log.warning(f"{source}: frame {index}: the depth image has no valid reading (all zero, NaN or infinite)")
    return valid


def check_descriptor_sizes(sizes: Iterable[tuple[int, int]], source: str | Path | None = None) -> None:
    """(frame index, descriptor size) pairs of one feature store all agree."""
    first: tuple[int, int] | None = None
    for index, dim in sizes:
        if first is None:
            first = (index, dim)
        elif dim != first[1]:
            raise InputError(source, f"frame {index} has {dim}-D descriptors, frame {first[0]} {first[1]}-D: "
                                     "features of two encoders in one store (re-extract with --overwrite)")


def check_same_dataset(recorded: dict[str, Any] | None, path: str | Path, frames: int,
                       timestamps: Sequence[float] | None = None, recorded_timestamps: Sequence[float] | None = None,
                       source: str | Path | None = None) -> None:
    """The dataset given now is the one a run was made from (its manifest's `dataset` entry).

    The same resolved path is the same dataset. Another path is accepted, with a notice, when it holds the
    same number of frames and the run's frames have the same stamps (a moved or copied recording);
    otherwise the run's features would be paired with another recording's images and depth: an error."""
    if not recorded or "path" not in recorded:
        return
    given = Path(path).resolve()
    if Path(recorded["path"]).resolve() == given:
        return
    same_count = recorded.get("frames") in (None, frames)
    same_stamps = (timestamps is not None and recorded_timestamps is not None and len(recorded_timestamps) > 0
                   and _same_stamps(timestamps, recorded_timestamps))
    if same_count and same_stamps:
        _log.warning(f"{source}: made from {recorded['path']}, now given {given}: same frames and stamps, "
                     "taken as the same recording")
        return
    differs = (f"{recorded.get('frames')} frames there, {frames} here" if not same_count
               else "other timestamps")
    raise InputError(source, f"the run was made from {recorded['path']}, not {given} ({differs}); give that "
                             "dataset, or another run folder")


def _same_stamps(timestamps: Sequence[float], recorded: Sequence[float], tolerance: float = 1e-6) -> bool:
    t = np.asarray(timestamps, dtype=np.float64)
    r = np.asarray(recorded, dtype=np.float64)
    idx = np.searchsorted(t, r)
    idx = np.clip(idx, 0, len(t) - 1)
    near = np.minimum(np.abs(t[idx] - r), np.abs(t[np.maximum(idx - 1, 0)] - r))
    return bool(len(t) and np.all(near <= tolerance))
