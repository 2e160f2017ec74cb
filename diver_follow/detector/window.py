"""The sample window: the ring buffer of reduced frames with their stamps and ego offsets,
the uniform resampling grid, and the matrices that turn an operator's samples into its
spectrum.

``SampleWindow.add`` stores one reduced frame (gain-normalised, Gaussian-blurred, shifted
by the fractional ego offset) as the four bilinear taps of every pixel side by side, so
an operator sample is one 16-byte gather. ``SampleWindow.samples`` gives the window's
timing (``Samples``) for the newest frame; ``operator_spectra`` gathers every operator's
samples and returns their spectra. The tables that depend only on the stamps' pattern
relative to the newest frame are cached under explicit keys (``TimingCache``,
``IndexCache``); docs/detector.md says when they are reused.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import cv2
import numpy as np

# Frames are gain-normalised to a mean of 100 and stored minus this level (smaller float32
# rounding errors; the weighted demeaning removes any constant).
LEVEL = 100.0
NO_SHIFT = np.iinfo(np.int64).min  # "no shifted map frame kept" (see map_stack)
S_MAX = 1.25  # trajectories are followed back to 1.25 windows (bracketing frames)


def shift_sub(src: np.ndarray, fx: float, fy: float, dst: np.ndarray,
              delta: float = 0.0) -> None:
    """dst(x, y) = src(x + fx, y + fy) + delta for 0 <= fx, fy < 1: bilinear, replicated
    border, exact float (a 2x2 cv2.filter2D correlation)."""
    k = np.array([[(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy)],
                  [(1.0 - fx) * fy, fx * fy]], np.float32)
    cv2.filter2D(src, -1, k, dst=dst, anchor=(0, 0), delta=delta,
                 borderType=cv2.BORDER_REPLICATE)


def shift_int(src: np.ndarray, dx: int, dy: int, dst: np.ndarray | None = None) -> np.ndarray:
    """dst[y, x] = src[clip(y + dy, 0, h - 1), clip(x + dx, 0, w - 1)]: a whole-pixel shift
    with replicated border (exact copies)."""
    h, w = src.shape
    x0, x1 = min(max(dx, 0), w - 1), max(min(w + dx, w), 1)
    y0, y1 = min(max(dy, 0), h - 1), max(min(h + dy, h), 1)
    left, top = min(max(-dx, 0), w - 1), min(max(-dy, 0), h - 1)
    right, bottom = w - left - (x1 - x0), h - top - (y1 - y0)
    out = cv2.copyMakeBorder(src[y0:y1, x0:x1], top, bottom, left, right,
                             cv2.BORDER_REPLICATE, dst=dst)
    if dst is not None and out is not dst:     # (OpenCV writes into a matching dst)
        dst[...] = out
    return out


def dft_matrix(m: int, dt: float, decay_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(M x 2F) exponential weighting + weighted demeaning + one-sided real DFT on a uniform
    grid of M samples ``dt`` s apart (cosine columns, then sine), and the F bin freqs (Hz)."""
    nb = m // 2
    age = (m - 1 - np.arange(m)) * dt
    w = np.exp(-age / decay_s)
    w = w / w.sum()
    c = np.diag(w) - np.outer(w, w)                      # (M, M), z = c @ y
    k = np.arange(1, nb + 1)
    ang = 2.0 * np.pi * np.outer(np.arange(m), k) / m     # (M, F)
    scale = np.where(2 * k == m, 1.0, 2.0)               # one-sided amplitude
    dft = np.concatenate([np.cos(ang) * scale, -np.sin(ang) * scale], axis=1)
    return c.T @ dft, k / (m * dt)


#: a grid time this close to a frame, as a fraction of the interval between the frames
#: around it, takes that frame alone (a camera's stamps jitter by a few ms: interpolating
#: would make every grid point read two frames, twice the frames a window gathers)
SNAP_FRACTION = 0.25


def interp_matrix(t_frames: np.ndarray, t_grid: np.ndarray) -> np.ndarray:
    """(M x N) linear interpolation from samples at ``t_frames`` onto ``t_grid`` (s); a grid
    time within ``SNAP_FRACTION`` of the interval from a frame takes that frame alone."""
    n = len(t_frames)
    m = len(t_grid)
    r = np.zeros((m, n))
    if n == 1:
        r[:, 0] = 1.0
        return r
    i = np.clip(np.searchsorted(t_frames, t_grid, side="right") - 1, 0, n - 2)
    span = t_frames[i + 1] - t_frames[i]
    a = np.clip((t_grid - t_frames[i]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    a = np.where(a < SNAP_FRACTION, 0.0, np.where(a > 1 - SNAP_FRACTION, 1.0, a))
    rows = np.arange(m)
    r[rows, i] = 1.0 - a
    r[rows, i + 1] += a
    return r


class Scratch:
    """Named scratch arrays kept between frames (no fresh memory per frame); never part of
    a result."""

    def __init__(self):
        self._a: dict[str, np.ndarray] = {}

    def get(self, name: str, shape: tuple, dtype=np.float32) -> np.ndarray:
        a = self._a.get(name)
        if a is None or a.shape != shape or a.dtype != dtype:
            a = self._a[name] = np.empty(shape, dtype)
        return a


@dataclass(eq=False)
class Timing:
    """Tables of one timing pattern (see ``TimingCache``)."""

    m: int
    dt: float
    decay_s: float
    rel: np.ndarray          # (n,) newest stamp - window stamps (the cache key)
    used: np.ndarray         # indices into the window's frames that the grid uses
    lmat: np.ndarray         # (N, 2F) float32 resampling + weighting + demeaning + DFT
    r: np.ndarray            # (D, N, 2) int trajectory offsets (floor)
    frac: np.ndarray         # (D, N, 2) float32 sub-pixel parts
    wmat: np.ndarray         # (D, 4N, 2F) float32 bilinear taps x lmat
    rel0: np.ndarray         # (D, A, N) flat anchor + trajectory offsets (no ego, unclipped)
    margin: float            # smallest distance of a moving sample position from a whole px
    s_margin: float          # smallest distance (s) of a moving sample's s from its clip bounds


@dataclass(frozen=True, eq=False)
class Samples:
    """The window for the newest frame: grid rate, M grid samples ``dt`` s apart (the frame
    rate divided by ``q``), the F bin ``freqs`` (Hz), the N frames used (their ring
    ``slots`` and stamps ``t_used``), their whole-pixel ego offsets ``de`` (N, 2) relative
    to the newest frame, each frame's trajectory parameter ``s`` (N,) in windows, and the
    largest frame gap (s)."""

    stamp: float
    rate: float
    m: int
    dt: float
    q: int
    freqs: np.ndarray
    timing: Timing
    slots: np.ndarray
    t_used: np.ndarray
    de: np.ndarray
    s: np.ndarray
    gap: float

    @property
    def lmat(self) -> np.ndarray:
        return self.timing.lmat


class TimingCache:
    """``Timing`` tables keyed by the stamps relative to the newest one, M, dt and decay_s,
    compared within the stamps' float resolution (1 ns, or a few ulps of the stamp)."""

    def __init__(self, geo, window_s: float):
        self.geo, self.window_s = geo, window_s
        self.last: Timing | None = None

    def get(self, t_win: np.ndarray, stamp: float, m: int, dt: float, decay_s: float) -> Timing:
        g = self.geo
        rel = stamp - t_win
        tol = 1e-9 + 4.0 * math.ulp(abs(stamp))
        c = self.last
        hit = (c is not None and c.m == m and c.decay_s == decay_s and len(c.rel) == len(rel)
               and abs(c.dt - dt) <= tol and float(np.max(np.abs(c.rel - rel))) <= tol)
        grid = stamp - (m - 1 - np.arange(m)) * dt
        if hit:
            # positions move by at most |disp| * 2 tol / window_s: no floor can change when
            # the cached ones are farther than that from whole pixels
            if c.margin > float(np.abs(g.disp).max(initial=0.0)) * 2.0 * tol / self.window_s \
                    and c.s_margin > 2.0 * tol:
                return c
            used, interp = c.used, None
        else:
            interp = interp_matrix(t_win, grid)
            used = np.flatnonzero(np.abs(interp).sum(axis=0) > 1e-12)  # frames the grid uses
        # the sample positions always from this frame's stamps (floors must match a rebuild)
        s_raw = (stamp - t_win[used]) / self.window_s
        s = np.minimum(np.maximum(s_raw, 0.0), S_MAX)
        pos = g.end_off[:, None, :] - g.disp[:, None, :] * s[None, :, None]   # (D, N, 2)
        r = np.floor(pos).astype(np.int64)
        if hit and np.array_equal(r, c.r):
            return c
        if interp is None:
            interp = interp_matrix(t_win, grid)
        self.last = self._build(interp[:, used], rel, used, pos, s_raw, (m, dt, decay_s))
        return self.last

    def _build(self, interp, rel, used, pos, s_raw, grid: tuple) -> Timing:
        """The tables for sample positions ``pos`` (D, N, 2) at trajectory parameters
        ``s_raw`` (N,), frames ``used`` of the window, on the grid (M, dt, decay_s)."""
        g = self.geo
        m, dt, decay_s = grid
        r = np.floor(pos).astype(np.int64)
        n = len(used)
        frac_dn = (pos - r).astype(np.float32)        # the same for every anchor: bilinear
        spec, _ = dft_matrix(m, dt, decay_s)
        l64 = interp.T @ spec                                            # (N, 2F)
        fx = frac_dn[..., 0].astype(np.float64)
        fy = frac_dn[..., 1].astype(np.float64)
        w4 = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=-1)
        wmat = (w4[:, :, :, None] * l64[None, :, None, :]).reshape(g.num_dirs, 4 * n, -1)
        off = r[..., 1] * g.work_size[0] + r[..., 0]                     # (D, N)
        rel0 = g.anchor_flat.astype(np.intp)[None, :, None] + off[:, None, :]
        # how far the moving sample positions are from whole pixels, and the moving s from
        # its clip bounds (seconds)
        moving = (s_raw != 0.0)[None, :, None] & (g.disp != 0.0)[:, None, :]
        margin = float(np.abs(pos - np.rint(pos))[moving].min(initial=1.0))
        sm = s_raw[s_raw != 0.0]
        s_margin = float(np.minimum(np.abs(sm), np.abs(sm - S_MAX)).min(initial=1.0)) \
            * self.window_s
        return Timing(m=m, dt=dt, decay_s=decay_s, rel=rel, used=used,
                      lmat=l64.astype(np.float32), r=r, frac=frac_dn,
                      wmat=wmat.astype(np.float32), rel0=rel0.astype(np.intp),
                      margin=margin, s_margin=s_margin)


def in_view(geo, r: np.ndarray, de: np.ndarray) -> np.ndarray:
    """(K,) True where every sample of the operator (trajectory offsets ``r`` (D, N, 2),
    ego offsets ``de`` (N, 2)) saw its scene point inside the frame."""
    ww, wh = geo.work_size
    xs = r[..., 0] + de[None, :, 0]
    ys = r[..., 1] + de[None, :, 1]
    gt = geo.per_operator()
    ax, ay = gt["anchor_x"][:, None], gt["anchor_y"][:, None]
    okx = (ax + xs.min(axis=1)[None] >= 0) & (ax + xs.max(axis=1)[None] <= ww - 2)
    oky = (ay + ys.min(axis=1)[None] >= 0) & (ay + ys.max(axis=1)[None] <= wh - 2)
    return (oky[:, None, :] & okx[None, :, :]).reshape(-1)


class IndexCache:
    """Flat ring-buffer indices (D, A, N) of every operator sample and the in-view flags
    (K,), keyed by the ``Timing`` and the ego offsets: while both repeat (a still camera)
    the previous indices only move with the ring slots."""

    def __init__(self, geo):
        self.geo = geo
        self.key = None          # (timing, ego offsets bytes)
        self.base = None
        self.valid = None

    def get(self, tm: Timing, de: np.ndarray, slots: np.ndarray, out: np.ndarray):
        ww, wh = self.geo.work_size
        hw = ww * wh
        base = slots * hw                                                # (N,)
        key = (tm, de.tobytes())
        if self.key is not None and self.key[0] is tm and self.key[1] == key[1]:
            out += (base - self.base)[None, None, :]
        else:
            np.add(tm.rel0, (de[:, 1] * ww + de[:, 0] + base)[None, None, :], out=out)
            np.maximum(out, base[None, None, :], out=out)
            np.minimum(out, (base + (hw - ww - 2))[None, None, :], out=out)
            self.key, self.valid = key, in_view(self.geo, tm.r, de)
        self.base = base
        return out, self.valid


class SampleWindow:
    """Ring buffer of the reduced frames of one geometry (see the module docstring)."""

    def __init__(self, geo, cfg, scratch: Scratch):
        self.geo, self.scratch = geo, scratch
        self.window_s, self.decay_s = cfg.window_s, cfg.decay_s
        self.rate_hz = cfg.analysis_rate_hz
        self.map_scale = cfg.map_scale if cfg.scoring == "map" else 0
        ww, wh = geo.work_size
        norm = cv2.GaussianBlur(np.ones((wh, ww), np.float32), geo.ksize, geo.sigma[0],
                                sigmaY=geo.sigma[1], borderType=cv2.BORDER_CONSTANT)
        self._inv_norm = (1.0 / np.maximum(norm, 1e-6)).astype(np.float32)
        self._store = np.zeros(ww * wh + ww + 1, np.float32)   # the newest frame, zero tail
        self._store_taps = [self._store[o:o + ww * wh].reshape(wh, ww)
                            for o in (0, 1, ww, ww + 1)]
        self._recent = collections.deque(maxlen=8)
        self.q, self._m = 1, None
        self.bootstrapped = False
        self.timings = TimingCache(geo, cfg.window_s)
        self.indices = IndexCache(geo)
        self._alloc(int(math.ceil(cfg.window_s * 1.2 * 15.0)) + 4)

    def _alloc(self, cap: int) -> None:
        ww, wh = self.geo.work_size
        self.cap = cap
        # every pixel's four bilinear taps (flat offsets 0, 1, ww, ww + 1), channel 0 = the
        # frame minus LEVEL
        self._quad = np.zeros((cap, ww * wh, 4), np.float32)
        self.qc = self._quad.view(np.complex128).reshape(-1)
        self.stamps = np.zeros(cap)
        self.egoi = np.zeros((cap, 2), np.int64)
        mw, mh = ww, wh
        for _ in range(max(self.map_scale, 1) - 1):
            mw, mh = (mw + 1) // 2, (mh + 1) // 2
        self.map_size = (mw, mh)
        shape = (cap, mh, mw) if self.map_scale else (cap, 0, 0)
        self.mbuf = np.zeros(shape, np.float32)
        self.megoi = np.zeros((cap, 2), np.int64)
        # each map frame shifted by its whole-pixel ego offset to the newest frame, with it
        self.mshift = np.zeros(shape, np.float32)
        self.mshift_de = np.full((cap, 2), NO_SHIFT, np.int64)
        self.count, self.head = 0, -1

    def _grow(self) -> None:
        order = self.order()
        keep = (self._quad[order], self.stamps[order], self.egoi[order], self.mbuf[order],
                self.megoi[order])
        n = len(order)
        self._alloc(self.cap * 2)
        (self._quad[:n], self.stamps[:n], self.egoi[:n], self.mbuf[:n],
         self.megoi[:n]) = keep
        self.count, self.head = n, n - 1

    def drop_caches(self) -> None:
        """Forget every cached table (results must not change beyond float rounding)."""
        self.timings.last = None
        self.indices.key = None
        self.mshift_de[:] = NO_SHIFT

    def order(self) -> np.ndarray:
        """Ring slots oldest -> newest."""
        n = self.count
        return (self.head - n + 1 + np.arange(n)) % self.cap

    def add(self, red: np.ndarray, stamp: float, ego: np.ndarray) -> tuple[float, float]:
        """Store the reduced float32 frame ``red`` (working size) taken at ``stamp`` (s),
        the camera's accumulated shift being ``ego`` (working px). Returns the fractional
        part of ``ego`` that the stored frame was shifted by."""
        mean = float(red.mean())
        red = red * np.float32(100.0 / mean if mean > 1e-6 else 1.0)
        g = self.geo
        ww, wh = g.work_size
        blur = cv2.GaussianBlur(red, g.ksize, g.sigma[0], sigmaY=g.sigma[1],
                                borderType=cv2.BORDER_CONSTANT)
        blur *= self._inv_norm            # the Gaussian mean over the part inside the image
        self._recent.append(blur)
        q = self.q
        if q > 1 and len(self._recent) >= 2:  # box anti-alias filter before decimation
            blur = sum(list(self._recent)[-q:]) * np.float32(1.0 / min(q, len(self._recent)))
        if self.count == self.cap:
            # keep the oldest frame while the second oldest is still inside the window
            if stamp - self.stamps[self.order()[1]] < self.window_s * 1.2:
                self._grow()
        slot = (self.head + 1) % self.cap
        fl = np.floor(ego)
        fx, fy = ego - fl
        shift_sub(blur, fx, fy, self._store_taps[0], -LEVEL)
        qv = self._quad[slot].reshape(wh, ww, 4)
        out = cv2.merge(self._store_taps, dst=qv)
        if out is not qv:                          # (OpenCV writes into a matching dst)
            qv[...] = out
        if self.map_scale:
            self._add_map_frame(red, ego, slot)
        self.head = slot
        self.count = min(self.count + 1, self.cap)
        self.stamps[slot] = stamp
        self.egoi[slot] = fl.astype(np.int64)
        return float(fx), float(fy)

    def _add_map_frame(self, red: np.ndarray, ego: np.ndarray, slot: int) -> None:
        small = red
        for _ in range(self.map_scale - 1):
            small = cv2.pyrDown(small)
        em = ego / float(2 ** (self.map_scale - 1))
        flm = np.floor(em)
        fmx, fmy = em - flm
        shift_sub(small, fmx, fmy, self.mbuf[slot])
        self.megoi[slot] = flm.astype(np.int64)
        self.mshift_de[slot] = NO_SHIFT

    def _timing_grid(self, t: np.ndarray):
        """(rate, M, grid dt, q): the grid runs at the median frame rate of the last <= 64
        stamps divided by q, the largest integer keeping it >= analysis_rate_hz; M with
        hysteresis (0.75 samples)."""
        iv = sorted((t[1:] - t[:-1])[-63:].tolist())
        h = len(iv) // 2
        dt = iv[h] if len(iv) % 2 else (iv[h - 1] + iv[h]) / 2.0
        rate = 1.0 / dt
        q = max(1, int(rate / self.rate_hz + 0.05))
        if q != self.q:
            self.q, self._m = q, None
        mf = self.window_s * rate / q
        if self._m is None or abs(mf - self._m) > 0.75:
            self._m = max(2, int(round(mf)))
        return rate, self._m, dt * q, q

    def samples(self, stamp: float) -> Samples | None:
        """The window ending at the newest frame ``stamp``; None until the first window is
        full."""
        order = self.order()
        t_all = self.stamps[order]
        if len(t_all) < 2:
            return None
        rate, m, dt, q = self._timing_grid(t_all)
        span = (m - 1) * dt
        if not self.bootstrapped:
            if stamp - t_all[0] < span - 0.5 * dt / q:
                return None
            self.bootstrapped = True
        i0 = max(0, int(np.searchsorted(t_all, stamp - span + 1e-9 * dt, side="right")) - 1)
        t_win = t_all[i0:]
        tm = self.timings.get(t_win, stamp, m, dt, self.decay_s)
        sl = order[i0:][tm.used]
        lim = self.geo.ego_lim
        de = np.minimum(np.maximum(self.egoi[sl] - self.egoi[self.head], -lim), lim)
        tw = t_win[tm.used]
        return Samples(stamp=stamp, rate=float(rate), m=m, dt=dt, q=q,
                       freqs=np.arange(1, m // 2 + 1) / (m * dt), timing=tm, slots=sl,
                       t_used=tw, de=de,
                       s=np.minimum(np.maximum((stamp - tw) / self.window_s, 0.0), S_MAX),
                       gap=float(np.max(np.diff(t_win))) if len(t_win) > 1 else 0.0)

    def operator_spectra(self, smp: Samples, tic) -> dict:
        """Every operator's spectrum: ``ampt`` amplitudes and ``a2t`` energies (F, K),
        ``valid`` (K,) in view, and the stage times ``gather``/``fft`` (s)."""
        g, tm, ws = self.geo, smp.timing, self.scratch
        ta = tic()
        idx, valid = self.indices.get(tm, smp.de, smp.slots,
                                      ws.get("idx", tm.rel0.shape, tm.rel0.dtype))
        nd, na, n = g.num_dirs, len(g.anchors), len(smp.slots)
        nb = len(smp.freqs)
        taps = np.take(self.qc, idx, out=ws.get("taps", idx.shape, np.complex128),
                       mode="clip")                  # (all in range: clip = no buffering)
        taps = taps.view(np.float32).reshape(nd, na, 4 * n)
        tb = tic()
        xd = np.matmul(taps, tm.wmat, out=ws.get("xd", (nd, na, 2 * nb)))   # (D, A, 2F)
        np.multiply(xd, xd, out=xd)                  # re^2 | im^2
        e = np.add(xd[..., :nb], xd[..., nb:], out=ws.get("e", (nd, na, nb)))
        a2t = ws.get("a2t", (nb, nd * na))           # bins x operators, k = a * D + d
        np.copyto(a2t.reshape(nb, na, nd), e.transpose(2, 1, 0))
        ampt = np.sqrt(a2t, out=ws.get("ampt", a2t.shape))
        return {"ampt": ampt, "a2t": a2t, "valid": valid, "gather": tb - ta,
                "fft": tic() - tb}

    def map_stack(self, slots: np.ndarray, lim: int) -> tuple[np.ndarray, np.ndarray]:
        """The map frames of ``slots`` (N,), each shifted by its whole-pixel ego offset to
        the newest frame (clipped to +-``lim`` map px), as rows (N, P); and the offsets
        (N, 2). Shifted copies are kept while their offset stays."""
        mw, mh = self.map_size
        de = np.minimum(np.maximum(self.megoi[slots] - self.megoi[self.head], -lim), lim)
        for i in np.flatnonzero((self.mshift_de[slots] != de).any(axis=1)):
            s, dx, dy = int(slots[i]), int(de[i, 0]), int(de[i, 1])
            if dx or dy:
                shift_int(self.mbuf[s], dx, dy, self.mshift[s])
            else:
                self.mshift[s] = self.mbuf[s]
            self.mshift_de[s] = de[i]
        rows = self.mshift.reshape(self.cap, mh * mw)
        s0 = int(slots[0])
        if int(slots[-1]) - s0 == len(slots) - 1:              # consecutive slots: a view
            return rows[s0:s0 + len(slots)], de
        out = self.scratch.get("stack", (len(slots), mh * mw))
        return np.take(rows, slots, axis=0, out=out, mode="clip"), de
