"""``DiverTracker``: one diver's image position from ranked detector candidates, frame by
frame (stamp checks, predict, gate and update, lifecycle, hand-over)."""

from __future__ import annotations

import copy
import math

import numpy as np

from ..stamps import StampGuard
from ..types import LOST, SEARCHING, TRACKING
from . import gating, tracklets, ukf
from .config import TrackerConfig
from .estimate import Candidate, TrackEstimate
from .motion import DiverMotionModel
from .signature import Signature
from .track import (Track, absorb, lifecycle_event, new_track, note_evidence, restart_at,
                    state_at)
from .tracklets import Tracklet

MAX_WARNINGS = 100
MAX_COORD_PX = float(1 << 20)   # no image is wider (wire.MAX_IMAGE_SIDE)

_STAT_KEYS = ("frames", "updates", "gated_out", "signature_rejected", "invalid_candidates",
              "empty_frames", "acquisitions", "reacquisitions", "lost_events", "forgotten",
              "tentative_dropped", "resets", "gaps", "duplicate_stamps", "stale_frames",
              "switches", "stamp_outliers", "stamp_jumps", "filter_failures")
_NAN2 = ((math.nan, math.nan), (math.nan, math.nan))


class DiverTracker:
    """Track one diver's image position from ranked detector candidates.

    ``step(stamp, candidates, image_size)`` once per detector frame (stamp in s, centres
    in px, size (w, h) px) returns the :class:`TrackEstimate` at ``stamp``;
    ``predict_to(stamp)`` is a look-ahead for a timer between frames, on a copy: the
    filter stays at the last frame's time, so a later frame stamped before the timer does
    not look like a jump back. ``warnings`` collects messages for the caller to log
    (``drain_warnings()``); ``last_nis`` is the normalised innovation squared of the last
    update (NaN if none); ``last_reset_reason`` the reason of the last reset.

    ``stats`` counts: frames, updates (gated measurements used), gated_out,
    signature_rejected (inside the gate but unlike a mature signature),
    invalid_candidates (non-finite, or a centre more than an image size outside the
    image), empty_frames, acquisitions (tracks confirmed), reacquisitions (lost ->
    tracking), lost_events, forgotten, tentative_dropped, resets, gaps (dt >
    lost_timeout), duplicate_stamps (frames stamped at the filter's own time: a frame sent
    again, not used), stale_frames, switches (hand-overs), stamp_outliers (lone
    frames with an outlier stamp, dropped), stamp_jumps (sustained jumps, each a reset),
    filter_failures (numerical failures of the UKF, each a reset).

    Lifecycle, with t = time since the last gated measurement: "searching" (no track, or
    a tentative one with fewer than ``confirm_hits`` hits; restarted on the best
    candidate when nothing passes its gate, dropped after ``predict_timeout`` without
    candidates) -> "tracking" (t <= ``lost_timeout``; the mean is predicted for
    ``predict_timeout``, then held) -> "lost" (t > ``lost_timeout``; a gated candidate,
    or one outside the gate matching the signature, brings it back) -> "searching" (t >
    ``forget_timeout``). A confirmed track hands over to another diver's tracklet by
    :func:`tracklets.handover_target`.

    Stamps are checked by :class:`diver_follow.stamps.StampGuard` (``max_forward`` = 2 x
    ``forget_timeout``, ``back_tolerance`` = ``stale_tolerance_s``): dt = 0 updates
    without predicting; a stale or lone outlier frame is dropped and counted; a confirmed
    jump resets the track.
    """

    def __init__(self, cfg: TrackerConfig | None = None,
                 image_size: tuple[float, float] | None = None) -> None:
        self.cfg = cfg if cfg is not None else TrackerConfig.from_values()
        self.model = DiverMotionModel(self.cfg)
        self.stats: dict[str, int] = {k: 0 for k in _STAT_KEYS}
        self.warnings: list[str] = []
        self.last_reset_reason = ""
        self.last_nis = math.nan
        self._track: Track | None = None
        self._t: float | None = None
        self._stamps = StampGuard(2.0 * self.cfg.forget_timeout, self.cfg.stale_tolerance_s)
        self._measured = False  # whether the last frame was corrected by a measurement
        self._others: list[Tracklet] = []   # tracklets of the candidates the track leaves
        self._claimed: set[int] = set()      # ids of this frame's candidates in the gate
        self._set_image_size(image_size)

    # --- public API --------------------------------------------------------------------
    @property
    def state(self) -> str:
        """"searching", "tracking" or "lost" at the filter's time."""
        tr = self._track
        if tr is None or not tr.confirmed:
            return SEARCHING
        return LOST if tr.lost else TRACKING

    @property
    def time(self) -> float | None:
        """Stamp the filter is at (the last frame's), None before the first frame."""
        return self._t

    def set_config(self, cfg: TrackerConfig) -> None:
        """Swap the settings; a change of ``state_model`` restarts the track."""
        cfg.check()
        old = self.cfg
        self.cfg = cfg
        self.model.cfg = cfg
        if cfg.state_model != old.state_model and self._track is not None:
            self.reset(f"state_model changed {old.state_model} -> {cfg.state_model}")
        elif self._track is not None:
            ukf.set_points(self._track.ukf, cfg)

    def reset(self, reason: str) -> None:
        """Drop the track and its signature; ``reason`` goes to ``warnings``."""
        self._track = None
        self._others = []
        self.stats["resets"] += 1
        self.last_reset_reason = reason
        self._warn(f"tracker reset: {reason}")

    def drain_warnings(self) -> list[str]:
        """Return the pending warnings and clear them (the node logs them)."""
        out, self.warnings = self.warnings, []
        return out

    def step(self, stamp: float, candidates, image_size=None) -> TrackEstimate:
        """One detector frame: predict to ``stamp``, gate and update, run the lifecycle."""
        self.stats["frames"] += 1
        self._set_image_size(image_size)
        stamp = float(stamp)
        if not math.isfinite(stamp):
            self._warn(f"frame with a non-finite stamp {stamp!r} ignored")
            return self._estimate(self._t if self._t is not None else math.nan,
                                  self._measured)
        cands = self._valid(candidates)
        if not cands:
            self.stats["empty_frames"] += 1
        accepted, dt = self._accept_stamp(stamp)
        if not accepted:
            return self._estimate(self._t, self._measured)
        if dt == 0.0:
            # The frame of the filter's own time again (a re-sent message): it holds no
            # new measurement. Used, it would count as a new hit (three copies of one
            # false detection confirmed a track) and shrink the covariance on one datum.
            self.stats["duplicate_stamps"] += 1
            return self._estimate(self._t, self._measured)
        self._claimed = set()
        tr = self._advance(dt, stamp)
        measured = self._measure(tr, cands, stamp)
        if self._follow_others(cands, stamp):
            measured = True
        self._measured = measured
        return self._estimate(stamp, measured)

    def predict_to(self, stamp: float) -> TrackEstimate:
        """Estimate at ``stamp`` (s) without a frame; the filter itself is not advanced."""
        stamp = float(stamp)
        tr = self._track
        if not math.isfinite(stamp):
            return self._estimate(self._t if self._t is not None else stamp,
                                  self._measured)
        if tr is None:
            return self._estimate(stamp if self._t is None else max(stamp, self._t), False)
        if stamp <= self._t:  # nothing to predict: the estimate at the filter's time
            return self._estimate(self._t, self._measured)
        look = copy.copy(tr)
        look.ukf = copy.copy(tr.ukf)  # predict() writes sigmas_f in place: give it its own
        look.ukf.sigmas_f = tr.ukf.sigmas_f.copy()
        try:
            self._predict(look, stamp - self._t, stamp)
            ukf.check(look.ukf)
        except (*ukf.FILTER_ERRORS, ukf.FilterFailure):
            look = tr
        tsu = stamp - tr.t_update
        return self._make_estimate(look, stamp, state_at(look, tsu, self.cfg), False, tsu)

    # --- one frame ---------------------------------------------------------------------
    def _accept_stamp(self, stamp: float) -> tuple[bool, float | None]:
        """Apply the stamp rule: (whether the frame is used, dt (s) from the filter's
        time, None for a first frame or after a jump's reset)."""
        verdict = self._guard_stamp(stamp)
        if verdict == "stale":
            self.stats["stale_frames"] += 1
            return False, None
        if verdict == "outlier":
            self.stats["stamp_outliers"] += 1
            self._warn(f"frame stamped {stamp:.3f} s dropped: {stamp - self._t:+.3f} s "
                       "from the stream (a lone outlier stamp)")
            return False, None
        dt = None if self._t is None else stamp - self._t
        if verdict == "jump":
            self.stats["stamp_jumps"] += 1
            self.reset(f"time jumped {'back' if dt < 0 else 'forward'} by {abs(dt):.3f} s "
                       f"for {self._stamps.confirm} frames (bag loop?)")
            dt = None
        if dt is not None and dt > self.cfg.lost_timeout:
            self.stats["gaps"] += 1
        return True, dt

    def _guard_stamp(self, stamp: float) -> str:
        """The shared stamp rule (``stamps.StampGuard``) with this config's tolerances."""
        g = self._stamps
        g.max_forward = 2.0 * self.cfg.forget_timeout
        g.back_tolerance = self.cfg.stale_tolerance_s
        if self._t is None:
            g.reset()
        return g.check(stamp)

    def _advance(self, dt: float | None, stamp: float) -> Track | None:
        """Predict the track ``dt`` s to ``stamp`` and run its lifecycle; the filter's time
        becomes ``stamp``. Returns the track (None if there is none any more)."""
        tr = self._track
        if tr is not None and dt is not None:
            if dt > 0.0:
                if not self._guard(self._predict, tr, dt, stamp):
                    tr = None
        self._t = stamp
        if tr is None:
            return None
        event = lifecycle_event(tr, stamp, self.cfg)
        if event == "forgotten":
            self._track = None
            self.stats["forgotten"] += 1
            return None
        if event == LOST:
            self.stats["lost_events"] += 1
        return tr

    def _measure(self, tr: Track | None, cands: list[Candidate], stamp: float) -> bool:
        """Start, update or restart the track on this frame's candidates; True when a
        measurement corrected it."""
        if tr is None:
            self._start(cands, stamp)
            return self._track is not None
        measured = self._associate(tr, cands, stamp)
        if self._track is not None and self.state == SEARCHING and not measured:
            if cands:
                self._start(cands, stamp)
                return True
            if stamp - tr.t_update > self.cfg.predict_timeout:
                self._track = None
                self.stats["tentative_dropped"] += 1
        return measured

    def _start(self, cands: list[Candidate], stamp: float) -> None:
        """New tentative track at the highest-score candidate (the paper's initial guess)."""
        if not cands:
            return
        best = max(cands, key=lambda c: float(c.score))
        self._track = new_track(ukf.new_ukf(self.cfg, self.model, best), best, stamp,
                                self.cfg)
        if self._track.confirmed:
            self.stats["acquisitions"] += 1

    # --- filter steps --------------------------------------------------------------------
    def _predict(self, tr: Track, dt: float, stamp: float) -> None:
        horizon = tr.t_update + self.cfg.predict_timeout
        drift_dt = max(0.0, min(stamp, horizon) - (stamp - dt))
        ukf.predict(tr.ukf, self.model, dt, drift_dt, tr.heading, tr.u, tr.u_cov)

    def _guard(self, fn, tr: Track, *args) -> bool:
        """Run a filter step; on a numerical failure reset the track and warn."""
        try:
            fn(tr, *args)
            ukf.check(tr.ukf)
            return True
        except (*ukf.FILTER_ERRORS, ukf.FilterFailure) as exc:
            self.stats["filter_failures"] += 1
            self.reset(f"numerical failure in the UKF ({type(exc).__name__}: {exc})")
            return False

    def _associate(self, tr: Track, cands: list[Candidate], stamp: float) -> bool:
        """Gate and select (:func:`gating.select`), then update or re-acquire."""
        if not cands:
            return False
        sel = gating.select(tr, cands, self.cfg)
        self._claimed = sel.claimed
        self.stats["gated_out"] += sel.gated_out
        self.stats["signature_rejected"] += sel.signature_rejected
        if sel.best is not None:
            c, R, sim = sel.best
            was_lost = tr.lost
            if not self._guard(self._update, tr, c, R, stamp, sim):
                return False
            if was_lost:
                self.stats["reacquisitions"] += 1
            return True
        if sel.reacquire is not None:
            self._reinit(tr, sel.reacquire, stamp)
            return True
        return False

    def _update(self, tr: Track, c: Candidate, R: np.ndarray, stamp: float,
                sim: float = math.nan) -> None:
        self.last_nis = ukf.update(tr.ukf, c, R)
        self.stats["updates"] += 1
        if absorb(tr, c, stamp, sim, self.cfg):
            self.stats["acquisitions"] += 1

    def _reinit(self, tr: Track, c: Candidate, stamp: float) -> None:
        """Re-acquire a lost track at a signature-matched candidate outside the gate."""
        restart_at(tr, ukf.new_ukf(self.cfg, self.model, c), c, stamp)
        tr.u = np.zeros(2)
        tr.signature.update(c, self.cfg.signature_alpha)
        self.last_nis = math.nan
        self.stats["reacquisitions"] += 1

    # --- other divers --------------------------------------------------------------------
    def _follow_others(self, cands: list[Candidate], stamp: float) -> bool:
        """Update the tracklets of the candidates a confirmed track leaves (not claimed by
        its gate, and not next to it after a measurement) and hand the track over when
        :func:`tracklets.handover_target` says so. True when the track switched."""
        cfg = self.cfg
        tr = self._track
        if tr is None or not tr.confirmed or cfg.switch_after_s <= 0.0:
            self._others = []
            return False
        measured = tr.t_update == stamp
        if measured:
            note_evidence(tr, stamp, cfg)
        free = [c for c in cands if id(c) not in self._claimed
                and not (measured and gating.near_track(tr, c, cfg))]
        self._others = tracklets.observe(self._others, free, stamp, cfg)
        o = tracklets.handover_target(self._others, tr, stamp, cfg)
        if o is None:
            return False
        self._switch(tr, o, stamp)
        return True

    def _switch(self, tr: Track, o: Tracklet, stamp: float) -> None:
        """Hand the track over to tracklet ``o``: new filter, velocity and signature from
        the tracklet (the old diver's signature no longer applies)."""
        c = o.last
        restart_at(tr, ukf.new_ukf(self.cfg, self.model, c), c, stamp)
        tr.u = np.array([o.vx, o.vy])
        tr.u_cov = np.zeros((2, 2))
        tr.w_cov = np.zeros((2, 2))
        tr.signature = Signature()
        tr.signature.update(c, self.cfg.signature_alpha)
        tr.evidence, tr.t_evidence, tr.t_good = o.evidence, stamp, stamp
        self._others = [q for q in self._others if q is not o]
        self.last_nis = math.nan
        self.stats["switches"] += 1

    # --- input and output ----------------------------------------------------------------
    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        del self.warnings[:-MAX_WARNINGS]  # bounded if nobody drains them

    def _set_image_size(self, image_size) -> None:
        if image_size is None:
            return
        w, h = float(image_size[0]), float(image_size[1])
        if w > 0 and h > 0 and math.isfinite(w) and math.isfinite(h):
            self.model.image_size = (w, h)

    def _valid(self, candidates) -> list[Candidate]:
        """The usable candidates (finite centre and score, :meth:`_in_image`); the rest
        are counted in ``invalid_candidates``."""
        out = []
        for c in candidates or ():
            try:
                x, y = float(c.x), float(c.y)
                ok = (math.isfinite(x) and math.isfinite(y) and math.isfinite(float(c.score))
                      and self._in_image(x, y))
            except (TypeError, ValueError, AttributeError):
                ok = False
            if ok:
                out.append(c)
            else:
                self.stats["invalid_candidates"] += 1
        return out

    def _in_image(self, x: float, y: float) -> bool:
        """Inside the image, with a margin of one image size (or within +-MAX_COORD_PX
        before the size is known): a centre further out is garbage, and under a huge mean
        the filter's sigma-point spread vanishes (a singular covariance)."""
        size = self.model.image_size
        if size is None:
            return abs(x) <= MAX_COORD_PX and abs(y) <= MAX_COORD_PX
        w, h = size
        return -w <= x <= 2.0 * w and -h <= y <= 2.0 * h

    def _estimate(self, stamp: float, measured: bool) -> TrackEstimate:
        tr = self._track
        tsu = (stamp - tr.t_update) if tr is not None else math.nan
        return self._make_estimate(tr, stamp, self.state, measured, tsu)

    def _make_estimate(self, tr: Track | None, stamp: float, state: str, measured: bool,
                       tsu: float) -> TrackEstimate:
        if tr is None or state == SEARCHING:
            return TrackEstimate(stamp=stamp, state=SEARCHING, x=math.nan, y=math.nan,
                                 cov=np.array(_NAN2), confidence=0.0, kick_hz=math.nan,
                                 direction=-1, velocity=(math.nan, math.nan),
                                 coasting=False, time_since_update=math.nan)
        x = tr.ukf.x
        cov = tr.ukf.P[:2, :2].copy()
        conf = ukf.confidence(cov, self.cfg.meas_noise_px)
        vel = tr.u if x.shape[0] == 2 else x[2:]
        return TrackEstimate(stamp=stamp, state=state, x=float(x[0]), y=float(x[1]), cov=cov,
                             confidence=float(conf), kick_hz=float(tr.signature.kick_hz),
                             direction=tr.direction, velocity=(float(vel[0]), float(vel[1])),
                             coasting=not measured, time_since_update=float(tsu))
