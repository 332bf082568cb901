"""RUN/associations.jsonl: the back end's decision for every detection of the detections file the run read.
Every line has every key (null where it does not apply), so a script can read the file as one table.

Schema `loss-slam/associations` v1 (formats/associations.py). One line per object of detections.jsonl, in its
order: the keyframes' detections as the back end's AssociationLog recorded them (indices mapped back to the
file's, landmark ids final), and the detections the back end never got as `rejected` (`max_depth`: farther
than --max-depth; `no_odometry`: their frame had no odometry, so it was no keyframe).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from loss_slam_cli.detections import DetectionsFile, FrameDetections
from loss_slam_cli.formats.associations import (
    COORDINATE_FRAMES, SCHEMA, UNITS, VERSION, AssociationsHeader, DetectionAssociation,
)
from loss_slam_cli.formats.validation import parse
from loss_slam_cli.slam.association_log import AssociationRecord
from loss_slam_cli.slam.backend import SlamResult
from loss_slam_cli.slam.landmark_map import CONFIRMED

WHERE = "associations.jsonl (as written)"


def _g(x: float | None) -> float | None:
    return None if x is None else float(f"{x:.6g}")


def _decided(r: AssociationRecord, file_index: int) -> dict[str, Any]:
    return {
        "frame_index": r.frame_index, "timestamp": r.timestamp, "detection": file_index, "keyframe": r.keyframe,
        "decision": r.decision, "rejected_by": None, "landmark": r.landmark, "landmark_status": r.status, "on_map": r.status == CONFIRMED,
        "decided_landmark": r.decided_landmark, "factor": r.factor, "gt_object_id": r.gt_object_id,
        "candidates": [
            {"landmark": c.landmark, "decided_landmark": c.decided_landmark, "landmark_status": c.status, "outcome": c.outcome,
             "cosine": _g(c.cosine), "d2": _g(c.d2), "gate_weight": _g(c.gate_weight)}
            for c in r.candidates
        ],
        "components": [{"landmark": c.landmark, "landmark_status": c.status, "prior_weight": _g(c.prior_weight), "weight": _g(c.weight)}
                       for c in r.components],
        "winner": r.winner,
    }


def _rejected(frame: FrameDetections, file_index: int, keyframe: int | None, why: str, gt: int | None) -> dict[str, Any]:
    return {"frame_index": frame.frame_index, "timestamp": frame.timestamp, "detection": file_index, "keyframe": keyframe,
            "decision": "rejected", "rejected_by": why, "landmark": None, "landmark_status": None, "on_map": False,
            "decided_landmark": None, "factor": None, "gt_object_id": gt, "candidates": [], "components": [], "winner": None}


def _frame_lines(frame: FrameDetections, keyframe: int | None, records: list[AssociationRecord]) -> list[dict[str, Any]]:
    indices = frame.file_indices()
    if keyframe is None:
        lines = [_rejected(frame, i, None, "no_odometry", d.gt_object_id) for i, d in zip(indices, frame.objects)]
    else:
        lines = [_decided(r, indices[r.detection]) for r in records]
    lines += [_rejected(frame, i, keyframe, "max_depth", None) for i in frame.dropped_beyond_range]
    return sorted(lines, key=lambda line: line["detection"])


def associations_text(result: SlamResult, detections: DetectionsFile, detections_path: Path | str) -> str:
    """The file's text; every line is checked against its model first (a wrong line raises, nothing is written)."""
    keyframe_of = {f: k for k, f in enumerate(result.keyframe_frame_indices)}
    by_frame: dict[int, list[AssociationRecord]] = {}
    for r in result.associations:
        by_frame.setdefault(r.frame_index, []).append(r)
    header = {"schema": SCHEMA, "version": VERSION, "backend": result.backend, "detections": str(detections_path),
              "units": dict(UNITS), "coordinate_frames": dict(COORDINATE_FRAMES)}
    parse(AssociationsHeader, header, WHERE, "line 1")
    out = [json.dumps(header, sort_keys=True)]
    for frame in detections.frames:
        for line in _frame_lines(frame, keyframe_of.get(frame.frame_index), by_frame.get(frame.frame_index, [])):
            parse(DetectionAssociation, line, WHERE, f"line {len(out) + 1}")
            out.append(json.dumps(line, separators=(",", ":")))
    return "\n".join(out) + "\n"
