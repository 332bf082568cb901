"""Aligning an estimate to its reference: Umeyama SE(3) / Sim(3), scale only, origin.

An alignment (R, t, s) maps an estimated pose (R_i, p_i) to (R R_i, s R p_i + t). The modes follow evo:
- `align`: SE(3) Umeyama on the positions (s = 1);
- `align` + `correct_scale`: Sim(3) Umeyama;
- `correct_scale` alone: the Sim(3) Umeyama scale, applied to the positions only (R = I, t = 0);
- `align_origin`: the first estimated pose is moved onto the first reference pose (after the scale,
  when `correct_scale` is also given).
`n_to_align` fits the Umeyama solution on the first n matched poses only; it is then applied to all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.transforms import invert

MIN_POSES_TO_ALIGN = 3


@dataclass(frozen=True)
class Alignment:
    """The similarity applied to the estimate; `method` is one of none, se3, sim3, scale, origin, scale+origin."""

    method: str
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    poses_used: int  # matched poses the fit used (0: none)

    @property
    def matrix(self) -> np.ndarray:
        """4x4 Sim(3) acting on positions: [[s R, t], [0, 1]]."""
        T = np.eye(4)
        T[:3, :3] = self.scale * self.rotation
        T[:3, 3] = self.translation
        return T


IDENTITY = Alignment("none", np.eye(3), np.zeros(3), 1.0, 0)


def umeyama(source: np.ndarray, target: np.ndarray, with_scale: bool) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares (R, t, s) with target ~ s R source + t (Umeyama 1991); (N,3) point arrays.

    s is 1 unless `with_scale`. Raises InputError for fewer than 3 points or a degenerate
    (collinear or coincident) point set, where the rotation is not determined.
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if source.shape != target.shape or source.ndim != 2:
        raise ValueError(f"point sets differ in shape: {source.shape} vs {target.shape}")
    n, dim = source.shape
    if n < MIN_POSES_TO_ALIGN:
        raise InputError(None, f"{n} matched poses to align, alignment needs at least {MIN_POSES_TO_ALIGN}")
    source_mean = source.mean(axis=0)
    target_mean = target.mean(axis=0)
    source_centred = source - source_mean
    target_centred = target - target_mean
    source_variance = np.sum(source_centred**2) / n
    covariance = target_centred.T @ source_centred / n
    u, singular_values, vt = np.linalg.svd(covariance)
    # Umeyama's rank condition (the same threshold evo uses): rank(covariance) >= dim - 1.
    if np.count_nonzero(singular_values > np.finfo(np.float64).eps) < dim - 1:
        raise InputError(None, "the matched positions are degenerate (collinear or coincident): cannot align")
    reflection = np.ones(dim)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        reflection[-1] = -1.0
    rotation = (u * reflection) @ vt
    scale = float(np.sum(singular_values * reflection) / source_variance) if with_scale else 1.0
    translation = target_mean - scale * (rotation @ source_mean)
    return rotation, translation, scale


def apply_alignment(poses: np.ndarray, alignment: Alignment) -> np.ndarray:
    """(N,4,4) estimated poses mapped by the alignment (R R_i, s R p_i + t)."""
    poses = np.asarray(poses, dtype=np.float64)
    out = poses.copy()
    out[:, :3, :3] = alignment.rotation @ poses[:, :3, :3]
    out[:, :3, 3] = (alignment.scale * poses[:, :3, 3]) @ alignment.rotation.T + alignment.translation
    return out


def align_poses(
    reference: np.ndarray,
    estimate: np.ndarray,
    *,
    align: bool = False,
    correct_scale: bool = False,
    align_origin: bool = False,
    n_to_align: int | None = None,
) -> tuple[np.ndarray, Alignment]:
    """Align matched (N,4,4) estimated poses to the reference ones; returns (aligned poses, alignment).

    `n_to_align` None (or -1, evo's spelling) fits on all matched poses.
    """
    if align and align_origin:
        raise UsageError("--align and --align-origin cannot be combined")
    reference = np.asarray(reference, dtype=np.float64)
    estimate = np.asarray(estimate, dtype=np.float64)
    if reference.shape != estimate.shape:
        raise ValueError("reference and estimate differ in the number of poses")
    alignment = IDENTITY
    if align or correct_scale:
        n = len(estimate) if n_to_align is None or n_to_align == -1 else n_to_align
        if n < MIN_POSES_TO_ALIGN:
            raise InputError(None, f"{n} poses to align (n_to_align), alignment needs at least {MIN_POSES_TO_ALIGN}")
        used = min(n, len(estimate))
        rotation, translation, scale = umeyama(estimate[:used, :3, 3], reference[:used, :3, 3], correct_scale)
        if align:
            alignment = Alignment("sim3" if correct_scale else "se3", rotation, translation, scale, used)
        else:
            alignment = Alignment("scale", np.eye(3), np.zeros(3), scale, used)
    aligned = apply_alignment(estimate, alignment) if alignment is not IDENTITY else estimate.copy()
    if align_origin:
        to_origin = reference[0] @ invert(aligned[0])
        origin = Alignment(
            "scale+origin" if correct_scale else "origin",
            to_origin[:3, :3],
            to_origin[:3, 3],
            alignment.scale,
            alignment.poses_used if correct_scale else 1,
        )
        aligned = apply_alignment(estimate, origin)
        alignment = origin
    return aligned, alignment
