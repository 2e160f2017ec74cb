"""The detector's between-frame caches (timing tables, sample indices, shifted kick-map
frames, masks) never change a result: a detector that recomputes everything every frame
gives the same output through frame-rate changes, jitter, dropped frames, camera motion
that starts and stops, and the growth of the ring buffer."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from diver_follow.detector import DetectorConfig, DirectionalDetector

W, H = 384, 288
PAD = 40


def _world(seed=3):
    rng = np.random.default_rng(seed)
    t = rng.standard_normal(((H + 2 * PAD) // 12, (W + 2 * PAD) // 12)).astype(np.float32)
    bg = cv2.resize(t, (W + 2 * PAD, H + 2 * PAD), interpolation=cv2.INTER_CUBIC)
    return 110.0 + 18.0 * (bg - bg.mean()) / (bg.std() + 1e-9), rng


def _camera(t):
    """Pan + shake, still between 3.0 and 5.5 s (sub-pixel and whole-pixel changes)."""
    if 3.0 <= t < 5.5:
        t = 3.0
    elif t >= 5.5:
        t -= 2.5
    return 4.0 * t + 5.0 * math.sin(2 * math.pi * 0.3 * t), 3.0 * math.sin(2 * math.pi * 0.7 * t)


def _frame(bg, rng, t):
    ox, oy = _camera(t)
    m = np.float32([[1, 0, PAD - 10 + ox], [0, 1, PAD + oy]])
    img = cv2.warpAffine(bg, m, (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                         borderMode=cv2.BORDER_REFLECT)
    # a patch kicking at 1.5 Hz, fixed in the scene
    cx, cy = W / 2 - ox, H / 2 - oy
    osc = math.sin(2 * math.pi * 1.5 * t)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    mask = np.clip(1.5 - ((xx - cx) / (24 * (1 + 0.25 * osc))) ** 2
                   - ((yy - cy) / 12) ** 2, 0, 1)
    img = img - 50.0 * (1 + 0.5 * osc) * mask + rng.standard_normal(img.shape) * 1.5
    return np.clip(img, 0, 255).astype(np.uint8)


def _stamps():
    """10 fps, 15 fps, jitter with dropped frames, then 30 fps (the ring buffer grows)."""
    rng = np.random.default_rng(5)
    ts = list(np.arange(0.0, 3.5, 0.1))
    ts += list(ts[-1] + np.arange(1, 38) / 15.0)
    t = ts[-1]
    for _ in range(25):
        t += 0.1
        if rng.random() < 0.15:
            continue
        ts.append(t + rng.uniform(-0.02, 0.02))
    ts += list(ts[-1] + np.arange(1, 91) / 30.0)
    return 200.0 + np.array(ts)


@pytest.mark.parametrize("scoring, ego", [("map", True), ("ratio", True), ("map", False)])
def test_cached_tables_give_the_recomputed_result(scoring, ego):
    bg, rng = _world()
    stamps = _stamps()
    frames = [_frame(bg, rng, t - 200.0) for t in stamps]
    cfg = DetectorConfig(scoring=scoring, ego_motion=ego, min_persistence_s=0.3)
    cached, fresh = DirectionalDetector(cfg), DirectionalDetector(cfg)
    caps, reused, moved, same_offsets = set(), 0, 0, 0
    n_res = n_cand = 0
    for img, t in zip(frames, stamps):
        win = cached._window
        before = win.timings.last if win is not None else None
        key = win.indices.key[1] if win is not None and win.indices.key is not None else None
        fresh.drop_caches()
        a, b = cached.process(img, t), fresh.process(img, t)
        assert (a is None) == (b is None)
        if a is None:
            continue
        n_res += 1
        win = cached._window
        reused += win.timings.last is before
        same_offsets += win.timings.last is before and win.indices.key[1] == key
        caps.add(win.cap)
        de = win.egoi[win.order()[-10:]] - win.egoi[win.head]
        moved += bool(np.any(de != 0))
        assert a.status == b.status
        assert np.array_equal(a.candidates, b.candidates)
        n_cand += len(a.candidates)
        assert a.frame_rate == pytest.approx(b.frame_rate, rel=1e-12)
        assert np.allclose(a.freqs, b.freqs, rtol=1e-6)
        for name in ("start", "end", "centre"):
            assert np.allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-4), name
        for name in ("amplitude", "band_energy", "score", "similarity"):
            u, v = getattr(a, name), getattr(b, name)
            scale = float(np.abs(v).max()) or 1.0
            assert np.allclose(u, v, rtol=1e-4, atol=1e-5 * scale), name
        if scoring == "map":
            u, v = cached.last_metrics["map"], fresh.last_metrics["map"]
            assert np.allclose(u, v, rtol=1e-5, atol=1e-6 * (float(np.abs(v).max()) or 1.0))
    # the stream did exercise the caches and what invalidates them
    assert n_res > 150 and n_cand > 0
    assert reused > 40                         # steady stretches reuse the timing tables
    assert reused < n_res - 40                 # rate changes and jitter recompute them
    if ego:
        assert moved > 20                      # whole-pixel ego offsets that change
    else:
        assert moved == 0 and same_offsets > 40   # sample indices reused
    assert len(caps) == 2                      # the ring buffer grew on the way
