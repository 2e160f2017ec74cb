"""detector.reduce: the working image is the direct INTER_AREA resize; the hold's image is
the first 2x2-mean halving at most HOLD_MAX_WIDTH wide."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from diver_follow.detector.reduce import HOLD_MAX_WIDTH, MIN_SIDE, Reducer, level_sizes


@pytest.mark.parametrize("src, want", [
    ((768, 576), [(768, 576), (384, 288)]),
    ((640, 480), [(640, 480), (320, 240)]),
    ((1280, 720), [(1280, 720), (640, 360), (320, 180)]),
    ((1920, 1080), [(1920, 1080), (960, 540), (480, 270)]),
    ((481, 361), [(481, 361), (240, 180)]),
    ((320, 240), [(320, 240)]),
    ((4000, 12), [(4000, 12)]),                 # a halving would be under MIN_SIDE high
])
def test_level_sizes(src, want):
    assert level_sizes(src, HOLD_MAX_WIDTH) == want
    assert all(min(s) >= MIN_SIDE or s == src for s in want)


@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_reduce_work_image_is_the_direct_resize_and_hold_the_2x2_mean(dtype):
    rng = np.random.default_rng(3)
    img = rng.uniform(0, 255, (576, 768)).astype(dtype)
    red = Reducer((768, 576), (192, 144))
    work, small, scale = red.reduce(img)
    direct = cv2.resize(img, (192, 144), interpolation=cv2.INTER_AREA).astype(np.float32)
    assert work.dtype == np.float32 and np.array_equal(work, direct)
    mean = img.astype(np.float64).reshape(288, 2, 384, 2).mean(axis=(1, 3))
    assert small.shape == (288, 384) and small.dtype == dtype
    assert np.abs(small - mean).max() <= (0.5 if dtype == np.uint8 else 1e-3)
    assert scale == (0.5, 0.5)
    work2, none, _ = red.reduce(img, hold=False)
    assert none is None and np.array_equal(work2, work)


def test_reduce_never_hands_back_the_callers_array():
    """The hold keeps its image as the next frame's previous one: a caller reusing its
    buffer must not change it, even when the source is the hold's level."""
    img = np.full((144, 192), 7.0, np.float32)
    work, small, scale = Reducer((192, 144), (192, 144)).reduce(img)
    assert scale == (1.0, 1.0) and small is not img and np.array_equal(small, img)
    work[0, 0] = small[0, 1] = 99.0
    assert img[0, 0] == 7.0 and img[0, 1] == 7.0


def test_odd_sizes_halve_exactly_without_the_last_row_and_column():
    rng = np.random.default_rng(5)
    img = rng.uniform(0, 255, (1081, 1921)).astype(np.uint8)
    red = Reducer((1921, 1081), (192, 108))
    assert red.sizes == [(1921, 1081), (960, 540), (480, 270)]
    _, small, (kx, ky) = red.reduce(img)
    mean = img[:1080, :1920].astype(np.float64).reshape(270, 4, 480, 4).mean(axis=(1, 3))
    assert small.shape == (270, 480)
    assert np.abs(small - mean).max() <= 1.0    # two 8-bit roundings
    assert (kx, ky) == (480 / 1921, 270 / 1081)
