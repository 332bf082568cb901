"""What `slam` leaves in RUN/: trajectories, the landmark map, the run report and a picture of the map.

    trajectory.tum   estimated T_world_cam at the kept keyframes (TUM, evo-readable)
    odometry.tum     the odometry the run used, at the same keyframes (compare the two with evo)
    landmarks.json   schema `loss-slam/landmarks` version 1 (below)
    associations.jsonl  schema `loss-slam/associations` v1: each detection's landmark, gates, mixture weights
                     (associations_file.py)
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
from typing import Any

from loss_slam_cli import formats
from loss_slam_cli.atomic import write_bytes_atomic
from loss_slam_cli.detections import DetectionsFile
from loss_slam_cli.pipeline.associations_file import associations_text
from loss_slam_cli.pipeline.layout import RunLayout
from loss_slam_cli.slam.backend import SlamResult
from loss_slam_cli.trajectory import Trajectory, format_tum

LANDMARKS_SCHEMA = "loss-slam/landmarks"

VERSION = 1


def _r(x: float, nd: int = 6) -> float:
    return round(float(x), nd)


def landmarks_document(result: SlamResult, latent_dim: int) -> dict[str, Any]:
    def seen(k: int) -> dict[str, Any]:
        return {"keyframe": k, "frame_index": result.keyframe_frame_indices[k], "timestamp": float(result.trajectory.timestamps[k])}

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
            "frames": [result.keyframe_frame_indices[k] for k in lm.frames],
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
    layout: RunLayout,
    result: SlamResult,
    latent_dim: int,
    header: str,
    report: dict[str, Any],
    groundtruth: Trajectory | None = None,
    map_png: bool = True,
    detections: tuple[DetectionsFile, Path] | None = None,
) -> dict[str, Path]:
    """Every output of a slam run as one transaction: each document is rendered in memory first (a failure there
    writes nothing), the previous report.json goes, the files are written atomically and report.json, which says
    `complete: true`, comes last: a run folder whose report.json is missing or older than its outputs is not
    a finished run. map.png is drawn after it, as a view of the finished run. `detections` (the file the run read,
    and its path) gives associations.jsonl; without it an earlier run's goes."""
    documents: dict[str, tuple[Path, bytes]] = {
        "trajectory": (layout.trajectory, format_tum(result.trajectory, header=header).encode()),
        "odometry": (layout.odometry, format_tum(result.odometry, header=f"{header}\nodometry used by the run, at the same keyframes").encode()),
        "landmarks": (layout.landmarks, (json.dumps(formats.landmarks_document(landmarks_document(result, latent_dim)), indent=1) + "\n").encode()),
    }
    if detections is not None:
        documents["associations"] = (layout.associations, associations_text(result, *detections).encode())
    report_bytes = (json.dumps(formats.report_document(report, complete=True), indent=2) + "\n").encode()
    layout.report.unlink(missing_ok=True)
    layout.map_png.unlink(missing_ok=True)  # an earlier run's
    layout.associations.unlink(missing_ok=True)
    for path, data in documents.values():
        write_bytes_atomic(path, data)
    write_bytes_atomic(layout.report, report_bytes)
    paths = {name: path for name, (path, _) in documents.items()} | {"report": layout.report}
    if map_png:  # a view of the finished run (views/ reads the files above, and the dataset report.json names)
        from loss_slam_cli.views.map_png import write_map_png

        paths["map"] = write_map_png(layout.root, layout.map_png, groundtruth=groundtruth)
    return paths
