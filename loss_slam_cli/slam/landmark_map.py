"""The object map the association gates read: landmark latents, lifecycle states, a spatial index.

A landmark's latent is the normalised running mean of the latents of the detections assigned to it
(the sum is kept, the unit vector is what the cosine gate compares). Positions live in iSAM2; the grid
holds a copy that is refreshed for every candidate the gates look at, and for all landmarks every
`grid_refresh_every` keyframes, so a query sees positions at most that many keyframes old.

Lifecycle: a landmark is born `tentative`; it becomes `confirmed` once `confirm_observations` detections
(its first included) were assigned to it within `confirm_window` seconds of its first one. A tentative
landmark whose window has passed is `discarded`; a landmark folded into another one is `merged`. Discarded
and merged landmarks leave the grid (no detection can reach them) and keep their record for the report.
A discarded landmark stays *dormant* for `revive_window` seconds: its last position and marginal covariance
sit in a second grid (`dormant`) where slam/revival.py looks for it when a new landmark is made near it; a
revived one is folded into that new landmark (`revive`: status `merged`), which counts its detections.
Ids are never reused.
Each landmark also keeps the widths of its detections (m: box width x depth / focal length, when the caller
knows them): its `size`, the median, is how large the object looks, which the merge rules scale with.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from loss_slam_cli.slam.spatial_index import SpatialGrid

TENTATIVE, CONFIRMED, DISCARDED, MERGED = "tentative", "confirmed", "discarded", "merged"


@dataclass
class LandmarkRecord:
    id: int
    first_seen: int  # keyframe (pose) index
    first_stamp: float = 0.0  # s
    assigned: int = 0  # detections folded into the latent so far
    status: str = TENTATIVE
    merged_into: int | None = None
    retired_at: int | None = None  # keyframe at which it was discarded or merged
    keyframes: set[int] = field(default_factory=set)  # keyframes whose detections were assigned to it
    retired_stamp: float | None = None  # s, when it was discarded (dormant until revive_window after it)

    @property
    def live(self) -> bool:
        return self.status in (TENTATIVE, CONFIRMED)


def detection_width(bbox: tuple[int, int, int, int], depth: float, focal_length: float) -> float | None:
    """A detection's width in metres at its depth (None without a focal length)."""
    return (bbox[2] - bbox[0]) * float(depth) / focal_length if focal_length > 0 else None


class LandmarkMap:
    def __init__(self, latent_dim: int, grid_cell: float, confirm_observations: int = 1, confirm_window: float = 0.0,
                 revive_window: float = 0.0):
        self.latent_dim = int(latent_dim)
        self.grid = SpatialGrid(grid_cell)
        self.dormant = SpatialGrid(grid_cell)  # discarded landmarks that a new one may still revive
        self.dormant_covariance: dict[int, np.ndarray] = {}  # their marginal covariance when discarded
        self.revive_window = float(revive_window)
        self.records: list[LandmarkRecord] = []
        self.confirm_observations = int(confirm_observations)
        self.confirm_window = float(confirm_window)
        self.tentative: set[int] = set()
        self._sums = np.zeros((64, self.latent_dim))
        self._units = np.zeros((64, self.latent_dim))
        self._widths: dict[int, list[float]] = {}

    def __len__(self) -> int:
        """Landmarks ever created (ids run 0..len-1); `live_ids()` are those still on the map."""
        return len(self.records)

    def live_ids(self) -> list[int]:
        return [r.id for r in self.records if r.live]

    def create(
        self, latent: np.ndarray, position: np.ndarray, keyframe: int, stamp: float, width: float | None = None
    ) -> int:
        j = len(self.records)
        if j == len(self._sums):
            self._sums = np.vstack([self._sums, np.zeros_like(self._sums)])
            self._units = np.vstack([self._units, np.zeros_like(self._units)])
        self.records.append(LandmarkRecord(j, keyframe, float(stamp)))
        self.tentative.add(j)
        self.grid.set(j, position)
        self.observe(j, latent, keyframe, stamp, width)
        return j

    def observe(self, j: int, latent: np.ndarray, keyframe: int, stamp: float, width: float | None = None) -> None:
        """Fold one assigned detection's latent (and its width, m) into the landmark; confirm it when it qualifies."""
        if width is not None and np.isfinite(width) and width > 0:
            self._widths.setdefault(j, []).append(float(width))
        self._sums[j] += np.asarray(latent, dtype=float)
        self._normalise(j)
        rec = self.records[j]
        rec.assigned += 1
        rec.keyframes.add(keyframe)
        if rec.status == TENTATIVE and rec.assigned >= self.confirm_observations and stamp - rec.first_stamp <= self.confirm_window + 1e-9:
            rec.status = CONFIRMED
            self.tentative.discard(j)

    def _normalise(self, j: int) -> None:
        n = np.linalg.norm(self._sums[j])
        self._units[j] = self._sums[j] / n if n > 0 else 0.0

    def expired(self, stamp: float) -> list[int]:
        """Tentative landmarks whose confirmation window has passed at `stamp` (sorted)."""
        return sorted(j for j in self.tentative if stamp - self.records[j].first_stamp > self.confirm_window + 1e-9)

    def discard(self, j: int, keyframe: int, stamp: float, position: np.ndarray, covariance: np.ndarray) -> None:
        """Retire an unconfirmed landmark; with a revive window it stays dormant at `position` (its estimate)."""
        self._retire(j, DISCARDED, keyframe)
        self.records[j].retired_stamp = float(stamp)
        if self.revive_window > 0:
            self.dormant.set(j, position)
            self.dormant_covariance[j] = np.asarray(covariance, dtype=float)

    def forget_dormant(self, stamp: float) -> list[int]:
        """Dormant landmarks discarded more than revive_window before `stamp` can no longer be revived (returned)."""
        old = [j for j in self.dormant_covariance if stamp - self.records[j].retired_stamp > self.revive_window + 1e-9]
        for j in old:
            self._wake(j)
        return old

    def _wake(self, j: int) -> None:
        self.dormant.remove(j)
        del self.dormant_covariance[j]

    def revive(self, keep: int, dormant: int) -> None:
        """Fold dormant landmark `dormant` into the new landmark `keep`: latent sums and counts add, and `keep`
        is confirmed once the two hold confirm_observations detections (the revival is the re-observation)."""
        self._fold(keep, dormant)
        self._wake(dormant)
        b = self.records[dormant]
        b.status, b.merged_into = MERGED, keep

    def merge(self, keep: int, gone: int, keyframe: int) -> None:
        """Fold landmark `gone` into `keep`: latent sums and counts add; `keep` is confirmed if either was or
        the two together have enough detections (both are live, so both are inside their windows)."""
        self._fold(keep, gone)
        self._retire(gone, MERGED, keyframe)
        self.records[gone].merged_into = keep

    def _fold(self, keep: int, gone: int) -> None:
        """`gone`'s latent sum, detections, keyframes and first sighting added to `keep`'s; `keep` confirmed if
        `gone` was or the two hold confirm_observations detections."""
        a, b = self.records[keep], self.records[gone]
        self._widths.setdefault(keep, []).extend(self._widths.pop(gone, []))
        self._sums[keep] += self._sums[gone]
        self._normalise(keep)
        a.assigned += b.assigned
        a.keyframes |= b.keyframes
        if a.status == TENTATIVE and (b.status == CONFIRMED or a.assigned >= self.confirm_observations):
            a.status = CONFIRMED
            self.tentative.discard(keep)
        a.first_seen, a.first_stamp = min(a.first_seen, b.first_seen), min(a.first_stamp, b.first_stamp)

    def _retire(self, j: int, status: str, keyframe: int) -> None:
        rec = self.records[j]
        rec.status, rec.retired_at = status, keyframe
        self.tentative.discard(j)
        self.grid.remove(j)

    def size(self, j: int) -> float:
        """The median width of landmark j's detections (m; 0 when none was given)."""
        w = self._widths.get(j)
        return float(np.median(w)) if w else 0.0

    def latent(self, j: int) -> np.ndarray:
        return self._units[j].copy()

    def latents(self, ids: list[int]) -> np.ndarray:
        """(len(ids), D) unit latents."""
        return self._units[ids]
