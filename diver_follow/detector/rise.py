"""Rising structure: a cue beside the kick map (map mode, ``rise_threshold``).

Scuba divers exhale bubbles that rise in bursts, and freedivers ascend along their line;
dolphins, fish, kelp, a box moved by hand and a panning camera show little that keeps
rising against the scene for a second (measured: docs/detector.md, "rise"). Where it
does, the kick map's threshold is lowered to ``rise_threshold`` within ``CLUSTER_RADIUS``
of it, so that a diver the map scores low (a close diver who fills the frame) can be
detected there.

At most every ``STEP_S`` (every frame at <= 10 fps, every third at 30 fps), on the frame
reduced to ``RISE_WIDTH`` px: bright small structure (a white top-hat) is sampled with
Shi-Tomasi corners and followed into the newest frame by pyramidal Lucas-Kanade; the
scene's own motion is the detector's ego-motion shift over the same interval. A point
rises when it moves up by at least ``MIN_RISE`` image widths per second relative to the
scene, and more up than sideways (``MAX_SLANT``). Over the last ``HISTORY_S`` the rising
points are pooled; of the newest ``MAX_CENTRES`` of them, the one with the most others
within ``CLUSTER_RADIUS`` x the image width is the cluster's centre, and that count per
step the cluster's rate. The cue is on once the rate has stayed at least ``MIN_RATE``
for ``PERSIST_S``. The rate is pooled over ``HISTORY_S``, so a burst of about 0.2 s (a
breath's bubbles) holds it that long; a single frame's noise does not. The pooled points
stay where they were seen (not moved with the camera): within the cluster radius that
matters only for fast pans.

Written here with OpenCV's top-hat, corners and Lucas-Kanade; the pooling is a few
lines of numpy that no library does for us.
"""

from __future__ import annotations

import collections

import cv2
import numpy as np

from diver_follow.detector.hold import as_u8

#: width of the image the cue runs on (px; the height keeps the aspect ratio)
RISE_WIDTH = 320
#: white top-hat kernel (px at RISE_WIDTH): structure smaller than this and brighter
TOPHAT_PX = 9
#: a top-hat pixel is bright above max(MIN_TOPHAT, mean + TOPHAT_SIGMAS x std) (grey levels)
MIN_TOPHAT = 10.0
TOPHAT_SIGMAS = 4.0
#: the cue runs at most this often (s; a frame sooner is skipped, its shift kept)
STEP_S = 0.1
#: most bright points followed per step, and cluster centres tried
MAX_POINTS = 60
MAX_CENTRES = 64
#: upward speed relative to the scene (image widths per second) and |vx| / |vy| limit
MIN_RISE = 0.06
MAX_SLANT = 0.6
#: the cluster's radius (fraction of the image width), history and persistence (s)
CLUSTER_RADIUS = 0.15
HISTORY_S = 1.0
PERSIST_S = 1.0
#: rising points per step within the cluster radius that turn the cue on
MIN_RATE = 3.0

_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (TOPHAT_PX, TOPHAT_PX))


class RiseCue:
    """The rising-structure cue of one image stream. ``step(small, stamp, scale, shift)``
    takes a grey frame reduced by ``scale`` (kx, ky: its px per source px) and the scene's
    shift since the previous frame (source px: content at p then is at p + shift now) and
    returns the source-px centre (x, y) of a persistent rising cluster, or None."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self._prev = None                # (stamp, image, top-hat) of the last step
        self._shift = np.zeros(2)        # the scene's shift since then (source px)
        self._hist: collections.deque = collections.deque()   # (stamp, (n, 2) source px)
        self._since = None               # stamp since which the rate is >= MIN_RATE
        self._on = None                  # the last step's answer
        self.rate = 0.0                  # the cluster's rising points per step, last step
        self.centre = None               # its centre (source px), last step

    def _rising(self, img: np.ndarray, dt: float, shift: np.ndarray) -> np.ndarray:
        """(n, 2) positions (RISE_WIDTH px) of the last step's bright points that rose into
        ``img`` over ``dt`` s, relative to the scene's ``shift`` (RISE_WIDTH px)."""
        _, prev, ptop = self._prev
        mean, sd = cv2.meanStdDev(ptop)
        thr = max(MIN_TOPHAT, float(mean[0, 0] + TOPHAT_SIGMAS * sd[0, 0]))
        mask = (ptop > thr).astype(np.uint8)
        if not mask.any():
            return np.zeros((0, 2))
        p0 = cv2.goodFeaturesToTrack(ptop, MAX_POINTS, 0.05, 4, mask=mask)
        if p0 is None:
            return np.zeros((0, 2))
        p1, s1, _ = cv2.calcOpticalFlowPyrLK(prev, img, p0, None, winSize=(9, 9), maxLevel=2)
        ok = s1.ravel() == 1
        d = (p1 - p0).reshape(-1, 2)[ok] - shift
        vx = d[:, 0] / (dt * RISE_WIDTH)
        vy = d[:, 1] / (dt * RISE_WIDTH)
        up = (vy < -MIN_RISE) & (np.abs(vx) < MAX_SLANT * np.abs(vy))
        return p0.reshape(-1, 2)[ok][up].astype(np.float64)

    def step(self, small: np.ndarray, stamp: float, scale, shift=(0.0, 0.0)):
        """One frame (``stamp`` s); returns the cluster's centre while the cue is on."""
        kx, ky = (float(v) for v in scale)
        self._shift += np.asarray(shift, np.float64)
        if self._prev is not None and 0.0 <= stamp - self._prev[0] < STEP_S - 1e-3:
            return self._on                   # too soon: the next frame takes this shift
        h, w = small.shape[:2]
        rh = max(8, int(round(h * RISE_WIDTH / w)))
        img = as_u8(small)
        if img.shape[1] != RISE_WIDTH:
            img = cv2.resize(img, (RISE_WIDTH, rh), interpolation=cv2.INTER_AREA)
        if self._prev is not None and (self._prev[1].shape != img.shape
                                       or not stamp > self._prev[0]):
            self.reset()
        # RISE_WIDTH px per source px, and back
        rx, ry = RISE_WIDTH * kx / w, rh * ky / h
        pts = np.zeros((0, 2))
        if self._prev is not None:
            pts = self._rising(img, stamp - self._prev[0], self._shift * (rx, ry))
        self._prev = (stamp, img, cv2.morphologyEx(img, cv2.MORPH_TOPHAT, _KERNEL))
        self._shift = np.zeros(2)
        self._hist.append((stamp, pts / (rx, ry)))
        while self._hist and stamp - self._hist[0][0] > HISTORY_S:
            self._hist.popleft()
        allp = np.concatenate([p for _, p in self._hist])
        self.rate, self.centre = 0.0, None
        if len(allp):
            radius = CLUSTER_RADIUS * w / kx
            c = allp[-MAX_CENTRES:]
            dd = np.hypot(c[:, None, 0] - allp[None, :, 0], c[:, None, 1] - allp[None, :, 1])
            cnt = (dd <= radius).sum(axis=1)
            j = int(np.argmax(cnt))
            self.rate = float(cnt[j]) / len(self._hist)
            self.centre = (float(c[j, 0]), float(c[j, 1]))
        if self.rate >= MIN_RATE:
            if self._since is None:
                self._since = stamp
        else:
            self._since = None
        on = self._since is not None and stamp - self._since >= PERSIST_S
        self._on = self.centre if on else None
        return self._on
