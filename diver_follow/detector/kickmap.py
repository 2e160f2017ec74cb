"""The dense kick map (``scoring="map"``, the default mode).

Every map pixel (the working image reduced ``map_scale - 1`` times) is a stationary
operator on the ego-aligned frames, with the operators' resampling, weighting and DFT.
Per pixel the energies in the kick bins (band and second harmonic) ``E_kick``, below the
band ``E_low`` and in all bins ``E_all`` are pooled (Gaussian, sigma ``map_pool``); the raw
score is

    frac * sqrt(contrast) * fade,   frac = E_kick / E_all,
    contrast = E_kick / median over the frame of E_kick,
    fade = clip(2 (L - E_low / E_all) / L, 0, 1),   L = map_max_low

(energies with the floor ``min_amplitude^2``). Directional seeds raise it where a target
moves (``Probes.seed_evidence``); it is smoothed over ``map_tau_s`` in scene-fixed
coordinates. Candidates are its local maxima above ``map_threshold`` (``map_hold`` x it next
to the previous frame's detections), each probed for its direction; the probes replace
the nearest free anchor's operators in the result, the candidate's centre is the
kick-energy centroid around the peak and its score the map value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from diver_follow.detector.bands import op_score
from diver_follow.detector.probes import MATCH_FRACTION, PROBE_GRID, Probes, low_fade
from diver_follow.detector.result import Detections, FrameSpectra
from diver_follow.detector.rise import CLUSTER_RADIUS as RISE_RADIUS
from diver_follow.detector.window import shift_int

MAP_BORDER = 2  # kick-map pixels at each image border that never detect


def median(v: np.ndarray) -> float:
    """``float(np.median(v))`` of a 1-D float array (the same partition and mean), NaN if
    any value is NaN, without np.median's per-call overhead."""
    n = v.size
    h = n // 2
    part = np.partition(v, h)
    if np.isnan(part[h:].max()):
        return float("nan")
    if n % 2:
        return float(part[h:h + 1].mean())
    return float(np.array([part[:h].max(), part[h]]).mean())


@dataclass(eq=False)
class MapCues:
    """One frame's map cues (map px): pooled energies, the raw and unfaded scores (0 where
    not scored), and the pixels not scored (``off``)."""

    band: np.ndarray
    low: np.ndarray
    all: np.ndarray
    frac: np.ndarray
    contrast: np.ndarray
    fade: np.ndarray
    raw: np.ndarray
    unfaded: np.ndarray
    off: np.ndarray


class KickMapMode:
    """The kick-map mode on one ``SampleWindow`` (its state: the smoothed map and the
    previous frame's detections)."""

    def __init__(self, cfg, window, keep_maps: bool = False):
        self.cfg, self.win, self.geo = cfg, window, window.geo
        self.keep_maps = keep_maps
        self.f = 2 ** (cfg.map_scale - 1)             # working px per map px
        self.lim = max(1, int(math.ceil(self.geo.ego_lim / self.f)))
        self.ema = self.ema_egoi = None
        self.prev: list = []         # the previous frame's detections (map px)
        self.rise = None             # this frame's rising cluster (source px) or None
        self.seeds: list = []        # this frame's directional seeds (map x, map y, evidence)
        self._view_key = self._view = None

    def drop_caches(self) -> None:
        self._view_key = self._view = None

    def detect(self, fs: FrameSpectra) -> Detections:
        cfg, mt = self.cfg, fs.metrics
        stack, de = self.win.map_stack(fs.samples.slots, self.lim)
        cues = self._cues(stack, de, fs)
        probes = Probes(self.win, cfg, fs.samples, fs.bands, fs.measure)
        self.seeds = []
        if cfg.map_seeds > 0 and fs.resolvable:
            self.seeds = probes.seed_evidence(cues.raw, cues.unfaded, mt["peak"], fs.valid)
            cues.raw[cues.off] = 0.0
        smap = self._smooth(cues.raw, fs)
        det = self._report(fs, op_score(mt["peak"], mt["prom"], cfg.min_prominence))
        if fs.resolvable:
            self._candidates(smap, cues.band, probes, det, np.asarray(fs.frac))
        else:
            self.prev = []
        det.cues = {"peak": det.cues["peak"], "prominence": det.cues["prom"],
                    "similarity": det.similarity, "ratio": det.ratio, "valid": fs.valid,
                    "score": det.score, "map": smap, "map_band": cues.band,
                    "map_low": cues.low, "map_all": cues.all, "map_raw": cues.raw}
        if self.keep_maps:
            det.maps = {k: np.where(cues.off, np.nan, v).astype(np.float32) for k, v in (
                ("kick_fraction", cues.frac), ("contrast", cues.contrast), ("fade", cues.fade))}
            det.maps["score"] = np.where(cues.off, np.nan, smap)
        return det

    @staticmethod
    def _report(fs: FrameSpectra, score: np.ndarray) -> Detections:
        """The operators' own measures as float32 copies (probes replace rows of them)."""
        mt = fs.metrics
        f32 = np.float32
        return Detections(amp=fs.amp, band_energy=mt["band_e"].astype(f32),
                          ratio=mt["ratio"].astype(f32), similarity=mt["sim"].astype(f32),
                          kick_hz=mt["kick"].astype(f32),
                          score=score, candidates=np.zeros(0, np.int32),
                          end_work=fs.end_work.copy(),
                          cues={"peak": mt["peak"].copy(), "prom": mt["prom"].copy()})

    def _energies(self, stack: np.ndarray, fs: FrameSpectra):
        """Pooled per-pixel energies (kick bins, below the band, all), (mh, mw) each."""
        mw, mh = self.win.map_size
        lmat = fs.samples.lmat
        xf = self.win.scratch.get("xf", (lmat.shape[1], mh * mw))
        out = cv2.gemm(lmat, stack, 1.0, None, 0.0, dst=xf, flags=cv2.GEMM_1_T)  # (2F, P)
        if out is not xf:                          # (OpenCV writes into a matching dst)
            xf[...] = out
        nb = lmat.shape[1] // 2
        np.multiply(xf, xf, out=xf)
        a2 = xf[:nb]
        a2 += xf[nb:]                                                         # (F, P)
        # the three planes one above the other, each with its reflected border rows, in
        # one blur (the same sums as blurring each plane with BORDER_REFLECT)
        sig = self.cfg.map_pool
        ks = 2 * int(math.ceil(3 * sig)) + 1
        r = ks // 2 if ks // 2 <= mh else 0          # (0: each plane blurred on its own)
        hp = mh + 2 * r
        tall = self.win.scratch.get("pool", (3 * hp, mw))
        planes = [tall[i * hp + r:i * hp + r + mh] for i in range(3)]
        k0 = fs.bands.first
        np.sum(a2[fs.bands.kick], axis=0, out=planes[0].reshape(-1))
        if k0:
            np.sum(a2[:k0], axis=0, out=planes[1].reshape(-1))
        else:
            planes[1][...] = 0.0
        np.sum(a2, axis=0, out=planes[2].reshape(-1))
        if not r:
            return tuple(cv2.GaussianBlur(e, (ks, ks), sig, borderType=cv2.BORDER_REFLECT)
                         for e in planes)
        for i in range(3):
            top = i * hp
            tall[top:top + r] = tall[top + r:top + 2 * r][::-1]
            tall[top + r + mh:top + hp] = tall[top + mh:top + mh + r][::-1]
        pooled = cv2.GaussianBlur(tall, (ks, ks), sig, borderType=cv2.BORDER_REFLECT)
        return tuple(pooled[i * hp + r:i * hp + r + mh] for i in range(3))

    def _cues(self, stack: np.ndarray, de: np.ndarray, fs: FrameSpectra) -> MapCues:
        cfg = self.cfg
        eb, el, ea = self._energies(stack, fs)
        ok, off, ok_any = self._map_view(de)
        floor = np.float32(cfg.min_amplitude ** 2)
        bg = median(eb[ok]) if ok_any else median(eb.reshape(-1))
        ea_f = ea + floor
        frac = eb / ea_f
        contrast = eb / (bg + floor)
        unfaded = frac * np.sqrt(contrast)
        unfaded[off] = 0.0
        if fs.bands.first and cfg.map_max_low < 1.0:
            fade = low_fade(el / ea_f, cfg.map_max_low)
            raw = unfaded * fade
            raw[off] = 0.0
        else:
            fade = np.ones_like(frac)
            raw = unfaded.copy()
        return MapCues(band=eb, low=el, all=ea, frac=frac, contrast=contrast, fade=fade,
                       raw=raw, unfaded=unfaded, off=off)

    def _map_view(self, de: np.ndarray):
        """(ok, ~ok, ok.any()): ok = the map pixels that saw their scene point inside the
        frame for the whole window (ego offsets ``de`` (N, 2)) and are not at the border."""
        mw, mh = self.win.map_size
        key = (int(de[:, 0].min()), int(de[:, 0].max()), int(de[:, 1].min()),
               int(de[:, 1].max()), mw, mh)
        if self._view_key == key:
            return self._view
        ok = np.ones((mh, mw), bool)
        ok[:, :max(0, -key[0])] = False
        ok[:, mw - max(0, key[1]):] = False
        ok[:max(0, -key[2]), :] = False
        ok[mh - max(0, key[3]):, :] = False
        bm = MAP_BORDER            # the image border: replicated pixels, entering content
        ok[:bm, :] = False
        ok[mh - bm:, :] = False
        ok[:, :bm] = False
        ok[:, mw - bm:] = False
        self._view_key, self._view = key, (ok, ~ok, bool(ok.any()))
        return self._view

    def _smooth(self, raw: np.ndarray, fs: FrameSpectra) -> np.ndarray:
        """Exponential smoothing over map_tau_s in scene-fixed coordinates; moves the
        previous detections with the camera."""
        cfg, lim = self.cfg, self.lim
        egoi = self.win.megoi[self.win.head].copy()
        dtf = fs.frame_dt
        if self.ema is None or not fs.resolvable or cfg.map_tau_s <= 0 or dtf <= 0:
            out = raw
        else:
            d = np.minimum(np.maximum(self.ema_egoi - egoi, -lim), lim)
            prev = shift_int(self.ema, -int(d[0]), -int(d[1])) if d.any() else self.ema
            a = np.float32(1.0 - math.exp(-dtf / cfg.map_tau_s))
            out = prev + a * (raw - prev)
        if self.ema_egoi is not None:
            dx, dy = (int(v) for v in (self.ema_egoi - egoi))
            self.prev = [(px - dx, py - dy) for px, py in self.prev]
        self.ema, self.ema_egoi = out, egoi
        return out

    def _peaks(self, smap: np.ndarray) -> list:
        """Local maxima of ``smap`` above the (hysteresis) threshold, best first, each with
        the nearest anchor not taken by a better one: [(mx, my, wx, wy, anchor)]."""
        cfg, g = self.cfg, self.geo
        mw, mh = self.win.map_size
        ny, nx = g.grid_shape
        rad = max(1, int(round(0.5 * max(mw / nx, mh / ny) * max(cfg.nms_radius, 1))))
        dil = cv2.dilate(smap, np.ones((2 * rad + 1, 2 * rad + 1), np.uint8))
        thr = np.full(smap.shape, np.float32(cfg.map_threshold))
        if self.prev and cfg.map_hold < 1.0:
            r2 = 2 * rad
            held = np.float32(cfg.map_threshold * cfg.map_hold)
            for px, py in self.prev:       # the disc of radius 2 rad around each, clipped
                y0, y1 = max(0, py - r2), min(mh, py + r2 + 1)
                x0, x1 = max(0, px - r2), min(mw, px + r2 + 1)
                if y0 >= y1 or x0 >= x1:
                    continue
                yy, xx = np.ogrid[y0:y1, x0:x1]
                thr[y0:y1, x0:x1][(xx - px) ** 2 + (yy - py) ** 2 <= r2 * r2] = held
        local_max = smap >= dil
        peaks = np.flatnonzero(local_max & (smap >= thr))
        if not len(peaks) and self.rise is not None and not self.prev:
            # nothing detected or held, and rising structure: the lower threshold near it
            # (the cue finds a diver; it never competes with a detection)
            sw, sh = self.geo.src_size
            rx, ry = self.rise[0] * mw / sw, self.rise[1] * mh / sh
            rr = RISE_RADIUS * mw
            yy, xx = np.ogrid[0:mh, 0:mw]
            near = (xx - rx) ** 2 + (yy - ry) ** 2 <= rr * rr
            peaks = np.flatnonzero(local_max & near & (smap >= np.float32(cfg.rise_threshold)))
        peaks = peaks[np.argsort(-smap.reshape(-1)[peaks], kind="stable")]
        used = np.zeros(len(g.anchors), bool)
        chosen = []
        for pidx in peaks[:cfg.max_candidates]:
            my, mx = divmod(int(pidx), mw)
            wx, wy = float(mx) * self.f, float(my) * self.f
            dist = np.where(used, np.inf, np.hypot(g.anchors[:, 0] - wx, g.anchors[:, 1] - wy))
            a = int(np.argmin(dist))
            if not np.isfinite(dist[a]):
                break
            used[a] = True
            chosen.append((mx, my, wx, wy, a))
        return chosen

    def _candidates(self, smap: np.ndarray, band: np.ndarray, probes: Probes,
                    det: Detections, frac: np.ndarray) -> None:
        """Probe each map peak on ``PROBE_GRID`` (in one call), pick its probe (position,
        direction), and write the probes over their anchor's rows of ``det``."""
        chosen = self._peaks(smap)
        self.prev = []
        if not chosen:
            return
        nd, npg, f = self.geo.num_dirs, len(PROBE_GRID[0]), self.f
        ox = np.concatenate([wx + PROBE_GRID[0] * f for _, _, wx, _, _ in chosen])
        oy = np.concatenate([wy + PROBE_GRID[1] * f for _, _, _, wy, _ in chosen])
        allp = probes.probe(ox, oy)
        merit = allp["merit"].reshape(len(chosen), npg * nd)
        centres, cands = {}, []
        for i, (mx, my, _, _, a) in enumerate(chosen):
            q, d = divmod(int(np.argmax(merit[i])), nd)
            j = i * npg + q
            pr = probes.full(allp, slice(j * nd, (j + 1) * nd))
            near = np.flatnonzero(pr["merit"] >= MATCH_FRACTION * pr["merit"][d])
            if len(near) > 1:     # several probes see the kick: which motion carries it
                d = probes.match_direction(mx, my, near, float(pr["kick"][d]), band)
            k = a * nd + d
            self._write_probe(det, a, pr, np.array([ox[j], oy[j]]) + frac)
            det.score[k] = np.float32(smap[my, mx])
            centres[k] = self._centroid(mx, my, band)
            self.prev.append((mx, my))
            cands.append(k)
        det.candidates = np.array(cands, np.int32)
        det.centre = self.geo.to_src(det.end_work)
        for k, (cx, cy) in centres.items():   # the map peak a candidate stands for
            det.centre[k] = self.geo.to_src(np.array([[cx * f, cy * f]], np.float64))[0]

    def _write_probe(self, det: Detections, a: int, pr: dict, pos: np.ndarray) -> None:
        """The D probes ``pr`` stand in for anchor ``a``'s operators, newest at ``pos``."""
        nd = self.geo.num_dirs
        rows = slice(a * nd, (a + 1) * nd)
        det.amp[rows] = pr["amp"]
        for arr, name in ((det.band_energy, "band_e"), (det.ratio, "ratio"),
                          (det.similarity, "sim"), (det.kick_hz, "kick"),
                          (det.cues["peak"], "peak"), (det.cues["prom"], "prom")):
            arr[rows] = pr[name]
        det.score[rows] = pr["op_score"]
        det.end_work[rows] = pos

    def _centroid(self, mx: int, my: int, band: np.ndarray) -> tuple[float, float]:
        """The centroid (map px) of the pooled kick-band energy ``band`` within
        ``map_centroid_radius`` of the map peak (mx, my) (0 = the peak)."""
        r = float(self.cfg.map_centroid_radius)
        if r <= 0.0:
            return float(mx), float(my)
        mh, mw = band.shape
        ir = int(math.ceil(r))
        y0, y1 = max(0, my - ir), min(mh, my + ir + 1)
        x0, x1 = max(0, mx - ir), min(mw, mx + ir + 1)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        w = np.where((xx - mx) ** 2 + (yy - my) ** 2 <= r * r,
                     band[y0:y1, x0:x1].astype(np.float64), 0.0)
        tot = float(w.sum())
        if not tot > 0.0:
            return float(mx), float(my)
        return float((w * xx).sum() / tot), float((w * yy).sum() / tot)
