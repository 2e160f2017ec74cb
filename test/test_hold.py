"""KickHold: a confirmed kick is held between kicks by median flow, and only then."""

from __future__ import annotations

import numpy as np
import pytest

from diver_follow.detector.hold import KickHold

W, H = 320, 240


def _texture(seed: int, w: int, h: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    import cv2

    noise = rng.uniform(0, 255, (h // 4, w // 4)).astype(np.float32)
    return cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)


BACKGROUND = _texture(1, W, H)
PATCH = _texture(2, 60, 60) * 0.5 + 60.0      # darker textured "diver"


def _frame(px: float, py: float) -> np.ndarray:
    """The static background with the patch's top-left corner at whole px (px, py)."""
    img = BACKGROUND.copy()
    x, y = int(round(px)), int(round(py))
    img[y:y + 60, x:x + 60] = PATCH
    return np.clip(img, 0, 255).astype(np.uint8)


def _kick(px, py):
    return [(px + 30.0, py + 30.0, 60.0, 60.0, 9.0)]


def _confirm(hold: KickHold, px=80.0, py=90.0, t0=0.0):
    for i in range(3):
        hold.step(_frame(px, py), t0 + 0.1 * i, _kick(px, py))


def test_hold_follows_the_patch_after_the_kick_stops():
    hold = KickHold(max_s=8.0, confirm=3)
    _confirm(hold)
    assert hold.active
    px, py = 80.0, 90.0
    out = None
    for i in range(20):                            # 2 px/frame right, 1 px/frame down
        px, py = px + 2.0, py + 1.0
        out = hold.step(_frame(px, py), 0.3 + 0.1 * i, [])
        assert out is not None
    assert out.cx == pytest.approx(px + 30.0, abs=3.0)
    assert out.cy == pytest.approx(py + 30.0, abs=3.0)


def test_a_single_kick_starts_no_hold():
    hold = KickHold(max_s=8.0, confirm=3)
    assert hold.step(_frame(80, 90), 0.0, _kick(80, 90)) is None
    assert not hold.active
    assert hold.step(_frame(80, 90), 0.1, []) is None


def test_kicks_far_apart_do_not_confirm_each_other():
    hold = KickHold(max_s=8.0, confirm=3)
    for i, (px, py) in enumerate([(10, 10), (200, 10), (10, 150)]):
        hold.step(_frame(px, py), 0.1 * i, _kick(px, py))
    assert not hold.active


def test_the_hold_ends_max_s_after_the_last_kick_inside_it():
    hold = KickHold(max_s=1.0, confirm=3)
    _confirm(hold)                                 # last kick at t = 0.2 s
    assert hold.step(_frame(80, 90), 1.0, []) is not None
    assert hold.step(_frame(80, 90), 1.3, []) is None
    assert not hold.active


def test_a_kick_inside_the_hold_recentres_it_and_restarts_its_clock():
    hold = KickHold(max_s=1.0, confirm=3)
    _confirm(hold)
    hold.step(_frame(80, 90), 1.0, [(115.0, 125.0, 60.0, 60.0, 5.0)])
    assert hold.state.cx == 115.0 and hold.state.kick_stamp == 1.0
    assert hold.step(_frame(80, 90), 1.9, []) is not None


def test_a_featureless_frame_ends_the_hold():
    hold = KickHold(max_s=8.0, confirm=3)
    _confirm(hold)
    flat = np.full((H, W), 90, np.uint8)
    assert hold.step(flat, 0.3, []) is None
    assert not hold.active


def test_a_kick_elsewhere_keeps_the_hold_reported():
    hold = KickHold(max_s=8.0, confirm=3)
    _confirm(hold)
    out = hold.step(_frame(80, 90), 0.3, [(290.0, 20.0, 30.0, 30.0, 8.0)])
    assert out is not None and out.cx == pytest.approx(110.0, abs=2.0)


def test_float_frames_with_nan_do_not_break_the_hold():
    hold = KickHold(max_s=8.0, confirm=3)
    _confirm(hold)
    img = _frame(80, 90).astype(np.float32)
    img[0, :10] = np.nan
    out = hold.step(img, 0.3, [])
    assert out is not None and np.isfinite(out.cx) and np.isfinite(out.cy)


@pytest.mark.parametrize("threads", [1, 2])
def test_corners_on_the_crop_equal_those_on_the_whole_frame(threads):
    """box_corners searches a crop (row 0 down, columns from a multiple of CORNER_ALIGN)
    that must give exactly cv2.goodFeaturesToTrack's points on the whole masked frame: on
    a platform where OpenCV's eigenvalues depend on the crop differently, this fails."""
    import cv2

    from diver_follow.detector.hold import _CORNERS, box_corners

    rng = np.random.default_rng(7)
    old = cv2.getNumThreads()
    cv2.setNumThreads(threads)
    try:
        for it in range(300):
            w, h = ((320, 240), (213, 160), (320, 180))[it % 3] if it % 4 else \
                (int(rng.integers(24, 321)), int(rng.integers(24, 241)))
            img = _texture(100 + it, w, h) if it % 5 else rng.uniform(0, 255, (h, w))
            img = np.clip(img, 0, 255).astype(np.uint8)
            x0, y0 = int(rng.integers(0, w - 4)), int(rng.integers(0, h - 4))
            x1, y1 = int(rng.integers(x0 + 4, w + 1)), int(rng.integers(y0 + 4, h + 1))
            mask = np.zeros_like(img)
            mask[y0:y1, x0:x1] = 255
            want = cv2.goodFeaturesToTrack(img, mask=mask, **_CORNERS)
            got = box_corners(img, x0, x1, y0, y1)
            assert (want is None) == (got is None), (it, w, h, x0, x1, y0, y1)
            if want is not None:
                assert np.array_equal(want, got), (it, w, h, x0, x1, y0, y1)
    finally:
        cv2.setNumThreads(old)


def test_the_hold_follows_in_source_px_on_the_reducers_half_size_image():
    """A 640x480 source: the detector hands the hold its 320x240 pyramid level and the
    scale 0.5; the held centre is reported in source px."""
    import cv2

    from diver_follow.detector.reduce import Reducer

    red = Reducer((2 * W, 2 * H), (192, 144))
    assert red.hold_scale == (0.5, 0.5)
    hold = KickHold(max_s=8.0, confirm=3)

    def big(px, py):
        return cv2.resize(_frame(px, py), (2 * W, 2 * H), interpolation=cv2.INTER_NEAREST)

    def kick(px, py):
        return [(2 * px + 60.0, 2 * py + 60.0, 120.0, 120.0, 9.0)]

    for i in range(3):
        _, small, scale = red.reduce(big(80, 90))
        hold.step(small, 0.1 * i, kick(80, 90), scale, (2 * W, 2 * H))
    assert hold.active
    px, py = 80.0, 90.0
    for i in range(15):
        px, py = px + 2.0, py + 1.0
        _, small, scale = red.reduce(big(px, py))
        out = hold.step(small, 0.3 + 0.1 * i, [], scale, (2 * W, 2 * H))
        assert out is not None
    assert out.cx == pytest.approx(2 * px + 60.0, abs=5.0)
    assert out.cy == pytest.approx(2 * py + 60.0, abs=5.0)
