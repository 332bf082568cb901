"""A uniform hash grid over landmark positions: radius queries that touch only the cells the ball overlaps.

With cells as large as the search radius a query reads 27 cells, whatever the size of the map.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np


class SpatialGrid:
    """Points in a uniform hash grid; radius queries touch only the cells the ball overlaps."""

    def __init__(self, cell_size: float):
        if not cell_size > 0:
            raise ValueError("cell size must be positive")
        self.cell_size = float(cell_size)
        self._cells: dict[tuple[int, int, int], set[int]] = defaultdict(set)
        self._where: dict[int, tuple[int, int, int]] = {}
        self._pos: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self._pos)

    def _cell(self, p: np.ndarray) -> tuple[int, int, int]:
        c = np.floor(np.asarray(p, dtype=float) / self.cell_size).astype(int)
        return int(c[0]), int(c[1]), int(c[2])

    def set(self, item: int, position: np.ndarray) -> None:
        """Insert an item or move it."""
        cell = self._cell(position)
        old = self._where.get(item)
        if old != cell:
            if old is not None:
                self._cells[old].discard(item)
                if not self._cells[old]:
                    del self._cells[old]
            self._cells[cell].add(item)
            self._where[item] = cell
        self._pos[item] = np.asarray(position, dtype=float).copy()

    def remove(self, item: int) -> None:
        cell = self._where.pop(item)
        self._cells[cell].discard(item)
        if not self._cells[cell]:
            del self._cells[cell]
        del self._pos[item]

    def position(self, item: int) -> np.ndarray:
        return self._pos[item]

    def query(self, center: np.ndarray, radius: float) -> list[int]:
        """Items within `radius` of `center`, sorted by id (deterministic)."""
        lo = self._cell(np.asarray(center) - radius)
        hi = self._cell(np.asarray(center) + radius)
        found = []
        r2 = radius * radius
        for i in range(lo[0], hi[0] + 1):
            for j in range(lo[1], hi[1] + 1):
                for k in range(lo[2], hi[2] + 1):
                    for item in self._cells.get((i, j, k), ()):
                        d = self._pos[item] - center
                        if float(d @ d) <= r2:
                            found.append(item)
        return sorted(found)
