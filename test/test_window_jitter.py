"""Jittered frame stamps: a grid time within ``window.SNAP_FRACTION`` of the frame interval
from a frame takes that frame alone (``interp_matrix``), so a camera whose stamps jitter by
a few milliseconds gathers about the frames a steady one does, and its spectra stay as
close to the steady camera's as they were with interpolation or closer. Exact stamps are
unaffected (the detector and tracker fixtures pin them)."""

from __future__ import annotations

import math

import numpy as np

from diver_follow.detector import DetectorConfig, DirectionalDetector
from diver_follow.detector import window as win
from diver_follow.detector.window import interp_matrix

W, H, FPS = 256, 192, 30.0


def test_grid_times_near_a_frame_take_it_alone():
    frames = np.array([0.0, 0.1, 0.2, 0.3])
    grid = np.array([0.0, 0.02, 0.05, 0.08, 0.124, 0.3])
    r = interp_matrix(frames, grid)
    assert np.allclose(r.sum(axis=1), 1.0)
    assert np.array_equal(r[0], [1, 0, 0, 0])              # on a frame
    assert np.array_equal(r[1], [1, 0, 0, 0])              # 20 % of the interval: snapped
    assert np.allclose(r[2], [0.5, 0.5, 0, 0])             # midway: interpolated
    assert np.array_equal(r[3], [0, 1, 0, 0])              # 80 %: 20 % from the next: snapped
    assert np.array_equal(r[4], [0, 1, 0, 0])              # 24 % past a frame: snapped
    assert np.array_equal(r[5], [0, 0, 0, 1])


def _frame(k: int) -> np.ndarray:
    rng = np.random.default_rng(k)
    img = np.full((H, W), 100.0) + rng.normal(0, 2, (H, W))
    yy, xx = np.mgrid[0:H, 0:W]
    blob = np.exp(-(((xx - 120) / 18.0) ** 2 + ((yy - 90) / 12.0) ** 2))
    img += 50 * math.sin(2 * math.pi * 1.4 * k / FPS) * blob
    return np.clip(img, 0, 255).astype(np.uint8)


def _run(stamps):
    det = DirectionalDetector(DetectorConfig())
    used, energy = [], []
    for k, t in enumerate(stamps):
        res = det.process(_frame(k), float(t))
        if res is not None and k >= 75:
            used.append(len(det._window.timings.last.used))
            energy.append(np.asarray(res.band_energy, float))
    return np.array(used), energy


def test_jittered_stamps_gather_about_the_steady_frames_and_keep_the_spectra(monkeypatch):
    n = 130
    steady = 10.0 + np.arange(n) / FPS
    jittered = steady + np.random.default_rng(0).uniform(-0.003, 0.003, n)
    used_steady, e_steady = _run(steady)
    used_snap, e_snap = _run(jittered)
    monkeypatch.setattr(win, "SNAP_FRACTION", 1e-6)        # interpolate every grid time
    used_interp, e_interp = _run(jittered)
    m = int(np.median(used_steady))
    assert m == 20                                          # 2 s on the 10 Hz grid
    assert np.median(used_snap) <= 1.3 * m < np.median(used_interp)

    def rel(a, b):
        return np.mean([np.linalg.norm(x - y) / np.linalg.norm(y) for x, y in zip(a, b)])

    assert rel(e_snap, e_steady) < 0.05
    assert rel(e_snap, e_steady) <= rel(e_interp, e_steady)
