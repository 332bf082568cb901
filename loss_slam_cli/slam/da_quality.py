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
`map_completeness` looks at the map instead: which objects got a landmark, duplicates, spurious landmarks.
"""

from __future__ import annotations

from collections import Counter
from typing import Any, Iterable, Sequence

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


def _majority(labels: Counter) -> int | None:
    """The most frequent label; ties go to the smallest object id, an object before None."""
    return min(labels, key=lambda g: (-labels[g], g is None, g or 0))


def map_completeness(
    assignments: Iterable[tuple[int, int | None]], status: Sequence[str], merges: Sequence[dict[str, Any]] = ()
) -> dict[str, Any] | None:
    """How well the map covers the ground-truth objects, or None when no detection has a gt_object_id.

    assignments: (landmark id, gt object id or None) per detection; status: per landmark id (confirmed ones are
    the map). A map landmark stands for its majority label; None (detections of no object: background, clutter)
    makes it spurious. Objects are those some detection came from.
    - objects_mapped: objects that are the majority of a map landmark (fraction: of the objects detected);
    - landmarks_per_object: map landmarks per mapped object; duplicate_landmarks_per_object = that - 1;
    - objects_absorbed: detected objects not mapped whose detections sit mostly on another object's landmark;
    - discarded / merged: landmarks the lifecycle removed, by what they stood for; merges by the back end are
      correct when both sides stood for the same object.
    """
    pairs = [(int(l), None if o is None else int(o)) for l, o in assignments]
    if not any(o is not None for _, o in pairs):
        return None
    labels: dict[int, Counter] = {}
    for l, o in pairs:
        labels.setdefault(l, Counter())[o] += 1
    stands_for = {l: _majority(c) for l, c in labels.items()}
    on_map = sorted(l for l in labels if status[l] == "confirmed")
    objects = sorted({o for _, o in pairs if o is not None})
    per_object = Counter(stands_for[l] for l in on_map if stands_for[l] is not None)
    mapped = sorted(per_object)
    spurious = sum(1 for l in on_map if stands_for[l] is None)
    home: dict[int, Counter] = {}
    for l, o in pairs:
        if o is not None and status[l] == "confirmed":
            home.setdefault(o, Counter())[l] += 1
    absorbed = [o for o in objects if o not in per_object and o in home and stands_for[_majority(home[o])] not in (None, o)]
    discarded = [stands_for.get(l) for l, s in enumerate(status) if s == "discarded"]
    landmarks_per_object = float(np.mean([per_object[o] for o in mapped])) if mapped else 0.0
    return {
        "objects_detected": len(objects),
        "objects_mapped": len(mapped),
        "objects_mapped_fraction": len(mapped) / len(objects),
        "map_landmarks": len(on_map),
        "landmarks_per_object": landmarks_per_object,
        "duplicate_landmarks_per_object": landmarks_per_object - 1.0 if mapped else 0.0,
        "spurious_landmarks": spurious,
        "spurious_fraction": spurious / len(on_map) if on_map else 0.0,
        "objects_absorbed": len(absorbed),
        "discarded_landmarks": {"of_objects": sum(g is not None for g in discarded), "of_nothing": sum(g is None for g in discarded)},
        "merges": {
            "total": len(merges),
            "correct": sum(1 for m in merges if m.get("gt_object_kept") is not None and m.get("gt_object_kept") == m.get("gt_object_merged")),
            "wrong": sum(1 for m in merges if m.get("gt_object_kept") != m.get("gt_object_merged")),
        },
    }
