"""``DirectionalDetector``: one grey frame in, one ``SpectraResult`` out, per frame.

The facade runs the stages in order: reduce the frame (``reduce``) and measure the
camera's shift (``egomotion``), store it in the ``SampleWindow``, step the rising-structure
cue (``rise``, map mode, on the ``Reducer``'s hold image), take every operator's
spectrum, measure it (``bands``), run the configured mode (``KickMapMode`` or
``PaperMode``; both take a ``FrameSpectra`` and return ``Detections``), apply the hold stage
(map mode, on the hold image), and turn the detections into a result in source pixels.
It owns the stages' lifetimes: a change of geometry, window or mode builds them afresh.
"""

from __future__ import annotations

import math
import time
from typing import Sequence

import cv2
import numpy as np

from diver_follow.detector import bands
from diver_follow.detector.config import (RESET_FIELDS, STATUS_NO_CANDIDATE, STATUS_OK,
                                          DetectorConfig)
from diver_follow.detector.egomotion import EXCLUDE_RADIUS, EgoMotion
from diver_follow.detector.hold import HoldStage
from diver_follow.detector.kickmap import KickMapMode
from diver_follow.detector.operators import Direction, build_geometry, direction_set
from diver_follow.detector.paper import PaperMode
from diver_follow.detector.reduce import Reducer
from diver_follow.detector.reference import Reference, ReferenceBins, as_reference
from diver_follow.detector.result import FrameSpectra, SpectraResult
from diver_follow.detector.rise import RiseCue
from diver_follow.detector.window import SampleWindow, Scratch


def unresolvable(cfg, rate: float, m: int, dt: float, nband: int) -> str:
    """Why a window of M grid samples ``dt`` s apart (frames at ``rate`` fps) with
    ``nband`` bins in the kick band cannot resolve the band, or STATUS_OK."""
    nyq = 0.5 / dt
    if nyq < cfg.band_hi_hz:
        return (f"unresolvable: Nyquist {nyq:.2f} Hz (at {rate:.1f} fps) is below the kick "
                f"band top {cfg.band_hi_hz:g} Hz; need >= {2 * cfg.band_hi_hz:g} fps")
    if m < 4:
        return (f"unresolvable: only {m} frames in the {cfg.window_s:g} s window at "
                f"{rate:.1f} fps")
    if nband < cfg.min_band_bins:
        return (f"unresolvable: {m} frames at {rate:.1f} fps give {1 / (m * dt):.2f} Hz "
                f"bins, {nband} in the {cfg.band_lo_hz:g}-{cfg.band_hi_hz:g} Hz band "
                f"(need {cfg.min_band_bins}); lengthen window_s")
    return STATUS_OK


#: the smallest image side the detector takes (px)
MIN_SIDE = 8


def checked_frame(luminance) -> np.ndarray:
    """An HxW (or HxWx1) uint8/float luminance as 2-D uint8 or float32; ValueError else."""
    img = np.asarray(luminance)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim != 2 or img.shape[0] < MIN_SIDE or img.shape[1] < MIN_SIDE:
        raise ValueError(f"luminance must be an HxW image (at least {MIN_SIDE}x{MIN_SIDE}), "
                         f"got shape {img.shape}")
    if img.dtype != np.uint8 and img.dtype != np.float32:
        img = img.astype(np.float32)
    return img


class DirectionalDetector:
    """Sliding-window directional Fourier detector (see the module docstring).

    ``timing`` holds the last frame's stage times (s), ``last_status`` its status,
    ``last_metrics`` the mode's per-operator cues (and, in map mode, its maps), and
    ``keep_maps = True`` makes map-mode results carry ``SpectraResult.maps``.
    """

    def __init__(self, cfg: DetectorConfig | None = None, reference=None):
        self.cfg = cfg if cfg is not None else DetectorConfig()
        self.cfg.check()
        self._reference: Reference | None = as_reference(reference)
        self._ref_bins = ReferenceBins()
        self._bands = bands.BandCache()
        self._geo = None
        self._reducer: Reducer | None = None
        self.timing: dict[str, float] = {}
        self.keep_maps = False
        self.duplicate_frames = 0   # frames repeating the previous stamp, not used
        self.reset()

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget all frames (bootstrap again); keeps config, reference and geometry."""
        self._egom = EgoMotion(self.cfg.ego_method, self.cfg.ego_min_response)
        self._ego = np.zeros(2)
        self._ego_exclude: list = []
        self._last_stamp = None
        self._window = self._mode = self._hold = self._rise = None
        self.last_status = "bootstrapping"
        self.last_metrics: dict[str, np.ndarray] = {}
        if self._geo is not None:
            self._build_stages()

    def _build_stages(self) -> None:
        cfg, g = self.cfg, self._geo
        self._window = SampleWindow(g, cfg, Scratch())
        if cfg.scoring == "map":
            self._mode = KickMapMode(cfg, self._window, self.keep_maps)
            self._hold = HoldStage(g, cfg.hold_max_s, cfg.hold_confirm)
            self._rise = RiseCue()
        else:
            self._mode, self._hold, self._rise = PaperMode(cfg, g), None, None

    def set_config(self, cfg: DetectorConfig) -> None:
        """Swap the config; a change of geometry, window or mode resets, thresholds do
        not."""
        cfg.check()
        old, self.cfg = self.cfg, cfg
        if any(getattr(old, f) != getattr(cfg, f) for f in RESET_FIELDS):
            self._geo = None
            self.reset()
            return
        for stage in (self._window, self._mode):
            if stage is not None:
                stage.cfg = cfg
        if self._window is not None:
            self._window.decay_s = cfg.decay_s
        if isinstance(self._mode, PaperMode):
            self._mode.persistence.min_s = cfg.min_persistence_s if cfg.layout == "grid" else 0.0

    def set_reference(self, reference) -> None:
        """Reference spectrum: a ``Reference``, a (freqs, amplitude) pair, or None (a
        synthetic kick spectrum across the band, computed for the current window)."""
        self._reference = as_reference(reference)
        self._ref_bins.clear()

    @property
    def reference(self) -> Reference | None:
        return self._reference

    def directions(self) -> list[Direction]:
        """The D direction shapes (names, unit velocities, start/end as image fractions)."""
        size = self._geo.src_size if self._geo is not None else (768, 576)
        return direction_set(self.cfg, *size)

    def operators(self) -> dict[str, np.ndarray] | None:
        """Current per-operator geometry in source px (None before the first frame):
        ``start``/``end`` over a full window, ``direction``, ``velocity``, ``anchor``."""
        g = self._geo
        if g is None:
            return None
        t = g.per_operator()
        return {"start": g.to_src(t["end"] - t["disp"]), "end": g.to_src(t["end"]),
                "direction": t["direction"].copy(), "velocity": t["velocity"].copy(),
                "anchor": np.repeat(np.arange(len(g.anchors), dtype=np.int32), g.num_dirs)}

    def drop_caches(self) -> None:
        """Forget every table cached between frames (the next result must not change
        beyond float rounding)."""
        self._bands.clear()
        self._ref_bins.clear()
        if self._window is not None:
            self._window.drop_caches()
        if isinstance(self._mode, KickMapMode):
            self._mode.drop_caches()

    # ------------------------------------------------------------------ per frame
    def process(self, luminance: np.ndarray, stamp: float) -> SpectraResult | None:
        """Add one frame (HxW uint8/float luminance, stamp in s). None while bootstrapping
        (and for a frame repeating the previous stamp, counted in ``duplicate_frames``),
        else this frame's result."""
        tic = time.perf_counter
        t0 = tic()
        img = checked_frame(luminance)
        stamp = float(stamp)
        if not math.isfinite(stamp):
            raise ValueError(f"stamp must be finite, got {stamp!r}")
        if not self._accept(img, stamp):
            return None
        cfg = self.cfg
        t1 = tic()
        holding = self._hold is not None and cfg.hold_max_s > 0
        rising = self._rise is not None and cfg.rise_threshold < cfg.map_threshold
        red, small, hold_scale = self._reducer.reduce(img, hold=holding or rising)
        shift = (0.0, 0.0)             # the scene's shift since the last frame, working px
        if cfg.ego_motion:             # on the half-size reduced image (shift x2)
            self._egom.min_response = cfg.ego_min_response
            d = self._egom.update(cv2.pyrDown(red), self._ego_exclude)
            if d is not None:
                shift = (2.0 * d[0], 2.0 * d[1])
                self._ego += shift
        frac = self._window.add(red, stamp, self._ego)
        frame_dt = stamp - self._last_stamp if self._last_stamp is not None else 0.0
        self._last_stamp = stamp
        t2 = tic()
        if rising:                     # stepped every frame: it keeps a second of history
            g = self._geo
            found = self._rise.step(small, stamp, hold_scale,
                                    (shift[0] * g.src_size[0] / g.work_size[0],
                                     shift[1] * g.src_size[1] / g.work_size[1]))
            # used only while nothing is held (the map's own rule: nothing detected)
            self._mode.rise = None if holding and self._hold.hold.active else found
        elif self._rise is not None:
            self._rise.reset()
            self._mode.rise = None
        t2r = tic()
        res, det, stages = self._analyse(stamp, frac, frame_dt, tic)
        t3 = tic()
        if res is not None and holding:
            self._hold.apply(small, hold_scale, res, det.cues.get("map"), cfg.hold_max_s,
                             cfg.hold_confirm)
        t4 = tic()
        self._ego_exclude = self._exclusions(res, img.shape)
        self.timing = {"convert": t1 - t0, "reduce": t2 - t1, "rise": t2r - t2, **stages,
                       "hold": t4 - t3,
                       "total": tic() - t0}
        return res

    def _accept(self, img: np.ndarray, stamp: float) -> bool:
        """(Re)build the stages for a new image size; reset on time going back or a gap
        over a window; False for a duplicate stamp."""
        h, w = img.shape
        if self._geo is None or self._geo.src_size != (w, h):
            self._geo = build_geometry(self.cfg, w, h)
            self._reducer = Reducer(self._geo.src_size, self._geo.work_size)
            self.reset()
        elif self._last_stamp is not None:
            if stamp < self._last_stamp:          # bag loop / clock jump back
                self.reset()
            elif stamp == self._last_stamp:       # duplicate frame
                self.duplicate_frames += 1
                return False
            elif stamp - self._last_stamp > self.cfg.window_s:  # nothing to interpolate
                self.reset()
        return True

    def _exclusions(self, res, shape) -> list:
        """(x, y, r) in half-size working px around this frame's detections: what kicks
        there must not count as the camera's motion (ego_method lk)."""
        cfg = self.cfg
        if res is None or not cfg.ego_motion or cfg.ego_method == "pc":
            return []
        h, w = shape
        ww, wh = self._geo.work_size
        return [(x * 0.5 * ww / w, y * 0.5 * wh / h, EXCLUDE_RADIUS * 0.5 * ww)
                for x, y in res.centre[res.candidates]]

    def _status(self, smp) -> tuple[str, object]:
        cfg = self.cfg
        bt = self._bands.get(cfg, smp.freqs)
        status = unresolvable(cfg, smp.rate, smp.m, smp.dt, bt.nband)
        if status == STATUS_OK:
            max_gap = max(3.0 * smp.dt / smp.q, 0.35 * cfg.window_s)
            if smp.gap > max_gap:
                status = f"frame gap of {smp.gap:.2f} s in the window (limit {max_gap:.2f} s)"
        return status, bt

    def _analyse(self, stamp: float, frac: tuple, frame_dt: float, tic):
        """(result, the mode's Detections, stage times) of the newest frame (taken
        ``frame_dt`` s after the previous one, stored shifted by ``frac``); (None, None, {})
        while bootstrapping."""
        cfg, g = self.cfg, self._geo
        smp = self._window.samples(stamp)
        if smp is None:
            return None, None, {}
        spec = self._window.operator_spectra(smp, tic)
        tc = tic()
        status, bt = self._status(smp)
        ref = self._ref_bins.get(self._reference, cfg, smp.freqs, smp.m, smp.dt)

        def measure(ampt, a2t):
            return bands.metrics(ampt, a2t, smp.freqs, bt, ref)

        gt = g.per_operator()
        fs = FrameSpectra(samples=smp, amp=np.ascontiguousarray(spec["ampt"].T),
                          metrics=measure(spec["ampt"], spec["a2t"]), valid=spec["valid"],
                          bands=bt, end_work=gt["end"] + np.asarray(frac), frac=frac,
                          resolvable=status == STATUS_OK, frame_dt=frame_dt,
                          measure=measure)
        if isinstance(self._mode, KickMapMode):
            self._mode.keep_maps = self.keep_maps
        det = self._mode.detect(fs)
        if status == STATUS_OK and len(det.candidates) == 0:
            status = STATUS_NO_CANDIDATE
        self.last_status = status
        self.last_metrics = det.cues
        span = (smp.m - 1) * smp.dt
        start_w = det.end_work - gt["disp"] * min(max(span / cfg.window_s, 0.0), 1.0)
        end_s = g.to_src(det.end_work)
        res = SpectraResult(
            stamp=stamp, image_size=g.src_size, freqs=smp.freqs.astype(np.float32),
            start=g.to_src(start_w), end=end_s,
            centre=det.centre if det.centre is not None else end_s.copy(),
            direction=gt["direction"].copy(), velocity=gt["velocity"].copy(),
            amplitude=det.amp, band_energy=det.band_energy, ratio=det.ratio,
            similarity=det.similarity, kick_hz=det.kick_hz, score=det.score,
            candidates=det.candidates, frame_rate=smp.rate, status=status, maps=det.maps)
        return res, det, {"gather": spec["gather"], "fft": spec["fft"], "score": tic() - tc}


def build_reference(frames: Sequence[np.ndarray], stamps: Sequence[float], roi,
                    cfg: DetectorConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mean amplitude spectrum of the stationary (toward/away) operator over an ROI.

    ``roi`` = (x, y, w, h) in source px. Operators whose newest centre lies in the ROI are
    averaged (the nearest one if none does), over every frame after the bootstrap.
    Returns (freqs, amplitude) on the bins of the first result.
    """
    cfg = cfg if cfg is not None else DetectorConfig()
    x0, y0, rw, rh = (float(v) for v in roi)
    if rw <= 0 or rh <= 0:
        raise ValueError(f"roi: width and height must be positive, got {roi!r}")
    det = DirectionalDetector(cfg)
    still = det.cfg.num_directions - 1
    freqs_out, acc, count = None, None, 0
    for img, t in zip(frames, stamps):
        r = det.process(img, t)
        if r is None or r.status.startswith("unresolvable"):
            continue
        ops = np.flatnonzero(r.direction == still)
        c = r.centre[ops]
        inside = ops[(c[:, 0] >= x0) & (c[:, 0] <= x0 + rw) & (c[:, 1] >= y0)
                     & (c[:, 1] <= y0 + rh)]
        if len(inside) == 0:
            d = np.hypot(c[:, 0] - (x0 + rw / 2), c[:, 1] - (y0 + rh / 2))
            inside = ops[[int(np.argmin(d))]]
        spec = r.amplitude[inside].astype(np.float64).mean(axis=0)
        if freqs_out is None:
            freqs_out = r.freqs.astype(np.float64)
            acc = np.zeros_like(freqs_out)
        acc += np.interp(freqs_out, r.freqs, spec, right=0.0)
        count += 1
    if count == 0:
        raise ValueError("build_reference: no result (too few frames for one window, or the "
                         "frame rate cannot resolve the band)")
    return freqs_out, acc / count
