"""Where the views put things: the ground truth's frame mapped into the run's, and the plane a top view shows.

The run's world is its odometry frame, anchored at the first keyframe (the prior). Ground truth and the
sim's objects live in the dataset's world; `groundtruth_to_run` is the transform that puts the first
keyframe's ground-truth pose on its odometry pose (the same anchoring the run uses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loss_slam_cli.trajectory import Trajectory
from loss_slam_cli.transforms import invert

MATCH_TOLERANCE = 0.02  # s, the keyframe stamp vs the nearest ground-truth stamp


def groundtruth_to_run(groundtruth: Trajectory | None, anchor: Trajectory) -> np.ndarray | None:
    """4x4 T_run_gt from the first anchor pose that has a ground-truth pose within MATCH_TOLERANCE."""
    if groundtruth is None or len(groundtruth) == 0 or len(anchor) == 0:
        return None
    stamps = groundtruth.timestamps
    for k, t in enumerate(anchor.timestamps):
        j = int(np.clip(np.searchsorted(stamps, t), 1, len(stamps) - 1)) if len(stamps) > 1 else 0
        j = j - 1 if len(stamps) > 1 and abs(stamps[j - 1] - t) <= abs(stamps[j] - t) else j
        if abs(stamps[j] - t) <= MATCH_TOLERANCE:
            return anchor.poses()[k] @ invert(groundtruth.poses()[j])
    return None


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.asarray(points, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]


@dataclass(frozen=True)
class MapPlane:
    """An orthonormal basis: `u`, `v` span the drawn plane, `up` points out of it (towards the viewer)."""

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    up: np.ndarray
    source: str  # gravity | motion (PCA) | camera (mean camera up)

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N,3) -> (N,2) plane coordinates in metres."""
        centred = np.asarray(points, dtype=np.float64).reshape(-1, 3) - self.origin
        return np.stack([centred @ self.u, centred @ self.v], axis=1)

    def project_covariance(self, covariance: np.ndarray) -> np.ndarray:
        B = np.stack([self.u, self.v])
        return B @ covariance @ B.T


PLANAR_RATIO = 0.25  # smallest / middle principal variance below this: the motion is flat ...
SPREAD_RATIO = 0.01  # ... and middle / largest above this: it spans a plane, not a line


def _basis(up: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """u along the motion's main direction within the plane, v = up x u (a right-handed view from above)."""
    centred = positions - positions.mean(axis=0)
    flat = centred - np.outer(centred @ up, up)
    main = np.linalg.svd(flat, full_matrices=False)[2][0] if len(flat) > 1 and np.any(flat) else np.eye(3)[0]
    u = main - (main @ up) * up
    if np.linalg.norm(u) < 1e-9:
        u = np.eye(3)[int(np.argmin(np.abs(up)))] - up * up[int(np.argmin(np.abs(up)))]
    u /= np.linalg.norm(u)
    return u, np.cross(up, u)


def map_plane(trajectory: Trajectory, gravity_up: np.ndarray | None = None) -> MapPlane:
    """The top-view plane: normal to gravity where known, else the plane the motion spans (PCA), else
    (a motion along a line) normal to the cameras' mean up axis (-y of the optical frame)."""
    positions = trajectory.positions
    origin = positions.mean(axis=0) if len(positions) else np.zeros(3)
    if gravity_up is not None:
        up, source = np.asarray(gravity_up, dtype=np.float64), "gravity"
    else:
        centred = positions - origin
        values, vectors = np.linalg.eigh(centred.T @ centred / max(len(positions), 1))
        camera_up = -trajectory.poses()[:, :3, 1].mean(axis=0) if len(positions) else np.eye(3)[2]
        flat = values[1] > 0 and values[0] / values[1] < PLANAR_RATIO
        if flat and values[1] / values[2] > SPREAD_RATIO:
            up, source = vectors[:, 0], "motion"
            if up @ camera_up < 0:
                up = -up  # look from the side the cameras' up points to
        else:
            up, source = camera_up, "camera"
    up = up / np.linalg.norm(up)
    u, v = _basis(up, positions)
    return MapPlane(origin, u, v, up, source)
