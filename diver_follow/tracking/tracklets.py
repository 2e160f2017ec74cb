"""Tracklets of the candidates a confirmed track leaves (other divers, clutter), and the
rule that hands the track over to one of them.

A tracklet is a nearest-neighbour track: gate ``tracklet_gate_px`` plus half the largest
speed times the time since it was seen, a smoothed velocity (``velocity_tau_s``, clamped
to ``max_speed_px_s``) and an evidence EMA of its scores (absent frames count 0). At most
``MAX_TRACKLETS`` are kept, the most evidence first; one unseen for ``predict_timeout``
is dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config import TrackerConfig
from .estimate import Candidate
from .track import Track, evidence_ema

MAX_TRACKLETS = 8


@dataclass
class Tracklet:
    """Position (px) and velocity (px/s) at ``t_last``, first and last stamps seen (s),
    the last candidate, detections so far and the score EMA."""

    x: float
    y: float
    t_first: float
    t_last: float
    last: Candidate
    vx: float = 0.0
    vy: float = 0.0
    hits: int = 1
    evidence: float = 0.0


def _nearest(tracklets: list[Tracklet], used: set[int], c: Candidate, stamp: float,
             cfg: TrackerConfig) -> Tracklet | None:
    best, best_d = None, math.inf
    for o in tracklets:
        if id(o) in used:
            continue
        dt = stamp - o.t_last
        px, py = o.x + o.vx * dt, o.y + o.vy * dt
        d = math.hypot(float(c.x) - px, float(c.y) - py)
        if d <= cfg.tracklet_gate_px + 0.5 * cfg.max_speed_px_s * dt and d < best_d:
            best, best_d = o, d
    return best


def _extend(o: Tracklet, c: Candidate, stamp: float, cfg: TrackerConfig) -> None:
    dt = stamp - o.t_last
    if dt > 0.0:
        a = 1.0 - math.exp(-dt / cfg.velocity_tau_s)
        o.vx += a * ((float(c.x) - o.x) / dt - o.vx)
        o.vy += a * ((float(c.y) - o.y) / dt - o.vy)
        sp = math.hypot(o.vx, o.vy)
        if sp > cfg.max_speed_px_s:
            o.vx, o.vy = (v * cfg.max_speed_px_s / sp for v in (o.vx, o.vy))
    o.evidence = evidence_ema(o.evidence, o.t_last, stamp, float(c.score), cfg.switch_after_s)
    o.x, o.y, o.t_last, o.last = float(c.x), float(c.y), stamp, c
    o.hits += 1


def observe(tracklets: list[Tracklet], free: list[Candidate], stamp: float,
            cfg: TrackerConfig) -> list[Tracklet]:
    """The tracklets after the frame at ``stamp`` with the ``free`` candidates (not the
    track's): stale ones dropped, each candidate (best score first) extends its nearest
    tracklet or starts one, the rest decay; sorted by evidence, at most MAX_TRACKLETS."""
    out = [o for o in tracklets if stamp - o.t_last <= cfg.predict_timeout]
    used: set[int] = set()
    for c in sorted(free, key=lambda c: -float(c.score)):
        best = _nearest(out, used, c, stamp, cfg)
        if best is None:
            best = Tracklet(float(c.x), float(c.y), stamp, stamp, c)
            best.evidence = evidence_ema(0.0, stamp - cfg.integration_step_s, stamp,
                                         float(c.score), cfg.switch_after_s)
            out.append(best)
        else:
            _extend(best, c, stamp, cfg)
        used.add(id(best))
    for o in out:
        if id(o) not in used:
            o.evidence = evidence_ema(o.evidence, o.t_last, stamp, 0.0, cfg.switch_after_s)
    out.sort(key=lambda o: -o.evidence)
    del out[MAX_TRACKLETS:]
    return out


def handover_target(tracklets: list[Tracklet], tr: Track, stamp: float,
                    cfg: TrackerConfig) -> Tracklet | None:
    """The tracklet the track ``tr`` should hand over to at ``stamp``, or None.

    Candidates: tracklets detected now, in at least ``confirm_hits`` frames, and not fading
    (current score >= half their evidence; a remnant of a detection that has moved on
    keeps a high EMA); the one with the most evidence is taken when the track is stale (no
    measurement, or only ones under half its evidence, for ``switch_after_s``) or when the
    tracklet has lasted ``switch_after_s`` with ``switch_evidence_ratio`` x the track's
    evidence."""
    ready = [o for o in tracklets if o.t_last == stamp and o.hits >= cfg.confirm_hits
             and float(o.last.score) >= 0.5 * o.evidence]
    if not ready:
        return None
    o = ready[0]
    stale = stamp - min(tr.t_update, tr.t_good) >= cfg.switch_after_s
    stronger = (cfg.switch_evidence_ratio > 0.0
                and stamp - o.t_first >= cfg.switch_after_s
                and o.evidence > cfg.switch_evidence_ratio * tr.evidence)
    return o if (stale or stronger) else None
