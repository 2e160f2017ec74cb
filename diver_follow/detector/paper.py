"""The paper's scoring modes (Sattar & Dudek, Sec. III-B) on the operators.

``scoring="ratio"`` (mode (a)): an operator's score is its kick-band energy over its
higher-band energy; ``scoring="bhattacharyya"`` (mode (b)): the Bhattacharyya coefficient
of its amplitude spectrum to the reference. Either way an operator passes when its score
reaches the mode's threshold and its in-band peak ``min_amplitude``; candidates are the
passing operators, best first (on the grid layout: one per anchor neighbourhood, see
``select``).
"""

from __future__ import annotations

import numpy as np

from diver_follow.detector.result import Detections, FrameSpectra


def select(score: np.ndarray, passing: np.ndarray, grid_shape: tuple, num_dirs: int,
           nms_radius: int, max_candidates: int) -> np.ndarray:
    """Candidates (C,) int32, best first: with one anchor every passing operator; on a grid
    of anchors (k = anchor * D + d) each anchor's best passing direction, if it is a local
    maximum within ``nms_radius`` anchors and farther than that from a better one."""
    if not passing.any():
        return np.zeros(0, np.int32)
    ny, nx = grid_shape
    na, nd = ny * nx, num_dirs
    if na == 1:
        order = np.flatnonzero(passing)
        order = order[np.argsort(-score[order], kind="stable")]
        return order[:max_candidates].astype(np.int32)
    masked = np.where(passing, score, -np.inf).reshape(na, nd)
    best_d = np.argmax(masked, axis=1)
    best = masked[np.arange(na), best_d]
    grid = best.reshape(ny, nx)
    rad = nms_radius
    padded = np.pad(grid, rad, constant_values=-np.inf)
    neigh = np.full_like(grid, -np.inf)
    for oy in range(-rad, rad + 1):
        for ox in range(-rad, rad + 1):
            if oy or ox:
                neigh = np.maximum(neigh, padded[rad + oy:rad + oy + ny, rad + ox:rad + ox + nx])
    anchors = np.flatnonzero((np.isfinite(grid) & (grid >= neigh)).ravel())
    anchors = anchors[np.argsort(-best[anchors], kind="stable")]
    chosen: list[int] = []
    for a in anchors:  # ties between equal neighbours: keep the first
        ay, ax = divmod(int(a), nx)
        if all(max(abs(ay - cy), abs(ax - cx)) > rad
               for cy, cx in (divmod(c, nx) for c in chosen)):
            chosen.append(int(a))
        if len(chosen) >= max_candidates:
            break
    return np.array([a * nd + best_d[a] for a in chosen], np.int32)


class Persistence:
    """Grid layout: keep operators whose 3x3 anchor neighbourhood has had a passing
    operator for ``min_s`` seconds (leaky: evidence drains twice as fast as it builds)."""

    def __init__(self, grid_shape: tuple, num_dirs: int, min_s: float):
        self.grid_shape, self.num_dirs, self.min_s = grid_shape, num_dirs, min_s
        self.level = np.zeros(grid_shape)

    def gate(self, passing: np.ndarray, frame_dt: float) -> np.ndarray:
        ny, nx = self.grid_shape
        if self.min_s <= 0 or ny * nx == 1:
            return passing
        now = passing.reshape(ny, nx, -1).any(axis=2)
        pad = np.pad(now, 1)
        near = np.zeros_like(now)
        for oy in (0, 1, 2):
            for ox in (0, 1, 2):
                near |= pad[oy:oy + ny, ox:ox + nx]
        self.level = np.where(near, self.level + frame_dt,
                              np.maximum(self.level - 2 * frame_dt, 0.0))
        ok = self.level.reshape(-1) >= self.min_s - 1e-9
        return passing & np.repeat(ok, self.num_dirs)


class PaperMode:
    """``ratio`` or ``bhattacharyya`` scoring (``cfg.scoring``) on one geometry."""

    def __init__(self, cfg, geo):
        self.cfg, self.geo = cfg, geo
        min_s = cfg.min_persistence_s if cfg.layout == "grid" else 0.0
        self.persistence = Persistence(geo.grid_shape, geo.num_dirs, min_s)

    def detect(self, fs: FrameSpectra) -> Detections:
        cfg, mt = self.cfg, fs.metrics
        ok_amp = (mt["peak"] >= cfg.min_amplitude) & fs.valid
        if cfg.scoring == "ratio":
            score, thr = mt["ratio"], cfg.ratio_threshold
        else:
            score, thr = mt["sim"], cfg.similarity_threshold
        passing = ok_amp & (score >= thr) if fs.resolvable else np.zeros(len(score), bool)
        passing = self.persistence.gate(passing, fs.frame_dt)
        score = np.asarray(score, np.float32)
        cands = select(score, passing, self.geo.grid_shape, self.geo.num_dirs,
                       cfg.nms_radius, cfg.max_candidates)
        cues = {"peak": mt["peak"], "prominence": mt["prom"], "similarity": mt["sim"],
                "ratio": mt["ratio"], "valid": fs.valid, "score": score, "passing": passing}
        return Detections(amp=fs.amp, band_energy=mt["band_e"].astype(np.float32),
                          ratio=mt["ratio"].astype(np.float32),
                          similarity=mt["sim"].astype(np.float32),
                          kick_hz=mt["kick"].astype(np.float32), score=score,
                          candidates=cands, end_work=fs.end_work, cues=cues)
