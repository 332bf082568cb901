"""The object map the association gates read: landmark latents, when each was created, a spatial index.

A landmark's latent is the normalised running mean of the latents of the detections assigned to it
(the sum is kept, the unit vector is what the cosine gate compares). Positions live in iSAM2; the grid
holds a copy that is refreshed for every candidate the gates look at, and for all landmarks every
`grid_refresh_every` keyframes, so a query sees positions at most that many keyframes old.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loss_slam_cli.slam.spatial_index import SpatialGrid


@dataclass
class LandmarkRecord:
    id: int
    first_seen: int  # keyframe (pose) index
    assigned: int = 0  # detections folded into the latent so far


class LandmarkMap:
    def __init__(self, latent_dim: int, grid_cell: float):
        self.latent_dim = int(latent_dim)
        self.grid = SpatialGrid(grid_cell)
        self.records: list[LandmarkRecord] = []
        self._sums = np.zeros((64, self.latent_dim))
        self._units = np.zeros((64, self.latent_dim))

    def __len__(self) -> int:
        return len(self.records)

    def create(self, latent: np.ndarray, position: np.ndarray, keyframe: int) -> int:
        j = len(self.records)
        if j == len(self._sums):
            self._sums = np.vstack([self._sums, np.zeros_like(self._sums)])
            self._units = np.vstack([self._units, np.zeros_like(self._units)])
        self.records.append(LandmarkRecord(j, keyframe))
        self.grid.set(j, position)
        self.observe(j, latent)
        return j

    def observe(self, j: int, latent: np.ndarray) -> None:
        """Fold one assigned detection's latent into the landmark's running mean."""
        self._sums[j] += np.asarray(latent, dtype=float)
        n = np.linalg.norm(self._sums[j])
        self._units[j] = self._sums[j] / n if n > 0 else 0.0
        self.records[j].assigned += 1

    def latent(self, j: int) -> np.ndarray:
        return self._units[j].copy()

    def latents(self, ids: list[int]) -> np.ndarray:
        """(len(ids), D) unit latents."""
        return self._units[ids]
