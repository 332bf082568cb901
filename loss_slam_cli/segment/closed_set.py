"""The closed-set baseline: an external detector's masks or boxes -> the same detections as `segment`.

Input format (schema `loss-slam/external-detections`, version 1), JSON Lines, UTF-8:

    {"schema": "loss-slam/external-detections", "version": 1, "num_classes": 80, "class_names": [...]}
    {"frame_index": 12, "objects": [{"class_id": 3, "score": 0.91, "bbox": [x0, y0, x1, y1]}]}
    {"timestamp": 1305031102.175, "objects": [{"class_id": 0, "mask": "masks/000013_0.png"}]}
    {"frame_index": 14, "objects": [{"class_id": 7, "mask": {"size": [480, 640], "counts": "PQ`1..."}}]}

- The header line is optional (every key in it too); a line with "objects" is a frame. The same content
  as one JSON document is accepted too: {"num_classes": ..., "class_names": [...], "frames": [...]}.
- A frame names its dataset frame by "frame_index" (0-based, the dataset's synchronised frames) or by
  "timestamp" (s; matched to the nearest frame within `max_time_diff`).
- An object: "class_id" (int >= 0, required), "score" (default 1.0), and a "mask" and/or a "bbox"
  [x0, y0, x1, y1) in pixels of the dataset's colour image. The mask wins when both are given; a box
  alone stands for the whole box. A mask is either a PNG path (relative to this file; non-zero = object;
  any resolution with the image's field of view, resampled nearest) or COCO run-length encoding
  {"size": [H, W], "counts": [...] | "..."}: column-major runs starting with background, as a list of
  ints (uncompressed) or pycocotools' compressed string.
- The latent vector of a detection is the one-hot vector of its class, of size num_classes (the
  `num_classes` option, else the header's, else max class_id + 1).

Lifting to 3-D is the open-set path's own (segment/lift.py).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from loss_slam_cli.detections import Detection
from loss_slam_cli.errors import InputError
from loss_slam_cli.formats.external_detections import (
    ExternalDocument,
    ExternalFrameRecord,
    ExternalHeader,
    ExternalObjectRecord,
)
from loss_slam_cli.formats.validation import parse, parse_json
from loss_slam_cli.input_files import read_text
from loss_slam_cli.segment.lift import lift_mask



@dataclass
class ExternalObject:
    class_id: int
    score: float = 1.0
    bbox: tuple[int, int, int, int] | None = None
    mask_png: Path | None = None
    mask_rle: dict[str, Any] | None = None


@dataclass
class ExternalFrame:
    frame_index: int | None
    timestamp: float | None
    objects: list[ExternalObject] = field(default_factory=list)
    line: int = 0  # where it came from, for error messages


@dataclass
class ExternalDetections:
    path: Path
    num_classes: int
    class_names: list[str]
    frames: list[ExternalFrame]


# --------------------------------------------------------------------------------------------------
# reading


def _rle_counts_from_string(s: str) -> list[int]:
    """pycocotools' compressed RLE string -> run lengths (its rleFrString)."""
    counts: list[int] = []
    p = 0
    while p < len(s):
        x, k, more = 0, 0, True
        while more:
            if p >= len(s):
                raise ValueError("truncated RLE string")
            c = ord(s[p]) - 48
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            p += 1
            k += 1
            if not more and (c & 0x10):
                x |= -1 << (5 * k)
        if len(counts) > 2:
            x += counts[-2]
        counts.append(x)
    return counts


def decode_rle(rle: dict[str, Any]) -> np.ndarray:
    """COCO RLE {"size": [H, W], "counts": list | str} -> (H, W) bool mask."""
    h, w = (int(v) for v in rle["size"])
    counts = rle["counts"]
    counts = _rle_counts_from_string(counts) if isinstance(counts, str) else [int(c) for c in counts]
    if any(c < 0 for c in counts) or sum(counts) != h * w:
        raise ValueError(f"RLE runs sum to {sum(counts)}, not H*W = {h * w}")
    values = np.zeros(len(counts), bool)
    values[1::2] = True
    flat = np.repeat(values, counts)
    return flat.reshape((h, w), order="F")


def _object(o: ExternalObjectRecord, base: Path) -> ExternalObject:
    obj = ExternalObject(class_id=o.class_id, score=o.score)
    if o.bbox is not None:
        b = o.bbox
        obj.bbox = (int(np.floor(b[0])), int(np.floor(b[1])), int(np.ceil(b[2])), int(np.ceil(b[3])))
    if isinstance(o.mask, str):
        obj.mask_png = (base / o.mask) if not Path(o.mask).is_absolute() else Path(o.mask)
    elif o.mask is not None:
        obj.mask_rle = o.mask.model_dump()
    return obj


def _frame(d: Any, line: int, path: Path, where: str) -> ExternalFrame:
    """One frame record, checked against formats.ExternalFrameRecord."""
    if not isinstance(d, dict) or not isinstance(d.get("objects"), list):
        raise InputError(path, f"{where}: a frame needs an objects list")
    record = parse(ExternalFrameRecord, d, path, where)
    objects = [_object(o, path.parent) for o in record.objects]
    return ExternalFrame(record.frame_index, record.timestamp, objects, line)


def read_external_detections(path: str | Path, num_classes: int = 0) -> ExternalDetections:
    """Read and validate an external detections file (format: module docstring; models: formats/)."""
    path = Path(path)
    text = read_text(path, "detections file")
    header: dict[str, Any] = {}
    frames: list[ExternalFrame] = []
    try:
        doc = json.loads(text)
    except json.JSONDecodeError:
        doc = None
    if isinstance(doc, dict) and isinstance(doc.get("frames"), list):
        header = doc
        frames = [_frame(f, 0, path, f"frames[{i}]") for i, f in enumerate(doc["frames"])]
        head = parse(ExternalDocument, {**doc, "frames": []}, path)
    else:
        for line, raw in enumerate(text.splitlines(), start=1):
            if not raw.strip():
                continue
            d = parse_json(raw, path, f"line {line}")
            if not frames and not header and isinstance(d, dict) and "objects" not in d:
                header = d
            else:
                frames.append(_frame(d, line, path, f"line {line}"))
        head = parse(ExternalHeader, header, path, "header")
    names = list(head.class_names)
    max_id = max((o.class_id for f in frames for o in f.objects), default=-1)
    n = int(num_classes) or head.num_classes or len(names) or max_id + 1
    if n < 1:
        raise InputError(path, "no objects and no num_classes: cannot size the one-hot latent")
    if max_id >= n:
        raise InputError(path, f"class_id {max_id} does not fit num_classes = {n}")
    return ExternalDetections(path, n, names, frames)


def match_frames(ext: ExternalDetections, timestamps: np.ndarray, max_time_diff: float) -> dict[int, ExternalFrame]:
    """Dataset frame index -> its external frame. Raises InputError for a record that names no frame."""
    timestamps = np.asarray(timestamps, dtype=np.float64)
    order = np.argsort(timestamps)
    out: dict[int, ExternalFrame] = {}
    for f in ext.frames:
        where = f"line {f.line}" if f.line else f"frame record {ext.frames.index(f)}"
        if f.frame_index is not None:
            index = f.frame_index
            if index >= len(timestamps):
                raise InputError(ext.path, f"{where}: frame_index {index}, the dataset has {len(timestamps)} frames")
        else:
            pos = int(np.searchsorted(timestamps[order], f.timestamp))
            near = [order[p] for p in (pos - 1, pos) if 0 <= p < len(order)]
            best = min(near, key=lambda i: abs(timestamps[i] - f.timestamp)) if near else None
            if best is None or abs(timestamps[best] - f.timestamp) > max_time_diff:
                raise InputError(ext.path, f"{where}: timestamp {f.timestamp:.6f} matches no frame within {max_time_diff} s")
            index = int(best)
        if index in out:
            raise InputError(ext.path, f"{where}: a second record for frame {index}")
        out[index] = f
    return out


# --------------------------------------------------------------------------------------------------
# per frame


def object_mask(obj: ExternalObject, image_shape: tuple[int, int], source: Path) -> np.ndarray:
    """The object's bool mask: its PNG or RLE mask (own resolution), else its box at image resolution."""
    if obj.mask_png is not None:
        import cv2

        img = cv2.imread(str(obj.mask_png), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise InputError(obj.mask_png, f"cannot read mask image (named in {source})")
        return (img.max(axis=2) if img.ndim == 3 else img) > 0
    if obj.mask_rle is not None:
        try:
            return decode_rle(obj.mask_rle)
        except (ValueError, TypeError, KeyError) as exc:
            raise InputError(source, f"bad RLE mask ({exc})") from None
    h, w = image_shape
    x0, y0, x1, y1 = obj.bbox  # type: ignore[misc]
    mask = np.zeros((h, w), bool)
    mask[max(y0, 0) : min(y1, h), max(x0, 0) : min(x1, w)] = True
    return mask


def one_hot(class_id: int, num_classes: int) -> np.ndarray:
    v = np.zeros(num_classes, np.float64)
    v[class_id] = 1.0
    return v


def closed_set_frame(
    frame: ExternalFrame | None,
    image_shape: tuple[int, int],
    depth: np.ndarray,
    K: np.ndarray,
    ext: ExternalDetections,
    erosion_kernel: int,
    min_score: float,
) -> tuple[list[Detection], list[np.ndarray], int]:
    """(detections, their masks, dropped for lack of depth) of one frame's external objects.

    Objects under min_score and empty masks are skipped (not counted)."""
    detections: list[Detection] = []
    masks: list[np.ndarray] = []
    dropped = 0
    for obj in [] if frame is None else frame.objects:
        if obj.score < min_score:
            continue
        mask = object_mask(obj, image_shape, ext.path)
        if not mask.any():
            continue
        lifted = lift_mask(mask, depth, K, image_shape, erosion_kernel)
        if lifted is None:
            dropped += 1
            continue
        detections.append(lifted.detection(one_hot(obj.class_id, ext.num_classes), class_id=obj.class_id, score=obj.score))
        masks.append(mask)
    return detections, masks, dropped
