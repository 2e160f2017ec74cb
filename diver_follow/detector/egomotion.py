"""Camera ego-motion: the global image shift between consecutive reduced frames.

Pure numpy/OpenCV. ``EgoMotion.update(img, exclude)`` takes one small grey frame (the
detector passes its working image halved) and returns how far the scene content moved
since the previous frame, in that image's pixels, or None when it cannot tell.

``method="pc"``: phase correlation of the whole frame (None below ``min_response``).
``method="lk"``: one best-textured point per ``grid`` cell (minimum eigenvalue of the
structure tensor at least ``min_eig``; points inside the ``exclude`` discs dropped),
one-way pyramidal Lucas-Kanade from the previous frame on 8-bit copies stretched to a
grey-level std of about ``STRETCH_SD``, and the flow supported by the most points (within
``tol`` px in x and y) averaged over its supporters; an answer needs ``min_points`` points
and ``min_agree`` of those tracked to agree, else ``fallback`` ("none" or "pc", Hann window
with holes at the discs). ``last_source`` says which produced the last answer ("lk", "pc"
or "none"). Why it is built so: docs/detector.md, "egomotion".
"""

from __future__ import annotations

import math
from typing import Iterable

import cv2
import numpy as np

METHODS = ("lk", "pc")
FALLBACKS = ("none", "pc")

#: radius of the disc left out around each of the previous frame's detections, as a fraction
#: of the image width (the detection sits on the fins; the diver's body is within about
#: its length of them)
EXCLUDE_RADIUS = 0.12

#: the 8-bit copy LK works on is stretched to about this grey-level std (gain 1..8)
STRETCH_SD = 40.0


_PC_IN_PLACE: list = []


def _pc_in_place() -> bool:
    """Whether this OpenCV's phaseCorrelate windows its inputs in place (4.x; probed once)."""
    if not _PC_IN_PLACE:
        a = np.arange(64, dtype=np.float32).reshape(8, 8) % 7 + 1
        b = np.roll(a, 1, axis=1).copy()
        a0 = a.copy()
        cv2.phaseCorrelate(a, b, cv2.createHanningWindow((8, 8), cv2.CV_32F))
        _PC_IN_PLACE.append(not np.array_equal(a, a0))
    return _PC_IN_PLACE[0]


_EGO_JUDGED_SHIFT = 1.5  # px of the half-size image: shifts this large are verified


def _shift_explains(prev: np.ndarray, cur: np.ndarray, dx: float, dy: float) -> bool:
    """Whether a large measured shift really is the frame's: shifting ``cur`` back by it
    (whole pixels) must align it with ``prev`` at least as well as no shift does (mean
    absolute difference over the same pixels of ``prev``). On a plain background the
    phase-correlation peak can belong to a bright bubble sweeping across instead of the
    camera, a jump of several pixels that the frame does not share. Shifts smaller than
    ``_EGO_JUDGED_SHIFT`` (the camera's shake) are not judged."""
    if max(abs(dx), abs(dy)) < _EGO_JUDGED_SHIFT:
        return True
    ix, iy = int(round(dx)), int(round(dy))
    h, w = prev.shape
    m = max(abs(ix), abs(iy)) + 2
    if 2 * m + 4 > min(h, w):
        return False
    ref = prev[m:h - m, m:w - m]
    moved = cur[m + iy:h - m + iy, m + ix:w - m + ix]
    still = cur[m:h - m, m:w - m]
    return float(np.mean(np.abs(moved - ref))) <= float(np.mean(np.abs(still - ref)))


class EgoMotion:
    """Frame-to-frame global shift estimator (see the module docstring)."""

    def __init__(self, method: str = "lk", min_response: float = 0.05, *,
                 max_shift: float = 0.25, grid: tuple[int, int] = (8, 6), win: int = 9,
                 levels: int = 1, min_eig: float = 2.0, tol: float = 0.3,
                 min_points: int = 12, min_agree: float = 0.3, margin: int = 4,
                 fallback: str = "none", max_exclude: int = 3):
        if method not in METHODS:
            raise ValueError(f"method: {method!r} is not one of {', '.join(METHODS)}")
        if fallback not in FALLBACKS:
            raise ValueError(f"fallback: {fallback!r} is not one of {', '.join(FALLBACKS)}")
        self.method = method
        self.min_response = float(min_response)
        self.max_shift = float(max_shift)
        self.grid = (int(grid[0]), int(grid[1]))
        self.win = int(win)
        self.levels = int(levels)
        self.min_eig = float(min_eig)
        self.tol = float(tol)
        self.min_points = int(min_points)
        self.min_agree = float(min_agree)
        self.margin = int(margin)
        self.fallback = fallback
        self.max_exclude = int(max_exclude)
        self._hann: dict = {}
        self._cells: dict = {}
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame (the next update returns None)."""
        self._prev: np.ndarray | None = None      # float32 image
        self._pts: np.ndarray | None = None       # (P, 2) float32 points of the previous frame
        self._eig: np.ndarray | None = None       # (P,) their min eigenvalues
        self.last_source = "none"

    # ------------------------------------------------------------------ per frame
    def update(self, img: np.ndarray, exclude: Iterable = ()) -> tuple[float, float] | None:
        """Shift (dx, dy) of ``img``'s content against the previous frame's, in img px
        (content at p in the previous frame is at p + (dx, dy) now); None for the first
        frame, after a size change, or when nothing could be measured. ``exclude``:
        (x, y, radius) discs in img px whose content must not count (e.g. the previous
        frame's detections, best first; the first ``max_exclude`` are used)."""
        f = np.asarray(img, np.float32)
        if f.ndim != 2:
            raise ValueError(f"img must be HxW, got shape {f.shape}")
        excl = [] if self.method == "pc" else [
            (float(x), float(y), float(r)) for x, y, r in exclude if r > 0][:self.max_exclude]
        prev = self._prev
        out = None
        self.last_source = "none"
        if prev is not None and prev.shape == f.shape:
            if self.method == "lk":
                out = self._lk(prev, f, excl)
                if out is not None:
                    self.last_source = "lk"
            if out is None and (self.method == "pc" or self.fallback == "pc"):
                out = self._pc(prev, f, excl)
                if out is not None:
                    self.last_source = "pc"
        self._prev = f
        if self.method == "lk":
            self._pts, self._eig = self._points(f)
            mean, sd = cv2.meanStdDev(f)
            self._stats = (float(mean[0, 0]), float(sd[0, 0]))
        return out

    # ------------------------------------------------------------------ helpers
    def _points(self, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The best-textured pixel of each grid cell and its min eigenvalue."""
        nx, ny = self.grid
        h, w = f.shape
        m = self.margin
        cw, ch = (w - 2 * m) // nx, (h - 2 * m) // ny
        if cw < 1 or ch < 1:
            return np.zeros((0, 2), np.float32), np.zeros(0)
        key = (w, h)
        if key not in self._cells:               # each cell's top-left corner
            gy, gx = np.divmod(np.arange(nx * ny), nx)
            self._cells = {key: np.stack([m + gx * cw, m + gy * ch], axis=1)}
        eig = cv2.cornerMinEigenVal(f, 5)
        cells = (eig[m:m + ch * ny, m:m + cw * nx].reshape(ny, ch, nx, cw)
                 .swapaxes(1, 2).reshape(ny * nx, ch * cw))
        k = cells.argmax(axis=1)
        ev = cells[np.arange(len(k)), k]
        yy, xx = np.divmod(k, cw)
        pts = (self._cells[key] + np.stack([xx, yy], axis=1)).astype(np.float32)
        return pts, ev

    def _lk(self, prev: np.ndarray, f: np.ndarray, excl: list) -> tuple[float, float] | None:
        keep = self._eig >= self.min_eig
        pts = self._pts
        for x, y, r in excl:
            keep &= (pts[:, 0] - x) ** 2 + (pts[:, 1] - y) ** 2 > r * r
        n = int(keep.sum())
        if n < self.min_points:
            return None
        # one 8-bit stretch for both frames (brightness constancy holds between them)
        mp, sp = self._stats
        mf = float(cv2.mean(f)[0])
        gain = float(np.clip(STRETCH_SD / max(sp, 1e-3), 1.0, 8.0)) if STRETCH_SD > 0 else 1.0
        beta = 128.0 - gain * 0.5 * (mp + mf)
        a8 = cv2.addWeighted(prev, gain, prev, 0.0, beta, dtype=cv2.CV_8U)
        b8 = cv2.addWeighted(f, gain, f, 0.0, beta, dtype=cv2.CV_8U)
        p0 = pts[keep].reshape(-1, 1, 2)
        p1, st, _ = cv2.calcOpticalFlowPyrLK(a8, b8, p0, None, winSize=(self.win, self.win),
                                             maxLevel=self.levels)
        d = (p1 - p0).reshape(-1, 2)[st.ravel() == 1]
        if len(d) < self.min_points:
            return None
        x, y = d[:, 0], d[:, 1]
        tol = self.tol
        near = (np.abs(x[:, None] - x[None, :]) < tol) & (np.abs(y[:, None] - y[None, :]) < tol)
        best = int(np.argmax(near.sum(axis=1)))
        inl = near[best]
        if inl.sum() < max(self.min_points, self.min_agree * n):
            return None
        dx, dy = (float(v) for v in d[inl].mean(axis=0))
        lim = self.max_shift * f.shape[1]
        if not (abs(dx) < lim and abs(dy) < lim):       # (False for NaN too)
            return None
        return dx, dy

    def _window(self, w: int, h: int) -> np.ndarray:
        if (w, h) not in self._hann:
            self._hann[(w, h)] = cv2.createHanningWindow((w, h), cv2.CV_32F)
        return self._hann[(w, h)]

    def _pc(self, prev: np.ndarray, f: np.ndarray, excl: list) -> tuple[float, float] | None:
        h, w = f.shape
        win = self._window(w, h)
        if excl:
            win = win.copy()
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
            for x, y, r in excl:
                win *= 1.0 - np.exp(-0.5 * ((xx - x) ** 2 + (yy - y) ** 2) / max(r, 1.0) ** 2)
        # OpenCV 4.x phaseCorrelate multiplies its inputs by the window in place (5.x does
        # not): there, pass copies so the stored frame stays unwindowed.
        a, b = (prev.copy(), f.copy()) if _pc_in_place() else (prev, f)
        (dx, dy), resp = cv2.phaseCorrelate(a, b, win)
        lim = self.max_shift * w
        if (resp >= self.min_response and math.isfinite(dx) and math.isfinite(dy)
                and abs(dx) < lim and abs(dy) < lim and _shift_explains(prev, f, dx, dy)):
            return float(dx), float(dy)
        return None
