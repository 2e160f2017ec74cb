"""Annotating frames: trajectories coloured by score, candidates, the track (pure OpenCV)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from diver_follow.params import build_config
from diver_follow.detector import (DETECTOR_PARAMS, DetectorConfig, DirectionalDetector,
                                  direction_set)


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


TRUTH_COLOUR = (255, 0, 255)   # BGR magenta: never a track or score colour


def draw_truth(canvas: np.ndarray, boxes) -> np.ndarray:
    """Ground-truth boxes (x, y, w, h in px) as thin magenta rectangles labelled "truth"."""
    for x, y, w, h in boxes or ():
        p0, p1 = (int(x), int(y)), (int(x + w), int(y + h))
        cv2.rectangle(canvas, p0, p1, TRUTH_COLOUR, 1, cv2.LINE_AA)
        cv2.putText(canvas, "truth", (p0[0], max(p0[1] - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX,
                    0.4, TRUTH_COLOUR, 1, cv2.LINE_AA)
    return canvas


def draw_track(canvas: np.ndarray, state: str, x: float, y: float,
               cov: np.ndarray | None = None, label: str = "") -> np.ndarray:
    """Draw the estimate at (x, y) px in the state's colour, its 2-sigma ellipse from
    ``cov`` (2x2, px^2) and ``state label`` text, on ``canvas`` (BGR, in place); returns it."""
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


def geometry_figure(path, background: np.ndarray | None = None) -> None:
    """The README's picture of the operator geometry: (left) the paper layout's 17
    trajectories over a frame, (right) the grid layout: anchors and the 17 operator shapes
    of one anchor, magnified 3x."""
    w, h = 768, 576
    panels = []
    for layout in ("paper", "grid"):
        canvas = (background.copy() if background is not None
                  else np.full((h, w, 3), 60, np.uint8))
        cfg = build_config(DetectorConfig, DETECTOR_PARAMS, {"layout": layout})
        dirs = direction_set(cfg, w, h)
        if layout == "paper":
            for d in dirs:
                p0 = (int(d.start[0] * w), int(d.start[1] * h))
                p1 = (int(d.end[0] * w), int(d.end[1] * h))
                if p0 == p1:
                    cv2.circle(canvas, p1, 10, (0, 255, 255), 2, cv2.LINE_AA)
                else:
                    cv2.arrowedLine(canvas, p0, p1, (0, 255, 255), 2, cv2.LINE_AA,
                                    tipLength=0.04)
            title = f"paper layout: {len(dirs)} trajectories (Fig. 4)"
        else:
            det_ops = _grid_anchors(cfg, w, h)
            for ax, ay in det_ops:
                cv2.circle(canvas, (int(ax), int(ay)), 3, (0, 200, 0), -1, cv2.LINE_AA)
            cx, cy = w // 2, h // 2
            for d in dirs:
                p0 = (int(cx + 3 * d.start[0] * w), int(cy + 3 * d.start[1] * h))
                if p0 == (cx, cy):
                    cv2.circle(canvas, (cx, cy), 8, (0, 255, 255), 2, cv2.LINE_AA)
                else:
                    cv2.arrowedLine(canvas, p0, (cx, cy), (0, 255, 255), 2, cv2.LINE_AA,
                                    tipLength=0.15)
            title = (f"grid layout: {len(det_ops)} anchors x {len(dirs)} directions "
                     "(one anchor, 3x)")
        cv2.putText(canvas, title, (12, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.75, (255, 255, 255),
                    2, cv2.LINE_AA)
        panels.append(cv2.resize(canvas, (w // 2, h // 2), interpolation=cv2.INTER_AREA))
    cv2.imwrite(str(path), np.hstack(panels))


def _grid_anchors(cfg, w, h):
    det = DirectionalDetector(cfg)
    det.process(np.zeros((h, w), np.uint8), 0.0)
    ops = det.operators()
    if ops is None:
        return []
    return sorted({(round(float(x)), round(float(y))) for x, y in ops["end"]})
