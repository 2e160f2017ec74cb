"""Annotating frames: trajectories coloured by score, candidates, the track (pure OpenCV)."""

from __future__ import annotations

import math

import cv2
import numpy as np


def _colour(v: float) -> tuple[int, int, int]:
    """0 -> dark blue, 1 -> red (BGR)."""
    v = float(np.clip(v, 0.0, 1.0))
    return int(255 * (1 - v)), int(80 * (1 - abs(2 * v - 1))), int(255 * v)


def draw_spectra(canvas: np.ndarray, result, max_lines: int = 400) -> np.ndarray:
    """Draw operators (start->end) coloured by normalised score; rank the candidates."""
    score = np.asarray(result.score, np.float64)
    if score.size == 0:
        return canvas
    finite = np.isfinite(score)
    lo = float(np.min(score[finite])) if finite.any() else 0.0
    hi = float(np.max(score[finite])) if finite.any() else 1.0
    norm = (np.nan_to_num(score, nan=lo) - lo) / max(hi - lo, 1e-9)
    order = np.argsort(norm)[-max_lines:]
    for i in order:
        p0 = tuple(int(round(c)) for c in result.start[i])
        p1 = tuple(int(round(c)) for c in result.end[i])
        col = _colour(norm[i])
        if p0 == p1:
            cv2.circle(canvas, p1, 2, col, 1, cv2.LINE_AA)
        else:
            cv2.arrowedLine(canvas, p0, p1, col, 1, cv2.LINE_AA, tipLength=0.25)
    for rank, i in enumerate(np.asarray(result.candidates, int)[:5]):
        c = tuple(int(round(v)) for v in result.centre[i])
        cv2.circle(canvas, c, 14 if rank == 0 else 9, (0, 255, 255) if rank == 0
                   else (0, 200, 0), 2, cv2.LINE_AA)
        cv2.putText(canvas, f"{rank}:{float(result.kick_hz[i]):.1f}Hz",
                    (c[0] + 10, c[1] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255),
                    1, cv2.LINE_AA)
    return canvas


def draw_track(canvas: np.ndarray, state: str, x: float, y: float,
               cov: np.ndarray | None = None, label: str = "") -> np.ndarray:
    colours = {"tracking": (0, 255, 0), "lost": (0, 165, 255), "searching": (160, 160, 160)}
    col = colours.get(state, (255, 255, 255))
    if math.isfinite(x) and math.isfinite(y):
        c = (int(round(x)), int(round(y)))
        cv2.drawMarker(canvas, c, col, cv2.MARKER_CROSS, 28, 2, cv2.LINE_AA)
        if cov is not None and np.all(np.isfinite(cov)):
            vals, vecs = np.linalg.eigh(np.asarray(cov, float).reshape(2, 2))
            vals = np.sqrt(np.maximum(vals, 0.0)) * 2.0
            ang = math.degrees(math.atan2(vecs[1, 1], vecs[0, 1]))
            axes = (max(int(vals[1]), 1), max(int(vals[0]), 1))
            cv2.ellipse(canvas, c, axes, ang, 0, 360, col, 1, cv2.LINE_AA)
    cv2.putText(canvas, f"{state} {label}", (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, col, 2,
                cv2.LINE_AA)
    return canvas
