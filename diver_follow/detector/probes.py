"""Probes: the D direction shapes re-anchored at a kick-map position, for one frame.

The grid's anchors are 16 working px apart, so the operators of the nearest anchor rarely
lie on the path of a small moving target; probes anchored at a map peak or seed do, and
the direction whose path the target followed sees its kick through the whole window.
``Probes`` is built once per frame from the window's samples; ``probe`` measures many
positions at once, ``full`` gives all operator measures for the D probes of one position,
``seed_evidence`` writes the directional seeds into the raw map, ``match_direction`` tells
apart directions that see a kick about equally well.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from diver_follow.detector import bands
from diver_follow.detector.bands import op_score

# Probe anchors around a map peak or seed, in map px: a plus of five, two map px apart.
PROBE_GRID = (np.array([0.0, -2.0, 2.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, -2.0, 2.0]))
# directions whose probe merit is at least this fraction of the best are told apart by
# match_direction
MATCH_FRACTION = 0.3


def low_fade(low, limit: float):
    """1 up to half of ``limit`` (``map_max_low``) of the energy below the kick band,
    falling linearly to 0 at ``limit``."""
    lim = max(limit, 1e-6)
    return np.clip(2.0 * (lim - low) / lim, 0.0, 1.0)


def merit(pr: dict) -> np.ndarray:
    """How well a probe follows a kicking target: in-band peak x prominence x (1 - the
    share of its energy below the band)^2."""
    return pr["peak"] * pr["prom"] * (1.0 - pr["low"]) ** 2


class Probes:
    """Probes on one frame's window (``window``: the ``SampleWindow``, ``smp``: its
    ``Samples``, ``bt``: the bins' ``BandTables``, ``measure(ampt, a2t)``: the operator
    measures of ``bands.metrics``)."""

    def __init__(self, window, cfg, smp, bt, measure):
        self.win, self.cfg, self.smp, self.bt, self.measure = window, cfg, smp, bt, measure
        g = self.geo = window.geo
        ww, wh = g.work_size
        self.f = 2 ** (cfg.map_scale - 1)               # working px per map px
        self.off = smp.de[None, :, :] - g.disp[:, None, :] * smp.s[None, :, None]  # (D, N, 2)
        self.base = smp.slots.astype(np.int64) * (ww * wh)
        self._frac = None         # the sub-pixel fraction the folded tables are for
        self._fold: dict = {}

    def _folded(self, fr: tuple) -> dict:
        """Per (direction, frame) bilinear weights folded with the DFT into one (4N x 2F)
        matrix per direction, for anchors whose sub-pixel fraction is ``fr``."""
        if self._frac != fr:
            nd, n = self.off.shape[:2]
            rel = self.off + np.array(fr)                                    # (D, N, 2)
            io = np.floor(rel)
            fx, fy = (rel - io).transpose(2, 0, 1)
            gx, gy = 1.0 - fx, 1.0 - fy
            wts = np.stack([gx * gy, fx * gy, gx * fy, fx * fy], -1)         # (D, N, 4)
            wmat = (wts[..., None] * self.smp.lmat[None, :, None, :]).reshape(nd, 4 * n, -1)
            self._frac = fr
            self._fold = {"iox": io[..., 0].astype(np.int64), "ioy": io[..., 1].astype(np.int64),
                          "wmat": np.ascontiguousarray(wmat, np.float32)}
        return self._fold

    def _signal_folded(self, ax, ay, fr) -> np.ndarray:
        """(Q x D, 2F) spectra at whole-pixel anchors (ax, ay) + the common fraction ``fr``;
        a sample beyond the image edge reads the edge's taps (replicated border)."""
        ww, wh = self.geo.work_size
        fold = self._folded(fr)
        nd, n = self.off.shape[:2]
        q = len(ax)
        rx = fold["iox"][:, None, :] + ax.astype(np.int64)[None, :, None]    # (D, Q, N)
        ry = fold["ioy"][:, None, :] + ay.astype(np.int64)[None, :, None]
        # samples beyond the edges (rare: tested on the extremes first)
        fix = []           # (mask, taps read, taps written), in the order x<0, x>, y<0, y>
        for r, top, (lo, hi) in ((rx, ww - 2, ((0, 2), (1, 3))), (ry, wh - 2, ((0, 1), (2, 3)))):
            below, above = int(r.min()) < 0, int(r.max()) > top
            if below:
                fix.append((r < 0, lo, hi))
            if above:
                fix.append((r > top, hi, lo))
            if below or above:
                np.clip(r, 0, top, out=r)
        ry *= ww
        ry += rx
        ry += self.base
        t4 = np.take(self.win.qc, ry).view(np.float32).reshape(nd, q, n, 4)
        for mask, src, dst in fix:
            for a, b in zip(src, dst):
                t4[..., b][mask] = t4[..., a][mask]
        x = np.matmul(t4.reshape(nd, q, 4 * n), fold["wmat"])                # (D, Q, 2F)
        return x.transpose(1, 0, 2).reshape(q * nd, -1)

    def _signal_generic(self, wx, wy) -> np.ndarray:
        """(Q x D, 2F) spectra at arbitrary anchors: positions clipped to the image."""
        ww, wh = self.geo.work_size
        n = self.off.shape[1]
        pos = (np.stack([wx, wy], -1)[:, None, None, :] + self.off[None]).reshape(-1, n, 2)
        np.minimum(np.maximum(pos, 0.0, out=pos), np.array([ww - 1.0, wh - 1.0]), out=pos)
        r = np.minimum(np.floor(pos).astype(np.int64), np.array([ww - 2, wh - 2]))
        fx, fy = (pos - r).astype(np.float32).transpose(2, 0, 1)
        idx = self.base[None, :] + r[..., 1] * ww + r[..., 0]
        v = np.take(self.win.qc, idx).view(np.float32).reshape(idx.shape + (4,))
        gx, gy = 1 - fx, 1 - fy
        sig = ((v[..., 0] * gx + v[..., 1] * fx) * gy + (v[..., 2] * gx + v[..., 3] * fx) * fy)
        return sig @ self.smp.lmat

    def probe(self, wx, wy) -> dict:
        """The D probes at each working position (wx, wy) (Q positions: Q x D probes, k = q
        * D + d): amplitude spectra ``ampt`` (F, QD), ``peak``, ``prom``, ``low`` (share of
        the energy below the kick bins) and ``merit``."""
        wx, wy = np.broadcast_arrays(np.asarray(wx, float).ravel(), np.asarray(wy, float).ravel())
        ax, ay = np.floor(wx), np.floor(wy)
        fr = (float(wx[0] - ax[0]), float(wy[0] - ay[0]))
        if np.all(np.abs(wx - ax - fr[0]) < 1e-9) and np.all(np.abs(wy - ay - fr[1]) < 1e-9):
            x = self._signal_folded(ax, ay, fr)
        else:
            x = self._signal_generic(wx, wy)
        nb = self.smp.lmat.shape[1] // 2
        x = x.T                                                               # (2F, QD)
        e = x[:nb] * x[:nb]
        e += x[nb:] * x[nb:]                                                  # (F, QD)
        ampt = np.sqrt(e)
        bp = bands.band_peaks(ampt, None, self.bt)
        floor = np.float32(self.cfg.min_amplitude ** 2)
        low = (e[:self.bt.first].sum(axis=0) / (e.sum(axis=0) + floor)).astype(np.float32)
        out = {"ampt": ampt, "peak": bp["peak"], "prom": bp["prom"], "low": low}
        out["merit"] = merit(out)
        return out

    def full(self, pr: dict, rows: slice) -> dict:
        """Every operator measure (``bands.metrics``), the amplitude spectra ``amp`` (D, F)
        and the map-mode ``op_score`` of the probes ``rows`` of a ``probe`` result."""
        amp = np.ascontiguousarray(pr["ampt"][:, rows].T)
        ampt = np.ascontiguousarray(amp.T)
        out = self.measure(ampt, ampt * ampt)
        out["amp"] = amp
        out["low"], out["merit"] = pr["low"][rows], pr["merit"][rows]
        out["op_score"] = op_score(out["peak"], out["prom"], self.cfg.min_prominence)
        return out

    def seed_evidence(self, raw: np.ndarray, unfaded: np.ndarray, op_peak: np.ndarray,
                      op_valid: np.ndarray) -> list:
        """Directional evidence of the ``map_seeds`` strongest local maxima of ``unfaded``
        (the map without the low-band fade), written into ``raw`` in place as Gaussian blobs
        (sigma = map_pool + 1 map px). Evidence of a seed: its best probe's in-band peak
        x min(1, prominence / min_prominence) over (the operators' median in-band peak +
        min_amplitude), x the low-band fade of that probe. Returns [(map x, map y, evidence)]."""
        cfg = self.cfg
        mh, mw = unfaded.shape
        dil = cv2.dilate(unfaded, np.ones((5, 5), np.uint8))
        peaks = np.flatnonzero((unfaded >= dil) & (unfaded > 0.5))
        pv = op_peak[op_valid]
        if len(peaks) == 0 or len(pv) == 0:
            return []
        peaks = peaks[np.argsort(-unfaded.reshape(-1)[peaks], kind="stable")[:cfg.map_seeds]]
        base = float(np.partition(pv, len(pv) // 2)[len(pv) // 2]) + max(cfg.min_amplitude,
                                                                          1e-6)
        my, mx = np.divmod(peaks, mw)
        wx, wy = mx.astype(np.float64) * self.f, my.astype(np.float64) * self.f
        npg = len(PROBE_GRID[0])
        pr = self.probe((wx[:, None] + PROBE_GRID[0] * self.f).ravel(),
                        (wy[:, None] + PROBE_GRID[1] * self.f).ravel())
        nd = self.geo.num_dirs
        best = (np.argmax(pr["merit"].reshape(len(peaks), npg * nd), axis=1)
                + np.arange(len(peaks)) * npg * nd)
        ev = op_score(pr["peak"][best], pr["prom"][best], cfg.min_prominence) / base
        if cfg.map_max_low < 1.0:
            ev = ev * low_fade(pr["low"][best], cfg.map_max_low)
        sig = cfg.map_pool + 1.0
        r = int(math.ceil(2.5 * sig))
        g1 = np.exp(-0.5 * (np.arange(-r, r + 1) / sig) ** 2)
        blob = np.outer(g1, g1).astype(np.float32)
        seeds = []
        for x0, y0, v in zip(mx, my, ev):
            seeds.append((int(x0), int(y0), float(v)))
            if not v > 0.0:
                continue
            ya, yb = max(0, y0 - r), min(mh, y0 + r + 1)
            xa, xb = max(0, x0 - r), min(mw, x0 + r + 1)
            tile = raw[ya:yb, xa:xb]
            part = blob[ya - y0 + r:yb - y0 + r, xa - x0 + r:xb - x0 + r]
            np.maximum(tile, np.float32(v) * part, out=tile)
        return seeds

    def match_direction(self, mx: int, my: int, dirs: np.ndarray, kick_hz: float,
                        band: np.ndarray) -> int:
        """Of the directions ``dirs``, the one whose motion best carries the target at map
        peak (mx, my): the newest ego-aligned map frame around the peak against the frame
        about a whole number of kick periods older, displaced along each direction; the
        smallest squared difference weighted by the pooled kick-band energy ``band`` wins."""
        cfg, g, win = self.cfg, self.geo, self.win
        sl = self.smp.slots
        ages = float(win.stamps[win.head]) - win.stamps[sl]
        amax = float(ages.max())
        if amax <= 0:
            return int(dirs[0])
        if kick_hz > 0 and 1.0 / kick_hz <= amax:
            per = 1.0 / kick_hz
            target = per * math.floor(amax / per)
        else:
            target = amax
        j = int(np.argmin(np.abs(ages - target)))
        age = float(ages[j])
        new, old = win.mshift[win.head], win.mshift[int(sl[j])]
        mh, mw = band.shape
        r = max(2, int(round(16 / self.f)))                       # 16 working px at any scale
        y0, y1 = max(0, my - r), min(mh, my + r + 1)
        x0, x1 = max(0, mx - r), min(mw, mx + r + 1)
        a, w = new[y0:y1, x0:x1], band[y0:y1, x0:x1]
        size = (x1 - x0, y1 - y0)
        cx, cy = 0.5 * (x0 + x1 - 1), 0.5 * (y0 + y1 - 1)
        best, best_e = int(dirs[0]), np.inf
        for d in dirs:
            sx, sy = g.disp[int(d)] * (age / cfg.window_s) / self.f
            b = cv2.getRectSubPix(old, size, (float(cx - sx), float(cy - sy)))
            e = float((w * (a - b) ** 2).sum())
            if e < best_e:
                best, best_e = int(d), e
        return best
