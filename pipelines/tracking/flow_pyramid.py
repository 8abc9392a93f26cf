"""The image pyramids the flow runs on (:mod:`pipelines.tracking.lk_kernels`), made as OpenCV's
``calcOpticalFlowPyrLK`` makes them: each level ``cv2.pyrDown`` of the one before (reflected at its
edges), as many levels as asked while a level stays larger than the window.  (The previous
pyramid's derivatives are made by the kernel, over the part its windows read.)
"""

from __future__ import annotations

import cv2
import numpy as np


def levels(image: np.ndarray, win_px: int, max_level: int) -> list[np.ndarray]:
    """``image`` (H, W) uint8 and its ``cv2.pyrDown`` halvings, finest first: a level is made while
    its size ((W + 1) // 2, (H + 1) // 2) stays larger than ``win_px`` both ways, at most
    ``max_level`` of them (OpenCV's ``buildOpticalFlowPyramid`` rule).  ``image`` is not copied."""
    out = [image]
    h, w = image.shape
    for _ in range(max_level):
        w, h = (w + 1) // 2, (h + 1) // 2
        if w <= win_px or h <= win_px:
            break
        out.append(cv2.pyrDown(out[-1], dstsize=(w, h)))
    return out
