"""``diver-follow kick-rate --footage DIR``: how fast do the annotated divers kick?

For each diver id of each clip (MOTChallenge ``gt.txt``, see ``dataset``), the luminance
inside the diver's box is cropped in every frame and resampled to ``CROP`` x ``CROP`` px
(the crop follows the box, so the diver's own travel is removed). Over windows of
``window_s`` seconds (stepped by a quarter window) in which the diver is boxed in every
frame, each crop pixel's signal is detrended (a line), Hann-windowed and transformed; the
power spectra are averaged over the pixels. Motion of a body has a falling 1/f^a
spectrum, so the spectrum is divided by a power law fitted (log-log) between
``FIT_HZ``; the kick is the peak of that ratio between ``PEAK_HZ``, and the ratio at the
peak (its prominence over the background, 1 = none) says how clear it is.

What it measures is how fast the box's picture repeats: for legs kicking in phase (a
monofin, a dolphin kick) that is the kick; for legs in antiphase (a flutter kick with
bifins) the picture can repeat twice per kick, and the peak then sits at twice the
kick frequency (seen on generated footage, where the kick is known).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from diver_follow.image import luminance
from diver_follow.tools.dataset import Clip, discover_clips

CROP = 24
FIT_HZ = (0.15, 5.0)
PEAK_HZ = (0.25, 3.0)
ZERO_PAD = 4


def read_boxes_by_id(gt_path) -> dict[int, dict[int, tuple[float, float, float, float]]]:
    """MOTChallenge lines -> id -> {frame (0-based): (x, y, w, h)}."""
    out: dict[int, dict[int, tuple]] = {}
    for line in Path(gt_path).read_text().splitlines():
        p = line.strip().split(",")
        if len(p) < 6:
            continue
        out.setdefault(int(p[1]), {})[int(p[0]) - 1] = tuple(float(v) for v in p[2:6])
    return out


def crop(luminance: np.ndarray, box) -> np.ndarray | None:
    """The box's pixels (clipped to the image) resampled to CROP x CROP, float32; None
    when less than 4x4 px of the box lies inside the image."""
    h, w = luminance.shape[:2]
    x, y, bw, bh = box
    x0, y0 = max(0, int(x)), max(0, int(y))
    x1, y1 = min(w, int(math.ceil(x + bw))), min(h, int(math.ceil(y + bh)))
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    return cv2.resize(luminance[y0:y1, x0:x1].astype(np.float32), (CROP, CROP),
                      interpolation=cv2.INTER_AREA)


def window_peak(crops: np.ndarray, fps: float) -> tuple[float, float]:
    """(kick Hz, peak / fitted background) of one window of crops (N, CROP, CROP)."""
    n = len(crops)
    x = crops.reshape(n, -1).astype(np.float64)
    t = np.arange(n, dtype=np.float64)
    slope, icpt = np.polyfit(t, x, 1)
    x = (x - (slope[None] * t[:, None] + icpt[None])) * np.hanning(n)[:, None]
    power = (np.abs(np.fft.rfft(x, n=ZERO_PAD * n, axis=0)) ** 2).mean(axis=1)
    freqs = np.fft.rfftfreq(ZERO_PAD * n, 1.0 / fps)
    fit = (freqs >= FIT_HZ[0]) & (freqs <= min(FIT_HZ[1], fps / 2.0))
    b = np.polyfit(np.log(freqs[fit]), np.log(power[fit] + 1e-12), 1)
    ratio = power / np.exp(np.polyval(b, np.log(np.maximum(freqs, 1e-3))))
    band = (freqs >= PEAK_HZ[0]) & (freqs <= min(PEAK_HZ[1], fps / 2.0))
    j = int(np.argmax(np.where(band, ratio, -np.inf)))
    return float(freqs[j]), float(ratio[j])


def kick_rates(frames, boxes: dict[int, tuple], fps: float, window_s: float = 6.0):
    """[(start s, kick Hz, prominence)] over the windows of ``frames`` ((index, stamp,
    luminance), index 0-based) in which ``boxes`` (index -> box) covers every frame."""
    crops = {i: c for i, _, img in frames if i in boxes
             and (c := crop(img, boxes[i])) is not None}
    n = max(8, int(round(window_s * fps)))
    out = []
    last = max(crops, default=-1)
    for s in range(0, last - n + 2, max(1, n // 4)):
        if all(i in crops for i in range(s, s + n)):
            hz, prom = window_peak(np.stack([crops[i] for i in range(s, s + n)]), fps)
            out.append((s / fps, hz, prom))
    return out


def clip_kick_rates(clip: Clip, window_s: float = 6.0) -> dict[int, list]:
    """id -> ``kick_rates`` windows for every diver of a ``dataset.Clip`` (a clip shorter
    than 1.5 windows is measured over windows of a third of its length)."""
    by_id = read_boxes_by_id(clip.folder / "gt.txt")
    frames = [(i, s, luminance(img)) for i, s, img in clip.frames()]
    win = min(window_s, len(frames) / clip.fps / 1.5) if frames else window_s
    return {d: kick_rates(frames, boxes, clip.fps, win) for d, boxes in sorted(by_id.items())}


def report(root, window_s: float = 6.0, as_json: bool = False) -> str:
    """The kick rates of every diver clip under ``root`` (Markdown, or JSON)."""
    rows = []
    for clip in discover_clips(root):
        if clip.negative:
            continue
        for d, wins in clip_kick_rates(clip, window_s).items():
            rows.append({"clip": clip.name, "id": d, "fps": clip.fps,
                         "windows": [{"start_s": s, "hz": h, "prominence": p}
                                     for s, h, p in wins]})
    if as_json:
        return json.dumps(rows, indent=2)
    out = [f"Kick rate per diver: box-following crops, {window_s:g} s windows (shorter "
           "clips: a third of their length), peak of the spectrum over its fitted 1/f "
           "background between 0.25 and 3 Hz.", "",
           "| clip | id | windows | kick Hz (median) | range | prominence (median) |",
           "|---|---|---|---|---|---|"]
    for r in rows:
        w = r["windows"]
        if not w:
            out.append(f"| {r['clip']} | {r['id']} | 0 | n/a | n/a | n/a |")
            continue
        hz = [x["hz"] for x in w]
        prom = [x["prominence"] for x in w]
        out.append(f"| {r['clip']} | {r['id']} | {len(w)} | {np.median(hz):.2f} | "
                   f"{min(hz):.2f}-{max(hz):.2f} | {np.median(prom):.1f} |")
    return "\n".join(out)
