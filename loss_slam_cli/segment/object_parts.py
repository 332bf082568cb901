"""One object, one detection: the detections of a frame that are parts of one object become one detection.

k-means gives an object one cluster per colour of its texture, and GrabCut can leave a cluster's mask in
pieces, so one object often yields several detections in a frame. Each became a landmark of its own, a
duplicate the back end cannot merge: the two are seen side by side in every frame, as two objects are
(measured on sim worlds 4201-4202: 11 of 12 duplicate landmarks were such parts). Two detections of a
frame are parts of one object when
1. their boxes touch or overlap: the gap between them is at most `contact_px` (pixels of a 640 x 480
   image, scaled with the image's size), so two objects with background between them stay two;
2. their depths (point z, the masks' median depth) differ by at most `max_depth_gap`: an object in
   front of another, or of the wall, is a step in depth;
3. their points lie within `max_extent` of each other, the size of one object, so a floor or a wall
   region that touches an object where it stands does not become part of it.
Parts are grouped transitively (union-find over the pairs, each pair tested on its own two parts).
A group becomes one detection: its point is the area-weighted mean of the parts' points (bearing and
range follow from it), its pixel the area-weighted mean pixel, its box the union, its area the sum (the
masks of one frame's instances overlap little: duplicates were dropped before), its latent, cluster,
saliency and depth spread those of its largest part, its ground-truth object the one of most area.
It works on a frame's detections alone (no masks), so the per-frame segmentation cache stays valid.
The `authors` preset (their code exactly) does not join parts.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from loss_slam_cli.detections import Detection, FrameDetections
from loss_slam_cli.segment.size_rules import length_scale

_PAPER_IMAGE = (480, 640)  # the frame size the paper's rules are pixels of


@dataclass(frozen=True)
class PartRules:
    contact_px: float = 4.0  # px at 640 x 480
    max_depth_gap: float = 0.1  # m
    max_extent: float = 0.5  # m


def part_rules(preset: str) -> PartRules | None:
    """The rules a segment preset joins parts with (None: it does not)."""
    return None if preset == "authors" else PartRules()


def _box_gap(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> int:
    """Pixels between two [x0, y0, x1, y1) boxes (<= 0: they overlap or touch)."""
    return max(max(a[0], b[0]) - min(a[2], b[2]), max(a[1], b[1]) - min(a[3], b[3]))


def is_one_object(a: Detection, b: Detection, rules: PartRules, contact_px: float) -> bool:
    return (
        _box_gap(a.bbox, b.bbox) <= contact_px
        and abs(float(a.point[2]) - float(b.point[2])) <= rules.max_depth_gap
        and float(np.linalg.norm(np.asarray(a.point) - np.asarray(b.point))) <= rules.max_extent
    )


def _find(parent: list[int], i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def join_parts(frame: FrameDetections, rules: PartRules) -> tuple[FrameDetections, int]:
    """The frame with the parts of one object joined (groups in the order of their first detection) and
    how many detections were folded into another."""
    dets = frame.objects
    if len(dets) < 2:
        return frame, 0
    w, h = frame.image_size
    contact = rules.contact_px * length_scale((h, w), _PAPER_IMAGE) if w > 0 and h > 0 else rules.contact_px
    parent = list(range(len(dets)))
    for i in range(len(dets)):
        for j in range(i + 1, len(dets)):
            if _find(parent, i) != _find(parent, j) and is_one_object(dets[i], dets[j], rules, contact):
                parent[_find(parent, j)] = _find(parent, i)
    groups: dict[int, list[int]] = {}
    for i in range(len(dets)):
        groups.setdefault(_find(parent, i), []).append(i)
    joined = [_join([dets[i] for i in members]) for members in sorted(groups.values())]
    out = replace(frame, objects=joined)
    return out, len(dets) - len(joined)


def _join(parts: list[Detection]) -> Detection:
    if len(parts) == 1:
        return parts[0]
    area = np.array([p.area for p in parts], dtype=np.float64)
    weight = area / area.sum()
    point = weight @ np.array([p.point for p in parts], dtype=np.float64)
    rng = float(np.linalg.norm(point))
    pixel = weight @ np.array([p.pixel for p in parts], dtype=np.float64)
    largest = max(parts, key=lambda p: p.area)  # ties: the first
    object_area: dict[int, int] = {}
    for p in parts:
        if p.gt_object_id is not None:
            object_area[p.gt_object_id] = object_area.get(p.gt_object_id, 0) + p.area
    return Detection(
        latent=largest.latent,
        pixel=(float(pixel[0]), float(pixel[1])),
        bbox=(min(p.bbox[0] for p in parts), min(p.bbox[1] for p in parts),
              max(p.bbox[2] for p in parts), max(p.bbox[3] for p in parts)),
        area=int(area.sum()),
        bearing=point / rng,
        range=rng,
        point=point,
        depth_spread=largest.depth_spread,
        cluster=largest.cluster,
        saliency=largest.saliency,
        gt_object_id=min(object_area, key=lambda g: (-object_area[g], g)) if object_area else None,
    )
