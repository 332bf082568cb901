"""Undistorting images whose CameraInfo carries a distortion (plumb_bob, rational_polynomial, equidistant).

The maps are computed once per sequence and keep K: the undistorted image is what a pinhole camera
with the same K would see. Colour is resampled bilinearly, depth by nearest neighbour (a blend of a
foreground and a background depth is a point on neither).
"""

from __future__ import annotations

import numpy as np


class Undistorter:
    def __init__(self, model: str, coeffs: np.ndarray, K: np.ndarray, width: int, height: int):
        import cv2

        self.model = model
        if model == "equidistant":
            self.maps = cv2.fisheye.initUndistortRectifyMap(K, coeffs[:4], np.eye(3), K, (width, height), cv2.CV_32FC1)
        else:
            self.maps = cv2.initUndistortRectifyMap(K, coeffs, np.eye(3), K, (width, height), cv2.CV_32FC1)
        self.size = (width, height)

    def rgb(self, image: np.ndarray) -> np.ndarray:
        import cv2

        return cv2.remap(image, *self.maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def depth(self, depth: np.ndarray) -> np.ndarray:
        import cv2

        return cv2.remap(depth, *self.maps, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))
