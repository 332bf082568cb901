"""`--odometry` specs, and a trajectory's poses at the keyframes.

Specs: `dataset` (the automatic choice, odometry/resolve.py), `tf`, `topic:NAME`, `rgbd`, a TUM file path,
`noisy-gt:M[:SEED]`: the paper's protocol: ground truth at the keyframes, each relative keyframe motion
perturbed by zero-mean Gaussian noise of std `noisy_gt_base_std * M` per axis (odometry/noisy_gt.py).

Odometry is read at each keyframe stamp (interpolated between neighbouring samples). A keyframe inside a
gap between two odometry samples longer than `odometry_max_gap` seconds, or outside the odometry's time
span, has no odometry and is skipped by the keyframe loop; the next kept keyframe is linked to the last
one by their relative odometry, with a noise grown by sqrt(number of keyframe steps it spans).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from loss_slam_cli.datasets.sync import poses_at
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.keyframe_odometry import KeyframeOdometry
from loss_slam_cli.trajectory import Trajectory, read_tum

_NOISY_GT = re.compile(r"^noisy-gt:(?P<m>[0-9]*\.?[0-9]+)(?::(?P<seed>-?\d+))?$")
END_TOLERANCE = 0.02  # s: a keyframe this close past the odometry's ends still takes the end sample


@dataclass(frozen=True)
class OdometrySpec:
    kind: str  # dataset (the automatic choice) | tf | topic | rgbd | file | noisy-gt
    path: Path | None = None
    multiplier: float = 0.0
    seed: int = 0
    topic: str = ""

    @property
    def label(self) -> str:
        if self.kind == "noisy-gt":
            return f"noisy-gt:{self.multiplier:g}:{self.seed}"
        if self.kind == "topic":
            return f"topic:{self.topic}"
        return str(self.path) if self.kind == "file" else self.kind


def parse_odometry_spec(spec: str, default_seed: int = 0) -> OdometrySpec:
    """'dataset' (or 'auto') | 'tf' | 'topic:NAME' | 'rgbd' | 'noisy-gt:M[:SEED]' | a TUM file path."""
    spec = spec.strip()
    if spec in ("dataset", "auto", "tf", "rgbd"):
        return OdometrySpec("dataset" if spec == "auto" else spec)
    if spec.startswith("topic:"):
        if not spec[6:].strip():
            raise UsageError(f"--odometry {spec!r}: expected topic:NAME (e.g. topic:/odom)")
        return OdometrySpec("topic", topic=spec[6:].strip())
    if spec.startswith("noisy-gt"):
        m = _NOISY_GT.match(spec)
        if not m:
            raise UsageError(f"--odometry {spec!r}: expected noisy-gt:M or noisy-gt:M:SEED (e.g. noisy-gt:3:0)")
        seed = int(m.group("seed")) if m.group("seed") is not None else default_seed
        if seed < 0:
            raise UsageError(f"--odometry {spec!r}: the seed must be >= 0, got {seed}")
        return OdometrySpec("noisy-gt", multiplier=float(m.group("m")), seed=seed)
    path = Path(spec)
    if not path.is_file():
        raise UsageError(
            f"--odometry {spec!r}: not 'dataset', 'tf', 'topic:NAME', 'rgbd', 'noisy-gt:M[:SEED]' or an existing TUM file"
        )
    return OdometrySpec("file", path=path)


def odometry_at_keyframes(trajectory: Trajectory, stamps: np.ndarray, max_gap: float) -> tuple[np.ndarray, np.ndarray]:
    """(N,4,4) poses at the stamps and a validity mask; stamps inside gaps longer than max_gap are invalid."""
    stamps = np.asarray(stamps, dtype=float)
    found = poses_at(trajectory, stamps, END_TOLERANCE)
    ts = trajectory.timestamps
    k = np.searchsorted(ts, stamps, side="left")
    inside = (k > 0) & (k < len(ts))
    exact = np.zeros(len(stamps), dtype=bool)
    exact[k < len(ts)] = ts[k[k < len(ts)]] == stamps[k < len(ts)]
    gap = np.zeros(len(stamps))
    gap[inside] = ts[k[inside]] - ts[k[inside] - 1]
    valid = np.array([p is not None for p in found]) & (exact | ~inside | (gap <= max_gap))
    poses = np.tile(np.eye(4), (len(stamps), 1, 1))
    for i, p in enumerate(found):
        if p is not None and valid[i]:
            poses[i] = p
    return poses, valid


def keyframe_odometry(
    spec: OdometrySpec,
    stamps: np.ndarray,
    *,
    dataset_odometry: Trajectory | None,
    groundtruth: Trajectory | None,
    sigma_rotation: float,
    sigma_translation: float,
    noisy_gt_base_std: float,
    max_gap: float,
    dataset_name: str = "the dataset",
) -> KeyframeOdometry:
    """Resolve an odometry source to poses at the keyframe stamps."""
    stamps = np.asarray(stamps, dtype=float)
    if spec.kind == "noisy-gt":
        if groundtruth is None:
            raise UsageError(f"--odometry {spec.label}: {dataset_name} has no ground truth to perturb")
        from loss_slam_cli.odometry.noisy_gt import add_odometry_noise

        gt_poses, valid = odometry_at_keyframes(groundtruth, stamps, max_gap)
        if not valid.any():
            raise InputError(dataset_name, "ground truth does not cover any keyframe")
        noisy = add_odometry_noise(
            Trajectory.from_poses(stamps[valid], gt_poses[valid]), spec.multiplier, spec.seed, base_std=noisy_gt_base_std
        )
        poses = gt_poses.copy()
        poses[valid] = noisy.poses()
        sigma = max(noisy_gt_base_std * spec.multiplier, 1e-6)
        return KeyframeOdometry(stamps, poses, valid, sigma, sigma, spec.label)
    if spec.kind == "file":
        source = read_tum(spec.path)  # type: ignore[arg-type]
    else:
        if dataset_odometry is None:
            raise UsageError(
                f"{dataset_name} has no odometry of its own: pass --odometry noisy-gt:M or --odometry FILE.tum"
            )
        source = dataset_odometry
    poses, valid = odometry_at_keyframes(source, stamps, max_gap)
    if not valid.any():
        where = spec.path if spec.kind == "file" else dataset_name
        raise InputError(where, "odometry does not cover any keyframe (check the timestamps)")
    return KeyframeOdometry(stamps, poses, valid, sigma_rotation, sigma_translation, spec.label)
