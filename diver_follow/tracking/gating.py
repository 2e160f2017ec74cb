"""Gating and selection: which of a frame's candidates a track may take, and which it takes.

Every candidate's innovation against the predicted measurement gives the Mahalanobis
distance d^2 = y^T (H P H^T + R)^-1 y (2 dof, h linear); inside ``gate_chi2`` the lowest
cost ``d^2 + score_weight (-2 ln(score / best)) + w_sig (-2 ln(similarity))`` wins
(``w_sig``: ``signature_weight`` tracking, ``reacquire_signature_weight`` lost). A mature
signature rejects gated candidates less similar than ``signature_min_similarity``; a lost
track may take the most similar candidate outside the gate above
``reacquire_min_similarity`` (re-acquisition).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .config import TrackerConfig
from .estimate import Candidate
from .track import Track
from .ukf import meas_cov


@dataclass
class Selection:
    """The outcome of gating one frame against one track.

    ``best``: (candidate, R (px^2), similarity) to update with, or None; ``reacquire``: a
    candidate outside the gate to restart a lost track on, or None; ``claimed``: ids of
    the candidates inside the gate of a track that is not lost (not free for tracklets);
    ``gated_out`` / ``signature_rejected``: counts."""

    best: tuple[Candidate, np.ndarray, float] | None = None
    reacquire: Candidate | None = None
    claimed: set[int] = field(default_factory=set)
    gated_out: int = 0
    signature_rejected: int = 0


def mahalanobis2(zp: np.ndarray, S: np.ndarray, c: Candidate) -> float:
    """d^2 of candidate ``c``'s centre from ``zp`` (px) under innovation covariance ``S``
    (px^2); inf when S is singular."""
    y = np.array([c.x, c.y], dtype=float) - zp
    try:
        return float(y @ np.linalg.solve(S, y))
    except np.linalg.LinAlgError:
        return math.inf


def select(tr: Track, cands: list[Candidate], cfg: TrackerConfig) -> Selection:
    """Gate ``cands`` (non-empty) against track ``tr``'s prediction and pick one."""
    zp, Pz = tr.ukf.x[:2], tr.ukf.P[:2, :2]
    best_score = max(float(c.score) for c in cands)
    mature = tr.confirmed and tr.signature.updates >= cfg.signature_min_updates
    w_sig = cfg.reacquire_signature_weight if tr.lost else cfg.signature_weight
    out = Selection()
    best_cost, reacq_sim = None, None
    for c in cands:
        R = meas_cov(cfg, c.score, best_score)
        d2 = mahalanobis2(zp, Pz + R, c)
        gated = d2 <= cfg.gate_chi2
        if gated and not tr.lost:
            out.claimed.add(id(c))
        # the similarity counts only inside the gate, or outside it for a lost track
        sim = (tr.signature.similarity(c, cfg.kick_sigma_hz)
               if mature and (gated or tr.lost) else math.nan)
        if not gated:
            out.gated_out += 1
            if tr.lost and math.isfinite(sim) and sim >= cfg.reacquire_min_similarity:
                if out.reacquire is None or (sim, c.score) > (reacq_sim, out.reacquire.score):
                    out.reacquire, reacq_sim = c, sim
            continue
        if math.isfinite(sim) and sim < cfg.signature_min_similarity:
            out.signature_rejected += 1
            continue
        cost = _cost(d2, c.score, best_score, sim, w_sig, cfg)
        if best_cost is None or cost < best_cost:
            best_cost, out.best = cost, (c, R, sim)
    return out


def _cost(d2: float, score: float, best_score: float, sim: float, w_sig: float,
          cfg: TrackerConfig) -> float:
    """The selection cost of a gated candidate (see the module docstring)."""
    rel = max(float(score) / best_score, 1e-6) if best_score > 0 else 1.0
    cost = d2 + cfg.score_weight * -2.0 * math.log(min(rel, 1.0))
    if math.isfinite(sim):
        cost += w_sig * -2.0 * math.log(max(sim, 1e-6))
    return cost


def near_track(tr: Track, c: Candidate, cfg: TrackerConfig) -> bool:
    """Inside the track's gate right after its update (the diver's other fin)."""
    S = tr.ukf.P[:2, :2] + np.eye(2) * cfg.meas_noise_px ** 2
    return mahalanobis2(tr.ukf.x[:2], S, c) <= cfg.gate_chi2
