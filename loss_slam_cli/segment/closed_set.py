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
from loss_slam_cli.input_files import read_text
from loss_slam_cli.segment.lift import lift_mask

SCHEMA = "loss-slam/external-detections"
VERSION = 1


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


def _parse_object(d: Any, where: str, base: Path) -> ExternalObject:
    if not isinstance(d, dict) or "class_id" not in d:
        raise ValueError(f"{where}: an object needs a class_id")
    class_id = d["class_id"]
    if isinstance(class_id, bool) or not isinstance(class_id, int) or class_id < 0:
        raise ValueError(f"{where}: class_id must be an integer >= 0, not {class_id!r}")
    obj = ExternalObject(class_id=class_id, score=float(d.get("score", 1.0)))
    if d.get("bbox") is not None:
        b = [float(v) for v in d["bbox"]]
        if len(b) != 4 or not (b[2] > b[0] and b[3] > b[1]):
            raise ValueError(f"{where}: bbox must be [x0, y0, x1, y1] with x1 > x0 and y1 > y0")
        obj.bbox = (int(np.floor(b[0])), int(np.floor(b[1])), int(np.ceil(b[2])), int(np.ceil(b[3])))
    mask = d.get("mask")
    if isinstance(mask, str):
        obj.mask_png = (base / mask) if not Path(mask).is_absolute() else Path(mask)
    elif isinstance(mask, dict):
        if "size" not in mask or "counts" not in mask:
            raise ValueError(f"{where}: an RLE mask needs size and counts")
        obj.mask_rle = mask
    elif mask is not None:
        raise ValueError(f"{where}: mask must be a PNG path or an RLE object")
    if obj.bbox is None and mask is None:
        raise ValueError(f"{where}: an object needs a mask or a bbox")
    return obj


def _parse_frame(d: Any, line: int, base: Path) -> ExternalFrame:
    where = f"line {line}" if line else "frames"
    if not isinstance(d, dict) or not isinstance(d.get("objects"), list):
        raise ValueError(f"{where}: a frame needs an objects list")
    index, stamp = d.get("frame_index"), d.get("timestamp")
    if index is None and stamp is None:
        raise ValueError(f"{where}: a frame needs frame_index or timestamp")
    if index is not None and (isinstance(index, bool) or not isinstance(index, int) or index < 0):
        raise ValueError(f"{where}: frame_index must be an integer >= 0")
    objects = [_parse_object(o, f"{where}, object {i}", base) for i, o in enumerate(d["objects"])]
    return ExternalFrame(index, None if stamp is None else float(stamp), objects, line)


def read_external_detections(path: str | Path, num_classes: int = 0) -> ExternalDetections:
    """Read and validate an external detections file (format: module docstring)."""
    path = Path(path)
    text = read_text(path, "detections file")
    base = path.parent
    header: dict[str, Any] = {}
    frames: list[ExternalFrame] = []
    try:
        try:
            doc = json.loads(text)
        except json.JSONDecodeError:
            doc = None
        if isinstance(doc, dict) and isinstance(doc.get("frames"), list):
            header = doc
            frames = [_parse_frame(f, 0, base) for f in doc["frames"]]
        else:
            for line, raw in enumerate(text.splitlines(), start=1):
                if not raw.strip():
                    continue
                try:
                    d = json.loads(raw)
                except json.JSONDecodeError as exc:
                    raise ValueError(f"line {line}: not JSON ({exc.msg})") from None
                if not frames and not header and isinstance(d, dict) and "objects" not in d:
                    header = d
                else:
                    frames.append(_parse_frame(d, line, base))
    except (ValueError, TypeError) as exc:
        raise InputError(path, str(exc)) from None
    if header.get("schema", SCHEMA) != SCHEMA or header.get("version", VERSION) != VERSION:
        raise InputError(path, f"header is not {SCHEMA} version {VERSION}")
    names = [str(n) for n in header.get("class_names", [])]
    max_id = max((o.class_id for f in frames for o in f.objects), default=-1)
    n = int(num_classes) or int(header.get("num_classes", 0)) or len(names) or max_id + 1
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
