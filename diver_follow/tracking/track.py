"""One diver's track: its filter and the inputs the motion model needs (smoothed heading
and velocity), its signature and evidence, and the lifecycle rules on the time since the
last gated measurement. Times are stamps (s), positions px."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import UnscentedKalmanFilter

from ..types import LOST, SEARCHING, TRACKING
from .config import TrackerConfig
from .estimate import Candidate
from .signature import Signature


@dataclass
class Track:
    """A track's filter and bookkeeping. ``heading``: smoothed unit image-motion vector of
    the measured candidates (|h| <= 1); ``u``: smoothed posterior velocity (px/s) with
    ``u_cov`` the covariance of that EMA and ``w_cov`` of its raw samples; ``evidence``:
    EMA (time constant ``switch_after_s``) of the measured scores; ``t_good``: the last
    measurement scoring at least half the evidence."""

    ukf: UnscentedKalmanFilter
    t_update: float
    heading: np.ndarray
    t_heading: float
    u: np.ndarray = field(default_factory=lambda: np.zeros(2))
    u_cov: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    w_cov: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    last_post: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    hits: int = 1
    confirmed: bool = False
    lost: bool = False
    direction: int = -1
    signature: Signature = field(default_factory=Signature)
    evidence: float = 0.0
    t_evidence: float = math.nan
    last_score: float = 0.0
    t_good: float = math.nan


def unit_velocity(c: Candidate) -> np.ndarray:
    """Candidate ``c``'s image-motion vector, scaled to length <= 1; (0, 0) if unusable."""
    try:
        v = np.asarray(c.velocity, dtype=float).ravel()[:2]
    except (TypeError, ValueError):
        return np.zeros(2)
    if v.shape != (2,) or not np.all(np.isfinite(v)):
        return np.zeros(2)
    n = float(np.hypot(v[0], v[1]))
    return v / n if n > 1.0 else v


def new_track(ukf: UnscentedKalmanFilter, c: Candidate, stamp: float,
              cfg: TrackerConfig) -> Track:
    """A tentative track at candidate ``c`` (confirmed at once when ``confirm_hits`` <= 1)."""
    tr = Track(ukf=ukf, t_update=stamp, heading=unit_velocity(c), t_heading=stamp,
               direction=int(c.direction))
    tr.last_post = tr.ukf.x[:2].copy()
    tr.last_score = float(c.score)
    tr.signature.update(c, cfg.signature_alpha)
    tr.confirmed = cfg.confirm_hits <= 1
    return tr


def absorb(tr: Track, c: Candidate, stamp: float, sim: float, cfg: TrackerConfig) -> bool:
    """Bookkeeping after the filter took candidate ``c`` at ``stamp`` (signature
    similarity ``sim``, NaN unknown): velocity, heading, signature, hits. Returns True
    when this measurement confirmed the track."""
    gap = stamp - tr.t_update
    post = tr.ukf.x[:2].copy()
    if 0.0 < gap <= cfg.predict_timeout and np.all(np.isfinite(tr.last_post)):
        a = 1.0 - math.exp(-gap / cfg.velocity_tau_s)
        r = (post - tr.last_post) / gap - tr.u
        tr.u = tr.u + a * r
        # spread of the raw velocity samples and, from it, of their EMA u
        tr.w_cov = tr.w_cov + a * (np.outer(r, r) - tr.w_cov)
        tr.u_cov = tr.w_cov * (a / (2.0 - a))
    tr.last_post = post
    a = 1.0 - math.exp(-max(stamp - tr.t_heading, 0.0) / cfg.heading_tau_s)
    tr.heading = tr.heading + a * (unit_velocity(c) - tr.heading)
    tr.t_heading = stamp
    tr.direction = int(c.direction)
    # the signature learns only from detections that clearly match it (or while it is
    # young), so a crossing diver accepted once cannot drag it over
    if not (sim < cfg.reacquire_min_similarity):
        tr.signature.update(c, cfg.signature_alpha)
    tr.t_update = stamp
    tr.last_score = float(c.score)
    tr.lost = False
    tr.hits += 1
    if not tr.confirmed and tr.hits >= cfg.confirm_hits:
        tr.confirmed = True
        return True
    return False


def restart_at(tr: Track, ukf: UnscentedKalmanFilter, c: Candidate, stamp: float) -> None:
    """Put the track on a new filter at candidate ``c`` (re-acquisition, hand-over)."""
    tr.ukf = ukf
    tr.last_post = ukf.x[:2].copy()
    tr.heading = unit_velocity(c)
    tr.t_heading = stamp
    tr.t_update = stamp
    tr.direction = int(c.direction)
    tr.last_score = float(c.score)
    tr.lost = False


def lifecycle_event(tr: Track, stamp: float, cfg: TrackerConfig) -> str:
    """Advance a track's lifecycle to ``stamp``: "forgotten" (drop it: confirmed and
    unmeasured over ``forget_timeout``), "lost" (it just turned lost, over
    ``lost_timeout``) or "" (nothing happened)."""
    tsu = stamp - tr.t_update
    if tr.confirmed and tsu > cfg.forget_timeout:
        return "forgotten"
    if tr.confirmed and not tr.lost and tsu > cfg.lost_timeout:
        tr.lost = True
        return LOST
    return ""


def state_at(tr: Track | None, tsu: float, cfg: TrackerConfig) -> str:
    """The state of ``tr`` ``tsu`` s after its last measurement (for a look-ahead)."""
    if tr is None or not tr.confirmed or tsu > cfg.forget_timeout:
        return SEARCHING
    return LOST if tsu > cfg.lost_timeout else TRACKING


def note_evidence(tr: Track, stamp: float, cfg: TrackerConfig) -> None:
    """After a measurement at ``stamp``: update the track's evidence and ``t_good``."""
    if not math.isfinite(tr.t_good) or tr.last_score >= 0.5 * tr.evidence:
        tr.t_good = stamp
    tr.evidence = evidence_ema(tr.evidence, tr.t_evidence, stamp, tr.last_score,
                               cfg.switch_after_s)
    tr.t_evidence = stamp


def evidence_ema(ev: float, t_prev: float, stamp: float, score: float,
                 switch_after_s: float) -> float:
    """EMA of the detection score over time (time constant ``switch_after_s``, s); a frame
    without a detection adds 0; ``t_prev`` NaN starts at ``score``."""
    if not math.isfinite(t_prev):
        return score
    a = 1.0 - math.exp(-max(stamp - t_prev, 0.0) / max(switch_after_s, 1e-3))
    return ev + a * (score - ev)
