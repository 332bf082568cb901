"""What `slam` leaves in RUN/: trajectories, the landmark map, the run report and a picture of the map.

    trajectory.tum   estimated T_world_cam at the kept keyframes (TUM, evo-readable)
    odometry.tum     the odometry the run used, at the same keyframes (compare the two with evo)
    landmarks.json   schema `loss-slam/landmarks` version 1 (below)
    report.json      schema `loss-slam/slam-report` version 1: speed, stage times, memory, counts, DA quality
    map.png          top view (views/map_png.py): paths, landmarks with 95 % ellipses, ground-truth objects

landmarks.json: {"schema", "version", "backend", "latent_dim", "frame", "landmarks": [ {"id", "position" [3, m],
"covariance" [3x3, m^2, marginal from iSAM2], "latent" [D, unit], "observations", "first_seen" and "last_seen"
({"keyframe", "frame_index", "timestamp"}), "frames" [frame_index of every keyframe that observed it],
"gt_object_id" (majority object, sim only)} ]}.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any, Sequence

from loss_slam_cli.atomic import write_text_atomic
from loss_slam_cli.detections import FrameDetections
from loss_slam_cli.slam.keyframe_loop import SlamResult
from loss_slam_cli.trajectory import Trajectory, write_tum

LANDMARKS_SCHEMA = "loss-slam/landmarks"
REPORT_SCHEMA = "loss-slam/slam-report"
VERSION = 1
TRAJECTORY, ODOMETRY, LANDMARKS, REPORT, MAP_PNG = "trajectory.tum", "odometry.tum", "landmarks.json", "report.json", "map.png"


def _r(x: float, nd: int = 6) -> float:
    return round(float(x), nd)


def landmarks_document(result: SlamResult, frames: Sequence[FrameDetections], latent_dim: int) -> dict[str, Any]:
    def seen(k: int) -> dict[str, Any]:
        fr = frames[result.keyframe_frames[k]]
        return {"keyframe": k, "frame_index": fr.frame_index, "timestamp": fr.timestamp}

    majority: dict[int, Counter] = {}
    for o in result.observations:
        if o.gt_object_id is not None:
            majority.setdefault(o.landmark, Counter())[o.gt_object_id] += 1
    items = []
    for lm in result.landmarks:
        ks = lm.frames or [lm.created_at]
        item = {
            "id": lm.id,
            "position": [_r(v) for v in lm.position],
            "covariance": [[float(f"{v:.6g}") for v in row] for row in lm.covariance],
            "latent": [_r(v, 7) for v in lm.latent],
            "observations": lm.observations,
            "first_seen": seen(ks[0]),
            "last_seen": seen(ks[-1]),
            "frames": [frames[result.keyframe_frames[k]].frame_index for k in lm.frames],
        }
        if lm.id in majority:
            item["gt_object_id"] = int(majority[lm.id].most_common(1)[0][0])
        items.append(item)
    return {
        "schema": LANDMARKS_SCHEMA,
        "version": VERSION,
        "backend": result.backend,
        "latent_dim": int(latent_dim),
        "frame": "world = the odometry's frame (the first keyframe's odometry pose is the prior)",
        "landmarks": items,
    }


def write_outputs(
    run_dir: str | Path,
    result: SlamResult,
    frames: Sequence[FrameDetections],
    latent_dim: int,
    header: str,
    groundtruth: Trajectory | None = None,
    map_png: bool = True,
) -> dict[str, Path]:
    """Write the trajectories, the map and (optionally) its PNG; returns their paths (report.json comes last)."""
    run = Path(run_dir)
    paths = {"trajectory": run / TRAJECTORY, "odometry": run / ODOMETRY, "landmarks": run / LANDMARKS}
    write_tum(paths["trajectory"], result.trajectory, header=header)
    write_tum(paths["odometry"], result.odometry, header=f"{header}\nodometry used by the run, at the same keyframes")
    write_text_atomic(paths["landmarks"], json.dumps(landmarks_document(result, frames, latent_dim), indent=1) + "\n")
    if map_png:
        paths["map"] = run / MAP_PNG
        from loss_slam_cli.views.map_png import write_map_png

        write_map_png(run, paths["map"], groundtruth=groundtruth)
    return paths


def write_report(run_dir: str | Path, report: dict[str, Any]) -> Path:
    path = Path(run_dir) / REPORT
    write_text_atomic(path, json.dumps({"schema": REPORT_SCHEMA, "version": VERSION, **report}, indent=2) + "\n")
    return path
