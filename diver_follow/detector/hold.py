"""Holding a kick detection between kicks: a median-flow box tracker (pure OpenCV/numpy),
and the detector's hold stage.

``KickHold`` follows the image region of a confirmed kick detection with pyramidal
Lucas-Kanade optical flow (Shi-Tomasi corners inside the box, tracked forward and
backward; those with a small forward-backward error vote; the box moves by their median
displacement). A hold starts only from ``confirm`` kick detections near one another within
``confirm_s``; it ends when the flow fails, when the box leaves the image, or when no kick
has been seen inside it for ``max_s`` seconds; a new kick detection re-centres it.
``HoldStage`` runs it on the map mode's results. Why: docs/detector.md, "hold".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from diver_follow.detector.config import STATUS_NO_CANDIDATE, STATUS_OK

#: fewest flow points that must agree for a frame's step
MIN_POINTS = 6
#: the flow's window and error limit below are set for a hold image this wide (px); on a
#: wider one (the ``Reducer``'s level, up to 480 px) both grow with its width, so that they
#: cover the same part of the scene
FLOW_WIDTH = 320
#: largest forward-backward error of a voting point, in hold px at ``FLOW_WIDTH``
MAX_FB_ERROR = 1.0
#: half the Lucas-Kanade window, in hold px at ``FLOW_WIDTH``
LK_HALF_WINDOW = 7
#: the most the window and the limit grow (a level wider than 480 px: a source too flat
#: to halve)
MAX_FLOW_SCALE = 1.5
_LK = dict(maxLevel=3, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03))
_CORNERS = dict(maxCorners=60, qualityLevel=0.01, minDistance=3)
#: the corner search runs on a crop of the frame that gives the same eigenvalues inside the
#: box as the whole frame: OpenCV's cornerMinEigenVal sums columns running down from the
#: first row and works along rows in SIMD blocks counted from the first column, so the crop
#: starts at row 0 and at a column that is a multiple of this (covers SIMD up to 512 bit),
CORNER_ALIGN = 64
#: and reaches this far right of and below the box (the right end's scalar tail, the
#: bottom border rows). test_hold checks crop == whole frame on random boxes and sizes.
CORNER_PAD_RIGHT, CORNER_PAD_BOTTOM = 64, 8


def box_corners(img: np.ndarray, x0: int, x1: int, y0: int, y1: int) -> np.ndarray | None:
    """``cv2.goodFeaturesToTrack`` (``_CORNERS``) of 8-bit ``img`` masked to the box
    [x0, x1) x [y0, y1), the same points as on the whole frame, found on a crop
    (``CORNER_ALIGN``): (P, 1, 2) float32 in ``img`` px, or None."""
    hh, ww = img.shape[:2]
    cx0 = max(0, x0 - 4) // CORNER_ALIGN * CORNER_ALIGN
    cx1, cy1 = min(ww, x1 + CORNER_PAD_RIGHT), min(hh, y1 + CORNER_PAD_BOTTOM)
    sub = img[:cy1, cx0:cx1]
    mask = np.zeros(sub.shape[:2], np.uint8)
    mask[y0:y1, x0 - cx0:x1 - cx0] = 255
    p = cv2.goodFeaturesToTrack(sub, mask=mask, **_CORNERS)
    if p is not None and cx0:
        p[..., 0] += np.float32(cx0)
    return p


@dataclass(frozen=True)
class HoldState:
    """The held region: centre and size in source px, the last kick's stamp and score."""

    cx: float
    cy: float
    w: float
    h: float
    kick_stamp: float
    kick_score: float


def as_u8(img: np.ndarray) -> np.ndarray:
    """A grey image as uint8 (any dtype; NaN as 0, clipped to 0-255)."""
    img = np.asarray(img)
    if img.dtype != np.uint8:
        img = np.clip(np.nan_to_num(img.astype(np.float32)), 0, 255).astype(np.uint8)
    return img


class KickHold:
    """Follows the region of a confirmed kick detection between kicks.

    ``step(small, stamp, kicks, scale)`` takes the frame reduced by ``scale`` (the
    detector's ``Reducer`` hold level), its stamp (s) and this frame's kick detections as
    ``(x, y, w, h, score)`` in source px (best first); it returns the held ``HoldState``
    when a hold is active and none of the frame's kicks lies inside it, else None.
    """

    def __init__(self, max_s: float = 8.0, confirm: int = 3, confirm_s: float = 1.0,
                 near_frac: float = 0.6):
        self.max_s = float(max_s)
        self.confirm = int(confirm)
        self.confirm_s = float(confirm_s)
        self.near_frac = float(near_frac)
        self.reset()

    def reset(self) -> None:
        self._prev: np.ndarray | None = None
        self._scale = (1.0, 1.0)
        self.state: HoldState | None = None
        self._seeds: list[tuple[float, float, float, float]] = []   # (stamp, x, y, diag)

    @property
    def active(self) -> bool:
        return self.state is not None

    def _confirmed(self, stamp: float, x: float, y: float, diag: float) -> bool:
        """Book a kick at (x, y); True once ``confirm`` kicks within ``confirm_s`` lie near
        one another (each within ``near_frac`` of the box diagonal of the newest)."""
        self._seeds = [s for s in self._seeds if 0.0 <= stamp - s[0] <= self.confirm_s]
        self._seeds.append((stamp, x, y, diag))
        near = [s for s in self._seeds
                if math.hypot(s[1] - x, s[2] - y) <= self.near_frac * diag]
        return len(near) >= self.confirm

    def _flow(self, small: np.ndarray) -> tuple[float, float] | None:
        """Median displacement (source px) of the held box from the previous frame."""
        st, prev, (kx, ky) = self.state, self._prev, self._scale
        if prev is None or prev.shape != small.shape:
            return None
        hh, ww = prev.shape
        x0 = int(max(0, (st.cx - st.w / 2) * kx))
        x1 = int(min(ww, (st.cx + st.w / 2) * kx))
        y0 = int(max(0, (st.cy - st.h / 2) * ky))
        y1 = int(min(hh, (st.cy + st.h / 2) * ky))
        if x1 - x0 < 4 or y1 - y0 < 4:
            return None
        p0 = box_corners(prev, x0, x1, y0, y1)
        if p0 is None or len(p0) < MIN_POINTS:
            return None
        r = min(max(1.0, ww / FLOW_WIDTH), MAX_FLOW_SCALE)
        wsz = 2 * int(round(LK_HALF_WINDOW * r)) + 1
        lk = dict(_LK, winSize=(wsz, wsz))
        p1, s1, _ = cv2.calcOpticalFlowPyrLK(prev, small, p0, None, **lk)
        pb, s2, _ = cv2.calcOpticalFlowPyrLK(small, prev, p1, None, **lk)
        fb = np.linalg.norm((pb - p0).reshape(-1, 2), axis=1)
        ok = (s1.ravel() == 1) & (s2.ravel() == 1) & (fb < MAX_FB_ERROR * r)
        if int(ok.sum()) < MIN_POINTS:
            return None
        d = np.median((p1 - p0).reshape(-1, 2)[ok], axis=0) / (kx, ky)
        if not np.all(np.isfinite(d)):
            return None
        return float(d[0]), float(d[1])

    def step(self, small: np.ndarray, stamp: float, kicks, scale=(1.0, 1.0),
             src_size: tuple[int, int] | None = None) -> HoldState | None:
        """One frame: ``small`` is the frame reduced by ``scale`` (kx, ky: its px per source
        px; any dtype, taken as 8-bit), ``src_size`` the source (w, h) (``small``'s size
        over the scale if None)."""
        small = as_u8(small)
        kx, ky = (float(v) for v in scale)
        if src_size is None:
            src_size = (small.shape[1] / kx, small.shape[0] / ky)
        w, h = src_size
        if self._scale != (kx, ky):
            self._prev = None
        self._scale = (kx, ky)
        st = self.state
        out = None
        if st is not None:                       # move the hold with the flow
            d = self._flow(small)
            if d is None or stamp - st.kick_stamp > self.max_s:
                st = None
            else:
                cx, cy = st.cx + d[0], st.cy + d[1]
                st = (HoldState(cx, cy, st.w, st.h, st.kick_stamp, st.kick_score)
                      if 0.0 <= cx < w and 0.0 <= cy < h else None)
        if kicks:
            hit = None if st is None else next(
                (k for k in kicks
                 if abs(k[0] - st.cx) <= st.w / 2 and abs(k[1] - st.cy) <= st.h / 2), None)
            x, y, bw, bh, score = kicks[0] if hit is None else hit
            if hit is not None:                  # the kick is back: re-centre on it
                st = HoldState(x, y, st.w, st.h, stamp, score)
            elif self._confirmed(stamp, x, y, math.hypot(bw, bh)):
                st = HoldState(x, y, bw, bh, stamp, score)
            elif st is not None:                 # a kick elsewhere: keep holding this one
                out = st
        elif st is not None:
            out = st
        self.state = st
        self._prev = small if st is not None else None
        return out


def kick_box(res, k: int, smap: np.ndarray | None) -> tuple[float, float, float, float, float]:
    """(x, y, w, h, score) in source px of candidate ``k`` of result ``res``: its centre and
    1.5 x the bounding box of the smoothed map ``smap``'s blob above half its peak (a
    quarter of the image's smaller side without a map), clipped to 8-60 % of the image."""
    w, h = res.image_size
    x, y = (float(v) for v in res.centre[k])
    bw = bh = 0.25 * min(w, h)
    if smap is not None:
        mh, mw = smap.shape
        mx = min(mw - 1, max(0, int(round(x * mw / w - 0.5))))
        my = min(mh - 1, max(0, int(round(y * mh / h - 0.5))))
        peak = float(smap[my, mx])
        if peak > 0:
            mask = (smap >= 0.5 * peak).astype(np.uint8)
            _, lab, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
            if lab[my, mx] > 0:
                _, _, cw, ch, _ = stats[lab[my, mx]]
                bw, bh = 1.5 * cw * w / mw, 1.5 * ch * h / mh
    lo, hi = 0.08 * min(w, h), 0.6 * max(w, h)
    return (x, y, min(hi, max(lo, bw)), min(hi, max(lo, bh)), float(res.score[k]))


class HoldStage:
    """The hold stage of the map mode: feeds each result's kick candidates to a
    ``KickHold`` and adds the held region as the last candidate when no kick is inside it,
    on the nearest free anchor's operator in the direction of the last kick."""

    def __init__(self, geo, max_s: float, confirm: int):
        self.geo = geo
        self.hold = KickHold(max_s, confirm)
        self.direction = 0

    def apply(self, small: np.ndarray, scale, res, smap: np.ndarray | None,
              max_s: float, confirm: int) -> None:
        """Step the hold on the frame reduced by ``scale`` (``small``, hold px per source px)
        and change ``res`` in place (its candidates, the held operator's centre and score,
        ``status``)."""
        hold, g = self.hold, self.geo
        hold.max_s, hold.confirm = max_s, confirm
        kicks = [kick_box(res, int(k), smap) for k in res.candidates]
        if len(res.candidates):
            self.direction = int(res.direction[res.candidates[0]])
        st = hold.step(small, res.stamp, kicks, scale, res.image_size)
        if st is None:
            return
        w, h = res.image_size
        sx, sy = g.work_size[0] / w, g.work_size[1] / h
        dist = np.hypot(g.anchors[:, 0] - st.cx * sx, g.anchors[:, 1] - st.cy * sy)
        dist[[int(k) // g.num_dirs for k in res.candidates]] = np.inf
        a = int(np.argmin(dist))
        if not np.isfinite(dist[a]):
            return
        k = a * g.num_dirs + min(self.direction, g.num_dirs - 1)
        age = max(0.0, res.stamp - st.kick_stamp)
        res.centre[k] = (st.cx, st.cy)
        res.score[k] = np.float32(st.kick_score * max(0.1, 1.0 - age / max_s))
        res.candidates = np.append(res.candidates, np.int32(k)).astype(np.int32)
        if res.status == STATUS_NO_CANDIDATE:
            res.status = STATUS_OK
