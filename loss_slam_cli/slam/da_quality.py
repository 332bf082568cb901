"""Data-association quality against ground-truth object ids (sim and oracle detections).

From the contingency table n[l, o] = number of detections of object o assigned to landmark l:
- precision (purity): sum_l max_o n[l, o] / N: a detection is correct when its landmark's majority object
  is its own object; merging two objects into one landmark lowers it;
- recall (inverse purity): sum_o max_l n[l, o] / N: a detection is complete when it sits on the landmark
  that holds most of its object; splitting an object into duplicates lowers it;
- pairwise precision / recall: over pairs of detections, same landmark and same object counted against
  same landmark (precision) and same object (recall), the clustering view of the same two failures;
- duplicate_landmarks_per_object: mean over seen objects of (landmarks holding its detections - 1);
- merged_objects_per_landmark: mean over landmarks of (objects among its detections - 1).
Perfect association: 1, 1, 1, 1, 0, 0. Detections without a gt_object_id are not counted.
"""

from __future__ import annotations

from typing import Any, Iterable

import numpy as np


def _pairs(n: np.ndarray) -> float:
    return float((n * (n - 1) / 2).sum())


def association_quality(assignments: Iterable[tuple[int, int | None]]) -> dict[str, Any] | None:
    """(landmark id, gt object id or None) per detection -> the metrics above, or None without ground truth."""
    pairs = [(int(l), int(o)) for l, o in assignments if o is not None]
    if not pairs:
        return None
    landmarks = sorted({l for l, _ in pairs})
    objects = sorted({o for _, o in pairs})
    li = {l: k for k, l in enumerate(landmarks)}
    oi = {o: k for k, o in enumerate(objects)}
    table = np.zeros((len(landmarks), len(objects)), dtype=np.int64)
    for l, o in pairs:
        table[li[l], oi[o]] += 1
    total = int(table.sum())
    same_both = _pairs(table)
    same_landmark = _pairs(table.sum(axis=1))
    same_object = _pairs(table.sum(axis=0))
    return {
        "detections": total,
        "objects": len(objects),
        "landmarks": len(landmarks),
        "precision": float(table.max(axis=1).sum() / total),
        "recall": float(table.max(axis=0).sum() / total),
        "pairwise_precision": same_both / same_landmark if same_landmark else 1.0,
        "pairwise_recall": same_both / same_object if same_object else 1.0,
        "duplicate_landmarks_per_object": float(((table > 0).sum(axis=0) - 1).mean()),
        "merged_objects_per_landmark": float(((table > 0).sum(axis=1) - 1).mean()),
        "landmarks_with_merged_objects": int(((table > 0).sum(axis=1) > 1).sum()),
        "objects_with_duplicates": int(((table > 0).sum(axis=0) > 1).sum()),
    }
