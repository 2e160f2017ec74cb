"""Tests of the camera ego-motion estimator (diver_follow.egomotion) on generated frames:
a known global shift is recovered; a textured, kicking patch moving over a static
background does not pull the estimate (it pulls plain phase correlation); the previous
frame's detections are left out; a frame without usable texture gives no shift (or,
with fallback="pc", the phase-correlation shift) cleanly; and the detector uses it
(ego_method)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from diver_follow.detector.egomotion import METHODS, EgoMotion
from diver_follow.detector import DetectorConfig, DirectionalDetector

SW, SH = 96, 72          # the detector's half-size reduced image for 768x576


def smooth(rng, h, w, scale, std, mean=100.0):
    t = rng.standard_normal((max(2, h // scale), max(2, w // scale))).astype(np.float32)
    t = cv2.resize(t, (w, h), interpolation=cv2.INTER_CUBIC)
    return mean + std * (t - t.mean()) / (t.std() + 1e-9)


def crop(big, x, y, w=SW, h=SH):
    """big sampled at (x + i, y + j): the view of a camera at (x, y), sub-pixel."""
    m = np.float32([[1, 0, x], [0, 1, y]])
    return cv2.warpAffine(big, m, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)


def textured(seed, w=SW + 80, h=SH + 80, std=20.0):
    rng = np.random.default_rng(seed)
    return (smooth(rng, h, w, 4, std) + smooth(rng, h, w, 12, std)).astype(np.float32)


def noisy(img, rng, sigma=0.5):
    return (img + rng.standard_normal(img.shape).astype(np.float32) * sigma).astype(np.float32)


def track(est, frames, excludes=None):
    """Sum of the per-frame shifts (None counts as 0) and the sources used; ``excludes``:
    one list of discs per frame."""
    total, src = np.zeros(2), []
    for i, f in enumerate(frames):
        d = est.update(f, excludes[i] if excludes else ())
        src.append(est.last_source)
        if d is not None:
            total += d
    return total, src


# --------------------------------------------------------------------------- shifts

@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("step", [(0.0, 0.0), (0.6, 0.0), (-1.3, 0.8), (2.5, -1.7),
                                  (4.0, 3.0)])
def test_known_global_shift_is_recovered(method, step):
    """A camera panning by ``step`` px per frame over a textured scene: the content moves
    by -step. Measured per-frame errors: LK <= 0.03 px, phase correlation <= 0.32 px
    (mean <= 0.13)."""
    big = textured(1)
    rng = np.random.default_rng(2)
    est = EgoMotion(method)
    out = []
    for i in range(12):
        d = est.update(noisy(crop(big, 40 + step[0] * i, 40 + step[1] * i), rng))
        out.append(d)
        if i:
            assert est.last_source == ("lk" if method == "lk" else "pc")
    assert out[0] is None                      # nothing to compare the first frame with
    err = np.abs(np.array(out[1:]) - (-step[0], -step[1]))
    if method == "lk":
        assert err.max() < 0.06
    else:
        assert err.max() < 0.4 and err.mean() < 0.16


def _kicking_patch_frames(n, bg, pan=(0.0, 0.0), vel=(2.0, 0.7), seed=3):
    """A static (or panning) smooth background and a high-contrast textured patch, 15x8
    px (a diver at the working scale halved), moving ``vel`` px/frame and kicking at
    1.5 Hz (10 fps): it changes size and brightness every frame."""
    rng = np.random.default_rng(seed)
    tex = smooth(rng, 24, 24, 2, 35.0, 0.0)
    frames = []
    for i in range(n):
        img = crop(bg, 40 + pan[0] * i, 40 + pan[1] * i).copy()
        osc = math.sin(2 * math.pi * 1.5 * i / 10.0)
        cx, cy = 25 + vel[0] * i, 30 + vel[1] * i
        ax, ay = 7.5 * (1 + 0.25 * osc), 4.0 * (1 - 0.15 * osc)
        yy, xx = np.mgrid[0:SH, 0:SW].astype(np.float32)
        mask = np.clip(1.5 - ((xx - cx) / ax) ** 2 - ((yy - cy) / ay) ** 2, 0, 1)
        t = tex[(yy - cy).astype(int) % 24, (xx - cx).astype(int) % 24]
        img += (-60.0 * (1 + 0.5 * osc) + t) * mask
        frames.append(noisy(img, rng))
    return frames


@pytest.mark.parametrize("pan", [(0.0, 0.0), (0.8, -0.4)])
def test_a_textured_moving_patch_does_not_pull_the_estimate(pan):
    """The camera is still (or pans): the estimate follows the background, not the
    patch, which moves 2 px/frame and is the most textured thing in view. Plain phase
    correlation is pulled by it (that is the check that the scene can show a pull)."""
    bg = textured(4, std=6.0)      # weak background texture: the patch dominates
    frames = _kicking_patch_frames(25, bg, pan=pan)
    truth = -np.array(pan) * (len(frames) - 1)
    lk, src = track(EgoMotion("lk"), frames)
    assert np.abs(lk - truth).max() < 1.0
    assert src[1:].count("lk") >= 20
    pc, _ = track(EgoMotion("pc"), frames)
    assert np.abs(pc - truth).max() > 3.0


def test_excluded_discs_are_left_out():
    """A large rigid textured block moving over a background with texture in a few
    places only: more points sit on the block than on the background, so the consensus
    follows the block, unless the block's disc (a detection) is excluded. (Eight
    background points: min_points is lowered to 6 for this scene.)"""
    rng = np.random.default_rng(5)
    bg = np.full((SH + 80, SW + 80), 100.0, np.float32)
    for x, y in [(45, 45), (125, 45), (45, 105), (125, 105), (85, 45), (85, 105), (45, 75),
                 (125, 75)]:
        bg[y - 5:y + 5, x - 5:x + 5] += smooth(rng, 10, 10, 2, 25.0, 0.0)
    block = smooth(rng, 40, 50, 3, 30.0, 0.0)
    frames = []
    for i in range(12):
        img = crop(bg, 40, 40).copy()
        x0 = 23 + i                                     # block moves +1 px/frame
        img[16:56, x0:x0 + 50] += block
        frames.append(noisy(img, rng, 0.3))
    free, _ = track(EgoMotion("lk", min_points=6), frames)
    assert free[0] > 5.0                                # followed the block
    # the previous frame's detection: the block's centre then, radius 32 px
    discs = [[(23 + 25 + max(i - 1, 0), 36, 32.0)] for i in range(len(frames))]
    masked, src = track(EgoMotion("lk", min_points=6), frames, discs)
    assert np.abs(masked).max() < 1.0
    assert src[1:].count("lk") == len(frames) - 1


# --------------------------------------------------------------------------- fallback

def test_a_low_texture_frame_gives_no_shift_or_the_phase_correlation_fallback():
    """Texture in one direction only (vertical bars of random width and brightness, no
    corners for LK): the texture gate keeps no points, so by default there is no
    measurement (None: the detector keeps its offset); with fallback="pc" phase
    correlation gives the shift across the bars (measured within 0.15 px). Hazy open water
    (a brightness gradient, one faint blob, noise) and a featureless frame give None or a
    small finite shift, never an exception."""
    rng = np.random.default_rng(6)
    yy, xx = np.mgrid[0:SH + 80, 0:SW + 80].astype(np.float32)
    prof = cv2.resize(rng.standard_normal((1, 60)).astype(np.float32), (SW + 80, 1),
                      interpolation=cv2.INTER_CUBIC)
    bars = np.repeat(100 + 15 * prof, SH + 80, axis=0)
    frames = [noisy(crop(bars, 40 + 0.7 * i, 40 + 0.3 * i), rng, 0.3) for i in range(8)]
    est = EgoMotion("lk")
    for i, f in enumerate(frames):
        assert est.update(f) is None
        assert est.last_source == "none"
    est = EgoMotion("lk", fallback="pc")
    got = []
    for i, f in enumerate(frames):
        d = est.update(f)
        if i:
            assert est.last_source == "pc"
            got.append(d)
    assert all(d is not None for d in got)
    assert np.abs(np.array(got)[:, 0] + 0.7).max() < 0.25
    haze = 90 + 0.3 * yy - 25 * np.exp(-((xx - 90) ** 2 + (yy - 80) ** 2) / (2 * 8.0 ** 2))
    for img in (haze, np.full_like(haze, 80.0)):
        for fallback in ("none", "pc"):
            est = EgoMotion("lk", fallback=fallback)
            for i in range(6):
                d = est.update(noisy(crop(img, 40 + 0.5 * i, 40), rng, 0.3))
                assert d is None or (np.all(np.isfinite(d)) and np.abs(d).max() < 1.5)
                if i:
                    assert est.last_source in ("pc", "none")


def test_first_frame_size_change_and_input_checks():
    est = EgoMotion("lk")
    big = textured(7)
    assert est.update(crop(big, 40, 40)) is None
    assert est.update(crop(big, 41, 40)) is not None
    assert est.update(crop(big, 41, 40, 80, 60)) is None      # new size: start over
    assert est.last_source == "none"
    est.reset()
    assert est.update(crop(big, 40, 40)) is None
    with pytest.raises(ValueError):
        est.update(np.zeros((4, 4, 3), np.float32))
    with pytest.raises(ValueError):
        EgoMotion("optical-flow")
    with pytest.raises(ValueError):
        EgoMotion("lk", fallback="zero")


# --------------------------------------------------------------------------- detector

def _detector_scene(seed=0, w=384, h=288, speed=38.0, seconds=4.5):
    """The detector tests' case: static camera, smooth background, one kicking 30x15 px
    textured patch moving ``speed`` source px/s."""
    rng = np.random.default_rng(seed)
    bg = smooth(rng, h, w, 12, 15.0)
    tex = smooth(rng, 32, 32, 4, 15.0, 0.0)
    frames = []
    for i in range(int(seconds * 10)):
        t = i / 10.0
        img = bg.copy()
        osc = math.sin(2 * math.pi * 1.5 * t)
        cx, cy = w / 2 - speed * seconds * 0.6 + speed * t, h / 2
        ax, ay = 30 * (1 + 0.2 * osc), 15 * (1 - 0.1 * osc)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        mask = np.clip(1.5 - ((xx - cx) / ax) ** 2 - ((yy - cy) / ay) ** 2, 0, 1)
        tt = tex[(yy - cy).astype(int) % 32, (xx - cx).astype(int) % 32]
        img += (-45.0 * (1 + 0.5 * osc) + tt) * mask
        img += rng.standard_normal(img.shape).astype(np.float32) * 2.0
        frames.append((100.0 + t, np.clip(img, 0, 255).astype(np.uint8)))
    return frames


def test_detector_ego_does_not_follow_the_kicking_patch():
    """In the detector: with ego_method=lk the camera estimate stays near zero while the
    patch crosses (measured 0.1 working px); phase correlation drifts with it (measured
    37 px over 4.5 s, half the patch's own travel)."""
    frames = _detector_scene()
    drift = {}
    for method in ("lk", "pc"):
        det = DirectionalDetector(DetectorConfig(ego_method=method))
        for s, img in frames:
            det.process(img, s)
        drift[method] = float(np.abs(det._ego).max())
    assert drift["lk"] < 2.0
    assert drift["pc"] > 8.0


def test_ego_method_is_validated_and_a_change_resets():
    with pytest.raises(ValueError):
        DetectorConfig(ego_method="flow").check()
    det = DirectionalDetector(DetectorConfig(ego_method="pc"))
    assert det._egom.method == "pc"
    det.set_config(DetectorConfig(ego_method="lk"))
    assert det._egom.method == "lk"

