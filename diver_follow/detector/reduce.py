"""The frame's reductions: the working image, and the hold's image by 2x2 box halvings.

The working image is the source resized with ``cv2.INTER_AREA`` to the working size. The
hold tracks on the first level at most ``HOLD_MAX_WIDTH`` wide of a pyramid of halvings of
the source, each the mean of 2x2 pixels (``INTER_AREA`` at an exact scale of 2, which
OpenCV runs on a vectorised path; an odd last row or column is left out). At 768x576 in,
the hold's 384x288 image costs about a fortieth of an ``INTER_AREA`` resize to 320 px
(docs/detector.md, "hold").
"""

from __future__ import annotations

import cv2
import numpy as np

#: the hold tracks on the first pyramid level at most this wide (px), the source if it is
HOLD_MAX_WIDTH = 480
#: no level smaller than this on either side
MIN_SIDE = 8


def level_sizes(src_size: tuple[int, int], max_width: int) -> list[tuple[int, int]]:
    """(w, h) of the source and of each halving of it, down to the first at most
    ``max_width`` wide (or the last with both sides at least ``MIN_SIDE``)."""
    sizes = [(int(src_size[0]), int(src_size[1]))]
    while (sizes[-1][0] > max_width and sizes[-1][0] // 2 >= MIN_SIDE
           and sizes[-1][1] // 2 >= MIN_SIDE):
        sizes.append((sizes[-1][0] // 2, sizes[-1][1] // 2))
    return sizes


class Reducer:
    """The reductions of frames of one source size (``src_size``).

    ``reduce(img, hold=True)`` returns (working image float32, the hold's image or None,
    the hold's scale (kx, ky): hold px per source px); neither is ``img`` itself.
    """

    def __init__(self, src_size: tuple[int, int], work_size: tuple[int, int],
                 hold_max_width: int = HOLD_MAX_WIDTH):
        self.work_size = (int(work_size[0]), int(work_size[1]))
        self.sizes = level_sizes(src_size, hold_max_width)
        hw, hh = self.sizes[-1]
        self.hold_scale = (hw / float(self.sizes[0][0]), hh / float(self.sizes[0][1]))

    def reduce(self, img: np.ndarray, hold: bool = True):
        work = cv2.resize(img, self.work_size, interpolation=cv2.INTER_AREA)
        if work.dtype != np.float32:
            work = work.astype(np.float32)
        small = None
        if hold:
            small = img
            for w, h in self.sizes[1:]:       # an odd last row or column is left out
                small = cv2.resize(small[:2 * h, :2 * w], (w, h), interpolation=cv2.INTER_AREA)
            if small is img:                  # the hold keeps it as the next frame's previous
                small = img.copy()
        return work, small, self.hold_scale
