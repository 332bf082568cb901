"""PNG overlays a person can look at, like the paper's figures.

Open-set: three panels at load size, side by side: the k-means clusters coloured over the image; the
salient clusters (the rest darkened); the kept instances with their id, cluster and range, and bbox
(instances dropped for lack of depth in grey). Closed-set: one panel with the external masks, class and score.
"""

from __future__ import annotations

import colorsys
from pathlib import Path

import numpy as np

from loss_slam_cli.atomic import write_bytes_atomic
from loss_slam_cli.detections import Detection
from loss_slam_cli.segment.open_set import OpenSetDebug
from loss_slam_cli.segment.resample import resize_nearest

_TITLE_HEIGHT = 22


def palette(n: int) -> np.ndarray:
    """n distinct RGB uint8 colours (golden-ratio hues), the same for the same n."""
    hues = (np.arange(n) * 0.618033988749895) % 1.0
    return np.array([[int(255 * c) for c in colorsys.hsv_to_rgb(h, 0.85, 0.95)] for h in hues], np.uint8).reshape(-1, 3)


def _blend(image: np.ndarray, colours: np.ndarray, where: np.ndarray, alpha: float) -> np.ndarray:
    out = image.astype(np.float32)
    out[where] = (1 - alpha) * out[where] + alpha * colours[where].astype(np.float32)
    return np.clip(out, 0, 255).astype(np.uint8)


def _titled(panel: np.ndarray, title: str) -> np.ndarray:
    import cv2

    bar = np.full((_TITLE_HEIGHT, panel.shape[1], 3), 30, np.uint8)
    fits = lambda t: cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)[0][0] <= panel.shape[1] - 12  # noqa: E731
    if not fits(title):
        while len(title) > 1 and not fits(title + " ..."):
            title = title[:-1]
        title = title.rstrip(", ") + " ..."
    cv2.putText(bar, title, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return np.vstack([bar, panel])


def _label(img: np.ndarray, text: str, x: int, y: int, colour: tuple[int, int, int]) -> None:
    import cv2

    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
    y = max(y, th + 4)
    x = max(min(x, img.shape[1] - tw - 4), 0)
    cv2.rectangle(img, (x, y - th - 4), (x + tw + 4, y), colour, -1)
    cv2.putText(img, text, (x + 2, y - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)


def _draw_instance(img: np.ndarray, mask: np.ndarray, bbox, colour, text: str) -> None:
    import cv2

    c = tuple(int(v) for v in colour)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(img, contours, -1, c, 2)
    x0, y0, x1, y1 = bbox
    cv2.rectangle(img, (int(x0), int(y0)), (int(x1) - 1, int(y1) - 1), c, 1)
    _label(img, text, int(x0), int(y0), c)


def open_set_overlay(debug: OpenSetDebug, detections: list[Detection]) -> np.ndarray:
    """The three-panel RGB overlay of one frame's open-set segmentation."""
    image = debug.image
    colours = palette(max(debug.clustering.k, 1))
    cluster_rgb = colours[debug.label_image]
    everywhere = np.ones(debug.label_image.shape, bool)
    clusters = _blend(image, cluster_rgb, everywhere, 0.55)

    salient_mask = np.isin(debug.label_image, debug.salient)
    salient = (image.astype(np.float32) * 0.3).astype(np.uint8)
    salient[salient_mask] = _blend(image, cluster_rgb, salient_mask, 0.35)[salient_mask]

    inst = image.copy()
    inst_colours = palette(max(len(debug.instances), 1))
    det_iter = iter(detections)
    n_det = 0
    for i, (instance, has_depth) in enumerate(zip(debug.instances, debug.lifted)):
        colour = inst_colours[i] if has_depth else np.array([128, 128, 128], np.uint8)
        inst = _blend(inst, np.broadcast_to(colour, inst.shape), instance.mask, 0.45)
        if has_depth:
            det = next(det_iter)
            text = f"#{n_det} c{instance.cluster} {det.range:.2f}m"
            n_det += 1
        else:
            text = f"c{instance.cluster} no depth"
        _draw_instance(inst, instance.mask, instance.bbox, colour, text)

    sal_text = ", ".join(f"{c}:{debug.mean_saliency[c]:.2f}" for c in debug.salient) or "none"
    return np.hstack(
        [
            _titled(clusters, f"k = {debug.clustering.k} clusters"),
            _titled(salient, f"salient (mean > {debug.saliency_threshold:g}): {sal_text}"),
            _titled(inst, f"{n_det} objects, {debug.dropped_no_depth} without depth"),
        ]
    )


def closed_set_overlay(
    rgb: np.ndarray, masks: list[np.ndarray], detections: list[Detection], class_names: list[str]
) -> np.ndarray:
    """One panel: the external detector's objects that became detections."""
    img = rgb.copy()
    colours = palette(max(len(masks), 1))
    for i, (mask, det) in enumerate(zip(masks, detections)):
        at_image = resize_nearest(mask, rgb.shape[:2])
        img = _blend(img, np.broadcast_to(colours[i], img.shape), at_image, 0.45)
        cid = int(det.class_id) if det.class_id is not None else -1
        name = class_names[cid] if 0 <= cid < len(class_names) else f"class {cid}"
        score = "" if det.score is None else f" {det.score:.2f}"
        _draw_instance(img, at_image, det.bbox, colours[i], f"#{i} {name}{score} {det.range:.2f}m")
    return _titled(img, f"closed-set: {len(detections)} objects")


def write_png(path: str | Path, image: np.ndarray) -> None:
    """Write an RGB uint8 (converted to BGR for OpenCV) or a single-channel uint8/uint16 PNG atomically."""
    import cv2

    data = image if image.ndim == 2 else np.ascontiguousarray(image[..., ::-1])
    ok, buf = cv2.imencode(".png", data)
    if not ok:
        raise OSError(f"cannot encode {path} as PNG")
    write_bytes_atomic(path, buf.tobytes())
