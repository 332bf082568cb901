"""Pixel sizes that follow the image: the paper's values hold at its load size, and scale elsewhere.

The paper's `min_area` (1000 px), erosion kernel (7 px) and GrabCut region margin (24 px) are pixels of
its 350 x 467 load size (a 640 x 480 frame with its smaller side resized to 350). At another load size
(`--load-size 240`, a 4:3 frame at a size other than 350, another aspect ratio) an object covers another
number of load-size pixels, so the same values would keep other objects. Here they scale with the load
size's pixel count: areas by A / A_paper, lengths by sqrt(A / A_paper), so an object kept at 640 x 480 /
350 is kept at any size that shows it over the same share of the image. At 350 x 467 nothing changes.
"""

from __future__ import annotations

from dataclasses import dataclass

PAPER_LOAD_SHAPE = (350, 467)


@dataclass(frozen=True)
class SizeRules:
    """Sizes in pixels at this frame's load size."""

    min_area: int
    erosion_kernel: int
    roi_margin: int
    grabcut_max_pixels: int
    min_candidate_area: int


def length_scale(shape: tuple[int, int], reference: tuple[int, int] = PAPER_LOAD_SHAPE) -> float:
    """sqrt(pixels of `shape` / pixels of `reference`): 1 at the paper's 350 x 467 load size by default."""
    return float((shape[0] * shape[1] / (reference[0] * reference[1])) ** 0.5)


def size_rules(load_shape: tuple[int, int], min_area: int, erosion_kernel: int, roi_margin: int,
               grabcut_max_pixels: int) -> SizeRules:
    """The paper-size values (min_area px, kernel px, margin px, GrabCut working pixels) at `load_shape`.

    A cluster component smaller than a quarter of min_area is not worth a GrabCut (measured: GrabCut grows
    a candidate by well under 4x; bench/segment.py)."""
    s = length_scale(load_shape)
    area = int(round(min_area * s * s))
    return SizeRules(
        min_area=area,
        erosion_kernel=max(int(round(erosion_kernel * s)), 1),
        roi_margin=0 if roi_margin <= 0 else max(int(round(roi_margin * s)), 1),
        grabcut_max_pixels=grabcut_max_pixels,
        min_candidate_area=area // 4,
    )
