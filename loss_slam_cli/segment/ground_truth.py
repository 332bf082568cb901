"""Ground-truth instance masks beside a dataset (the sim writes them): which object each detection is.

`loss-slam sim` writes `masks.txt` (lines `timestamp masks/NNNNNN.png`, `#` comments) and uint16 PNGs
(0 = room, else the object id in objects.json) at the colour image's resolution, in the TUM folder itself
or beside the bag / mcap file. When they are there, `segment` gives each detection the `gt_object_id`
of the object that holds most of its mask's pixels, provided it holds at least half of them (a detection
that is mostly floor or wall gets none, so `slam`'s DA quality and map completeness cover the real
front end). A frame is matched to its mask by timestamp (within `max_time_diff`).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from loss_slam_cli.errors import InputError
from loss_slam_cli.input_files import is_present, read_text
from loss_slam_cli.segment.resample import resize_nearest_window

MASKS_LIST = "masks.txt"
MAJORITY = 0.5


class GroundTruthMasks:
    """The masks listed in one masks.txt, read on demand by timestamp."""

    def __init__(self, listing: Path):
        self.listing = listing
        stamps, files = [], []
        for n, line in enumerate(read_text(listing, "ground-truth mask list").splitlines(), start=1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            parts = line.split()
            try:
                stamps.append(float(parts[0]))
                files.append(listing.parent / parts[1])
            except (ValueError, IndexError):
                raise InputError(listing, f"line {n}: expected 'timestamp file', got '{line}'") from None
        self.timestamps = np.asarray(stamps, np.float64)
        self.files = files
        self.digest = hashlib.sha256(listing.read_bytes()).hexdigest()

    def at(self, timestamp: float, max_time_diff: float) -> np.ndarray | None:
        """The instance-id mask of the frame at `timestamp`, or None when no mask is that close."""
        if not len(self.files):
            return None
        i = int(np.argmin(np.abs(self.timestamps - timestamp)))
        if abs(self.timestamps[i] - timestamp) > max_time_diff:
            return None
        import cv2

        mask = cv2.imread(str(self.files[i]), cv2.IMREAD_UNCHANGED)
        if mask is None or mask.ndim != 2:
            raise InputError(self.files[i], "cannot read the ground-truth instance mask (uint16 PNG expected)")
        return mask


def find_ground_truth(dataset_path: str | Path) -> GroundTruthMasks | None:
    """The masks.txt in a dataset folder, or beside a dataset file / bag folder; None when there is none."""
    path = Path(dataset_path)
    for folder in (path, path.parent) if path.is_dir() else (path.parent,):
        listing = folder / MASKS_LIST
        if is_present(listing):  # a folder or unreadable file there is an error, not "no ground truth"
            return GroundTruthMasks(listing)
    return None


def ground_truth_id(mask: np.ndarray, truth: np.ndarray) -> int | None:
    """The object id (> 0) holding at least half of `mask`'s pixels (mask at any resolution), else None."""
    inside, r0, c0 = resize_nearest_window(mask, truth.shape[:2], mask.shape, (0, 0))  # the object's box only
    ids = truth[r0:r0 + inside.shape[0], c0:c0 + inside.shape[1]][inside]
    if ids.size == 0:
        return None
    values, counts = np.unique(ids, return_counts=True)
    best = int(np.argmax(counts))
    if values[best] == 0 or counts[best] < MAJORITY * ids.size:
        return None
    return int(values[best])
