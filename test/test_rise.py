"""RiseCue: bright structure that keeps rising against the scene turns the cue on, and
nothing else does; the kick map lowers its threshold next to it only while it holds no
detection."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from diver_follow.detector import rise
from diver_follow.detector.config import DetectorConfig
from diver_follow.detector.facade import DirectionalDetector
from diver_follow.detector.rise import RiseCue

W, H = 320, 240
FPS = 10.0
#: eight bright dots in a cluster (offsets from its centre, px)
DOTS = [(-12, -8), (0, -14), (12, -6), (-8, 6), (6, 8), (14, 14), (-14, 16), (2, 22)]


def _texture(seed: int, w: int, h: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.uniform(80, 140, (h // 4, w // 4)).astype(np.float32)
    return cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)


BACKGROUND = _texture(3, W, H + 400)


def _frame(cx: float, cy: float, scroll: float = 0.0, dots=DOTS) -> np.ndarray:
    """The background scrolled up by ``scroll`` px, with bright 3x3 dots around (cx, cy)."""
    s = int(round(scroll))
    img = BACKGROUND[200 + s:200 + s + H].copy()
    for dx, dy in dots:
        x, y = int(round(cx + dx)), int(round(cy + dy))
        if 1 <= x < W - 1 and 1 <= y < H - 1:
            img[y - 1:y + 2, x - 1:x + 2] = 250.0
    return np.clip(img, 0, 255).astype(np.uint8)


def _run(frames, scale=(1.0, 1.0), shifts=None, fps=FPS):
    cue = RiseCue()
    out = []
    for i, img in enumerate(frames):
        out.append(cue.step(img, i / fps, scale, shifts[i] if shifts else (0.0, 0.0)))
    return cue, out


def _path(vx: float, vy: float, n: int = 30, x0: float = 160.0, y0: float = 200.0):
    return [(x0 + vx * i, y0 + vy * i) for i in range(n)]


def test_dots_rising_for_a_second_turn_the_cue_on_at_their_cluster():
    path = _path(0.0, -5.0)                       # 50 px/s up = 0.16 widths/s
    cue, out = _run([_frame(x, y) for x, y in path])
    first = next(i for i, o in enumerate(out) if o is not None)
    # on only once the rate has held for PERSIST_S (and the first step has no flow)
    assert first / FPS >= rise.PERSIST_S
    assert first / FPS <= rise.PERSIST_S + 0.5
    x, y = out[-1]
    cx, cy = path[-2]                              # the points are where they rose from
    assert abs(x - cx) <= 0.15 * W and abs(y - cy) <= 0.15 * W
    assert cue.rate >= rise.MIN_RATE


def test_the_centre_is_in_source_px():
    path = _path(0.0, -5.0)
    _, half = _run([_frame(x, y) for x, y in path], scale=(0.5, 0.5))
    _, same = _run([_frame(x, y) for x, y in path], scale=(1.0, 1.0))
    assert half[-1] is not None and same[-1] is not None
    assert half[-1] == pytest.approx((2 * same[-1][0], 2 * same[-1][1]), abs=1e-6)


@pytest.mark.parametrize("vx, vy", [(0.0, 5.0),      # sinking
                                    (5.0, 0.0),      # sideways
                                    (6.0, -2.0),     # more sideways than up
                                    (0.0, -0.5),     # too slow: 5 px/s
                                    (0.0, 0.0)])     # still
def test_dots_that_do_not_rise_never_turn_it_on(vx, vy):
    _, out = _run([_frame(x, y) for x, y in _path(vx, vy, x0=100.0, y0=120.0)])
    assert all(o is None for o in out)


def test_a_camera_tilting_down_moves_everything_up_and_is_not_rising():
    # the scene and the dots move up together by 5 px a frame: nothing rises against it
    frames = [_frame(160.0, 200.0 - 5.0 * i, scroll=5.0 * i) for i in range(30)]
    _, out = _run(frames, shifts=[(0.0, -5.0)] * 30)
    assert all(o is None for o in out)
    _, blind = _run(frames)                       # without the scene's shift it would rise
    assert blind[-1] is not None


def test_at_30_fps_it_steps_every_third_frame_with_the_shifts_summed():
    n = 90
    frames = [_frame(160.0, 200.0 - 5.0 * i / 3, scroll=5.0 * i / 3) for i in range(n)]
    shifts = [(0.0, -5.0 / 3)] * n
    _, out = _run(frames, shifts=shifts, fps=30.0)
    assert all(o is None for o in out)
    rising = [_frame(x, y) for x, y in _path(0.0, -5.0 / 3, n=n)]
    cue, out = _run(rising, fps=30.0)
    assert out[-1] is not None
    assert len(cue._hist) == 11                   # 1 s of steps 0.1 s apart, both ends


def test_one_rising_dot_is_too_few():
    _, out = _run([_frame(x, y, dots=[(0, 0)]) for x, y in _path(0.0, -5.0)])
    assert all(o is None for o in out)


def test_a_pause_of_the_rise_restarts_the_persistence():
    path = _path(0.0, -5.0, n=12)
    frames = [_frame(x, y) for x, y in path]
    x, y = path[-1]
    frames += [_frame(x, y)] * 12                  # the dots stop for 1.2 s
    frames += [_frame(x, y - 5.0 * i) for i in range(1, 9)]   # and rise 0.8 s again
    _, out = _run(frames)
    assert all(o is None for o in out[-8:])


def test_a_new_image_size_and_float_frames_are_taken():
    cue = RiseCue()
    cue.step(_frame(160, 200), 0.0, (1.0, 1.0))
    assert cue.step(np.zeros((100, 150), np.float32), 0.1, (1.0, 1.0)) is None
    img = _frame(160, 200).astype(np.float32)
    img[0, 0] = np.nan
    assert cue.step(img, 0.2, (1.0, 1.0)) is None
    assert cue.step(img, 0.1, (1.0, 1.0)) is None     # time going back: starts afresh
    assert len(cue._hist) == 1


def _peaks_with(rise_at, prev, threshold=7.0, rise_threshold=2.5, other=0.0):
    """The map mode's peaks on a smoothed map with one bump of 3.0 in the middle (and one of
    ``other`` in a corner), the rising cluster (source px) at ``rise_at`` and ``prev`` the
    previous frame's detections."""
    det = DirectionalDetector(DetectorConfig(map_threshold=threshold,
                                             rise_threshold=rise_threshold))
    for i in range(3):
        det.process(_frame(160, 120), i / FPS)
    mode = det._mode
    mw, mh = mode.win.map_size
    smap = np.zeros((mh, mw), np.float32)
    smap[mh // 2, mw // 2] = 3.0
    smap[4, 4] = other
    mode.rise, mode.prev = rise_at, prev
    return mode._peaks(smap)


def test_the_map_takes_a_low_peak_next_to_the_rising_cluster_only():
    sw, sh = W, H
    assert len(_peaks_with((sw / 2, sh / 2), [])) == 1          # next to it: detected
    assert _peaks_with(None, []) == []                          # no cue: below threshold
    assert _peaks_with((10.0, 10.0), []) == []                  # the cue far away
    assert _peaks_with((sw / 2, sh / 2), [], rise_threshold=3.5) == []


def test_the_cue_never_competes_with_a_held_detection():
    assert _peaks_with((W / 2, H / 2), [(0, 0)]) == []


def test_the_cue_adds_nothing_to_a_frame_with_a_detection():
    peaks = _peaks_with((W / 2, H / 2), [], other=8.0)
    assert [(mx, my) for mx, my, *_ in peaks] == [(4, 4)]


def test_rise_threshold_at_or_above_map_threshold_turns_the_stage_off():
    det = DirectionalDetector(DetectorConfig(rise_threshold=7.0, map_threshold=7.0))
    for i in range(5):
        det.process(_frame(160, 200 - 5 * i), i / FPS)
    assert det._mode.rise is None
    assert det._rise.rate == 0.0 and det._rise.centre is None



def _up2(img: np.ndarray) -> np.ndarray:
    return cv2.resize(img, (2 * W, 2 * H), interpolation=cv2.INTER_LINEAR)


def test_a_wide_frame_is_reduced_and_the_scene_shift_converted_from_source_px():
    # a 640 px hold image of a 1280 px source (scale 0.5): one 320 px unit = 4 source px.
    # The scene scrolls up 5 units a frame (20 source px) and the dots rise 10 units: they
    # rise against the scene only if the 20 source px are taken as 5 units.
    n = 20
    frames = [_up2(_frame(160.0, 220.0 - 10.0 * i, scroll=5.0 * i)) for i in range(n)]
    cue, out = _run(frames, scale=(0.5, 0.5), shifts=[(0.0, -20.0)] * n)
    assert out[-1] is not None
    x, y = out[-1]
    assert 4 * 100 <= x <= 4 * 220 and y <= 4 * 240      # source px, near the dots' column
    # the same dots moving with the scene (all 10 units a frame): nothing rises against it
    frames = [_up2(_frame(160.0, 220.0 - 10.0 * i, scroll=10.0 * i)) for i in range(n)]
    _, out = _run(frames, scale=(0.5, 0.5), shifts=[(0.0, -40.0)] * n)
    assert all(o is None for o in out)


def test_a_repeated_stamp_keeps_the_history():
    cue = RiseCue()
    for i, (x, y) in enumerate(_path(0.0, -5.0, n=5)):
        cue.step(_frame(x, y), i / FPS, (1.0, 1.0))
    cue.step(_frame(160, 170), 4 / FPS, (1.0, 1.0))
    assert len(cue._hist) == 5


def test_the_detector_runs_the_cue_on_its_frames_and_mutes_it_while_a_hold_is_active():
    from diver_follow.detector.hold import HoldState

    det = DirectionalDetector(DetectorConfig())
    path = _path(0.0, -5.0, n=25)
    for i, (x, y) in enumerate(path):
        det.process(_frame(x, y), i / FPS)
    assert det._mode.rise is not None              # the dots rose against a still scene
    assert abs(det._mode.rise[0] - 160.0) <= 0.15 * W
    det._hold.hold.state = HoldState(100.0, 100.0, 50.0, 50.0, 2.4, 8.0)
    det.process(_frame(160.0, 70.0), 2.5)
    assert det._mode.rise is None                  # used only while nothing is held
    det._hold.hold.state = None
    det.set_config(DetectorConfig(rise_threshold=7.0))
    det.process(_frame(160.0, 65.0), 2.6)
    assert det._mode.rise is None and det._rise.centre is None   # turned off live
