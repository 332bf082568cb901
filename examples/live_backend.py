"""Feed loss-slam's back end frame by frame, as a ROS node would: one keyframe in, its estimate out.

    python examples/live_backend.py sample_data/sim_room

Here the keyframes come from a sim folder (its oracle detections and its odometry.txt); in a robot they come
from your own callbacks: the odometry pose T_odom_cam at the keyframe's stamp (e.g. from /tf), and the objects
your front end found, each a `Detection(bearing, range, point, latent)` in the camera optical frame.
"""

from __future__ import annotations

import sys
from pathlib import Path

from loss_slam_cli.config import SlamConfig
from loss_slam_cli.datasets import open_sequence
from loss_slam_cli.detections import read_detections
from loss_slam_cli.pipeline.slam_run import slam_params
from loss_slam_cli.slam.backend import Backend, OdometryNoise


def main(folder: Path) -> None:
    detections = read_detections(folder / "detections_oracle.jsonl")
    with open_sequence(folder) as sequence:
        odometry = sequence.odometry  # T_odom_cam at the frames' stamps
        focal = float(sequence.K[0, 0])
    cfg = SlamConfig(backend="em")
    backend = Backend(
        slam_params(cfg, focal_length=focal),
        latent_dim=detections.latent_dim,
        odometry_noise=OdometryNoise(cfg.odometry_sigma_rotation, cfg.odometry_sigma_translation, keyframe_period=0.2),
    )
    poses = dict(zip(odometry.timestamps.round(6), odometry.poses()))
    for frame in detections.frames:  # your callback, once per keyframe
        estimate = backend.add_keyframe(frame.timestamp, poses[round(frame.timestamp, 6)], frame.objects, frame.frame_index)
        x, y, z = estimate.pose[:3, 3]
        kinds = [d.kind for d in estimate.decisions]
        print(f"t={frame.timestamp:.2f}  pose ({x:+.3f}, {y:+.3f}, {z:+.3f})  {len(kinds)} detections: "
              f"{kinds.count('new')} new, {len(kinds) - kinds.count('new')} re-observed  map {estimate.landmarks}")
    result = backend.finish()  # the smoothed trajectory and the map, as `loss-slam slam` writes them
    print(f"{len(result.trajectory.timestamps)} keyframes, {len(result.landmarks)} landmarks")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "sample_data/sim_room"))
