"""Tests of the pure directional Fourier detector (diver_follow.detector).

Frames are generated here: a smooth random background and a textured elliptical patch
whose brightness and shape oscillate at the kick frequency (the "diver"), plus negatives
(off-band oscillation, rigid motion, flicker, noise, lane markers under a camera pan).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from diver_follow.params import ParamError, build_config
from diver_follow.detector import (DETECTOR_PARAMS, STATUS_OK, DetectorConfig,
                                  DirectionalDetector, Reference, SpectraResult,
                                  bhattacharyya, build_reference, default_reference_path,
                                  direction_set, load_reference, save_reference)
from diver_follow.detector.bands import band_tables
from diver_follow.detector.probes import Probes

W, H = 384, 288          # source size used by most tests (work image 192x144)
T0 = 100.0               # first stamp


# --------------------------------------------------------------------------- frames

def smooth(rng, h, w, scale, std, mean=100.0):
    t = rng.standard_normal((max(2, h // scale), max(2, w // scale))).astype(np.float32)
    t = cv2.resize(t, (w, h), interpolation=cv2.INTER_CUBIC)
    return mean + std * (t - t.mean()) / (t.std() + 1e-9)


class Scene:
    """Background + optional kicking patches; ``frame(t)`` -> uint8 image."""

    def __init__(self, seed=0, size=(W, H), bg_std=15.0, noise=2.0):
        self.rng = np.random.default_rng(seed)
        self.w, self.h = size
        self.bg = smooth(self.rng, self.h, self.w, 12, bg_std)
        self.noise = noise
        self.patches = []      # dicts: start, vel, size, kick_hz, contrast, tex
        self.gain = lambda t: 1.0
        self.offset = lambda t: 0.0

    def add_patch(self, start, vel=(0.0, 0.0), kick_hz=1.5, size=(30.0, 15.0), contrast=-45.0,
                  phase=None):
        """A patch kicking at ``kick_hz`` (or with kick phase ``phase(t)`` in radians)."""
        tex = smooth(self.rng, 32, 32, 4, 15.0, 0.0)
        if phase is None:
            phase = (lambda t, f=kick_hz: 2 * math.pi * f * (t - T0)) if kick_hz else None
        self.patches.append(dict(start=np.asarray(start, float), vel=np.asarray(vel, float),
                                 size=size, phase=phase, contrast=contrast, tex=tex))
        return self

    def centre(self, i, t):
        p = self.patches[i]
        return p["start"] + p["vel"] * (t - T0)

    def frame(self, t):
        img = self.bg.copy()
        for i, p in enumerate(self.patches):
            cx, cy = self.centre(i, t)
            osc = math.sin(p["phase"](t)) if p["phase"] else 0.0
            ax, ay = p["size"][0] * (1 + 0.2 * osc), p["size"][1] * (1 - 0.1 * osc)
            x0, x1 = int(max(0, cx - 2 * ax)), int(min(self.w, cx + 2 * ax + 1))
            y0, y1 = int(max(0, cy - 2 * ay)), int(min(self.h, cy + 2 * ay + 1))
            if x1 <= x0 or y1 <= y0:
                continue
            yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
            mask = np.clip(1.5 - ((xx - cx) / ax) ** 2 - ((yy - cy) / ay) ** 2, 0, 1)
            tex = p["tex"][(yy - cy).astype(int) % 32, (xx - cx).astype(int) % 32]
            img[y0:y1, x0:x1] += (p["contrast"] * (1 + 0.5 * osc) + tex) * mask
        img = img * self.gain(t) + self.offset(t)
        if self.noise:
            img = img + self.rng.standard_normal(img.shape).astype(np.float32) * self.noise
        return np.clip(img, 0, 255).astype(np.uint8)


def stripes(period=60.0, hz=1.5, angle_deg=0.0, shake=0.0, seed=0, size=(W, H)):
    """Lane markers (dark bars) scrolling under a camera pan at ``period * hz`` px/s."""
    w, h = size
    rng = np.random.default_rng(seed)
    n = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    proj = xx * n[0] + yy * n[1]

    def frame(t):
        off = period * hz * (t - T0) + shake * math.sin(2 * math.pi * 1.5 * (t - T0))
        ph = np.mod((proj - off) / period, 1.0)
        bars = np.clip((np.abs(ph - 0.5) - 0.325) * 8, 0, 1)
        img = 140 - 60 * bars + rng.standard_normal((h, w)).astype(np.float32) * 2
        return np.clip(img, 0, 255).astype(np.uint8)
    return frame


def stamps(fps, seconds, drop=0.0, seed=1):
    t = T0 + np.arange(int(round(fps * seconds))) / fps
    if drop:
        keep = np.random.default_rng(seed).random(len(t)) >= drop
        keep[:2] = True
        t = t[keep]
    return t


def run(frame, ts, cfg=None, det=None):
    det = det or DirectionalDetector(cfg or DetectorConfig())
    return det, [det.process(frame(t), t) for t in ts]


def done(results, settle=0.0):
    """The results, without the first ``settle`` seconds after the bootstrap (candidates
    need min_persistence_s of evidence)."""
    res = [r for r in results if r is not None]
    return [r for r in res if r.stamp >= res[0].stamp + settle - 1e-9] if res else res


SETTLE = DetectorConfig().min_persistence_s


# --------------------------------------------------------------------------- config


def test_config_fields_are_the_parameter_table():
    names = [s.name for s in DETECTOR_PARAMS]
    assert [f.name for f in dataclasses.fields(DetectorConfig)] == names
    cfg = build_config(DetectorConfig, DETECTOR_PARAMS, {})
    for spec in DETECTOR_PARAMS:
        want = tuple(spec.default) if isinstance(spec.default, list) else spec.default
        assert getattr(cfg, spec.name) == want, spec.name
    assert cfg == DetectorConfig()
    cfg = build_config(DetectorConfig, DETECTOR_PARAMS, {"band_lo_hz": 1, "scoring": "ratio"})
    assert cfg.band_lo_hz == 1.0 and cfg.scoring == "ratio"


@pytest.mark.parametrize("values, words", [
    ({"band_lo_hz": 2.0, "band_hi_hz": 1.5}, "band_lo_hz"),
    ({"band_hi_hz": 6.0}, "similarity_max_hz"),
    ({"window_s": 1.0, "min_band_bins": 3}, "min_band_bins"),
    ({"scoring": "magic"}, "scoring"),
    ({"anchors_x": 0}, "anchors_x"),
    ({"trajectory_lengths": [0.1, 2.0]}, "trajectory_lengths"),
    ({"no_such_key": 1}, "unknown"),
])
def test_config_validation_errors(values, words):
    with pytest.raises(ParamError, match=words):
        build_config(DetectorConfig, DETECTOR_PARAMS, values)


def test_config_check_is_a_value_error():
    with pytest.raises(ValueError, match="band_lo_hz"):
        DetectorConfig(band_lo_hz=3.0, band_hi_hz=2.0).check()
    DetectorConfig().check()


# --------------------------------------------------------------------------- shapes, bootstrap


def test_bootstrap_then_a_result_every_frame():
    sc = Scene().add_patch((W / 2, H / 2))
    ts = stamps(10, 4.0)
    _, res = run(sc.frame, ts)
    first = next(i for i, r in enumerate(res) if r is not None)
    assert first == 19                       # 2 s window at 10 fps: 20 frames
    assert all(r is not None for r in res[first:])
    r = res[-1]
    assert isinstance(r, SpectraResult)
    assert [f.name for f in dataclasses.fields(SpectraResult)] == [
        "stamp", "image_size", "freqs", "start", "end", "centre", "direction", "velocity",
        "amplitude", "band_energy", "ratio", "similarity", "kick_hz", "score", "candidates",
        "frame_rate", "status", "maps"]
    k, f = r.amplitude.shape
    cfg = DetectorConfig()
    assert k == cfg.anchors_x * cfg.anchors_y * 17
    assert r.image_size == (W, H) and r.stamp == ts[-1]
    assert r.freqs.dtype == np.float32 and r.freqs.shape == (f,)
    assert np.allclose(r.freqs, 0.5 * np.arange(1, f + 1), atol=1e-4)   # DC removed, 0.5 Hz
    assert r.freqs[-1] == pytest.approx(5.0, abs=1e-4)                   # up to Nyquist
    for name in ("start", "end", "centre", "velocity"):
        assert getattr(r, name).shape == (k, 2) and getattr(r, name).dtype == np.float32
    for name in ("band_energy", "ratio", "similarity", "kick_hz", "score"):
        assert getattr(r, name).shape == (k,) and getattr(r, name).dtype == np.float32
    assert r.direction.dtype == np.int32 and set(r.direction) == set(range(17))
    assert r.candidates.dtype == np.int32
    assert np.all((r.similarity >= 0) & (r.similarity <= 1))
    assert r.frame_rate == pytest.approx(10.0, rel=1e-6)
    assert r.status == STATUS_OK


def test_directions_geometry():
    dirs = direction_set(DetectorConfig())
    assert len(dirs) == 17
    assert dirs[-1].name == "toward-away" and dirs[-1].velocity == (0.0, 0.0)
    for d in dirs[:-1]:
        assert math.hypot(*d.velocity) == pytest.approx(1.0)
    paper = direction_set(DetectorConfig(layout="paper"))
    assert paper[0].name == "left-to-right"
    assert paper[0].start[0] < 0.2 and paper[0].end[0] > 0.8   # edge to edge
    assert len(DirectionalDetector().directions()) == 17


def test_duplicate_stamp_and_input_checks():
    det = DirectionalDetector()
    img = Scene().frame(T0)
    assert det.process(img, T0) is None
    assert det.process(img, T0) is None          # duplicate ignored
    with pytest.raises(ValueError):
        det.process(np.zeros((10, 10, 3), np.uint8), T0 + 1)
    with pytest.raises(ValueError):
        det.process(img, float("nan"))


# --------------------------------------------------------------------------- detection


def best(r):
    return int(r.candidates[0]) if len(r.candidates) else None


def near(r, k, xy, tol=(45.0, 30.0)):
    return abs(r.centre[k, 0] - xy[0]) <= tol[0] and abs(r.centre[k, 1] - xy[1]) <= tol[1]


# The default map mode, with its directional seeds (``map_seeds``), finds the patch moving
# along each of the 17 directions; without the seeds it finds none of the moving ones
# (docs/detector.md, "kickmap and probes").
MOVING_DIRECTIONS = [d for d in range(17) if d != 16]


def _moving_patch(d, cfg):
    dirs = direction_set(cfg, W, H)
    dx = (dirs[d].end[0] - dirs[d].start[0]) * W / cfg.window_s      # source px/s
    dy = (dirs[d].end[1] - dirs[d].start[1]) * H / cfg.window_s
    dur = 4.5
    start = (W / 2 - dx * dur * 0.6, H / 2 - dy * dur * 0.6)
    sc = Scene(seed=d).add_patch(start, vel=(dx, dy))
    _, res = run(sc.frame, stamps(10, dur), cfg)
    res = done(res, SETTLE)
    found = agree = 0
    for r in res:
        k = best(r)
        if k is None or not near(r, k, sc.centre(0, r.stamp)):
            continue
        found += 1
        v = dirs[r.direction[k]]
        vc = np.subtract(v.end, v.start) * (W, H) / cfg.window_s
        agree += np.hypot(*(vc - (dx, dy))) <= 0.55 * max(np.hypot(dx, dy), 20.0)
    return len(res), found, agree


@pytest.mark.parametrize("d", range(17))
def test_kicking_patch_found_along_each_direction_by_the_map(d):
    """The issue's test, with the default configuration: found, and in that direction."""
    n, found, agree = _moving_patch(d, DetectorConfig())
    assert n > 0 and found >= 0.9 * n
    assert agree >= 0.5 * found


@pytest.mark.parametrize("d", MOVING_DIRECTIONS[::3])
def test_stationary_map_alone_misses_a_moving_patch(d):
    """What the directional seeds add: with map_seeds=0 the default threshold finds
    nothing moving (the limit documented above)."""
    n, found, _ = _moving_patch(d, DetectorConfig(map_seeds=0))
    assert n > 0 and found <= 0.1 * n


def test_directional_seed_evidence_follows_the_patch():
    """The seeds' evidence is written into the raw map at the moving patch: its value there
    reaches the default threshold while the stationary, faded score stays far below."""
    cfg = DetectorConfig()
    dirs = direction_set(cfg, W, H)
    dx = (dirs[2].end[0] - dirs[2].start[0]) * W / cfg.window_s
    dy = (dirs[2].end[1] - dirs[2].start[1]) * H / cfg.window_s
    sc = Scene(seed=2).add_patch((W / 2, H / 2 - dy * 2.0), vel=(dx, dy))
    det = DirectionalDetector(cfg)
    det0 = DirectionalDetector(dataclasses.replace(cfg, map_seeds=0))
    for t in stamps(10, 3.5):
        det.process(sc.frame(t), t)
        det0.process(sc.frame(t), t)
    cx, cy = sc.centre(0, t)
    mh, mw = det.last_metrics["map"].shape
    x0, y0 = int(cx * mw / W), int(cy * mh / H)
    win = (slice(max(0, y0 - 8), y0 + 9), slice(max(0, x0 - 12), x0 + 13))
    seeds = det._mode.seeds
    assert seeds and any(abs(x - x0) <= 12 and abs(y - y0) <= 8 for x, y, _ in seeds)
    assert det.last_metrics["map_raw"][win].max() >= cfg.map_threshold
    assert det0.last_metrics["map_raw"][win].max() < 0.5 * cfg.map_threshold


def test_map_centre_is_pulled_from_the_fin_peak_toward_the_kicking_legs():
    """A strong kicking part (the fins) with a weaker one beside it (the legs): the map
    peaks at the outer end of the strong one; the reported centre is the centroid of the
    kick energy around the peak, so it moves toward the weaker part (the diver's body)."""
    fin, leg = (150.0, 150.0), (200.0, 150.0)
    med = {}
    for radius in (0.0, DetectorConfig().map_centroid_radius):
        sc = Scene(seed=11).add_patch(fin, size=(18.0, 12.0), contrast=-50.0)
        sc.add_patch(leg, size=(22.0, 10.0), contrast=-22.0)
        _, res = run(sc.frame, stamps(10, 4.0), DetectorConfig(map_centroid_radius=radius))
        xy = [r.centre[best(r)] for r in done(res, SETTLE) if best(r) is not None]
        assert len(xy) >= 8
        med[radius] = np.median(xy, axis=0)
        assert abs(med[radius][1] - fin[1]) < 8.0
    peak, centre = med[0.0], med[DetectorConfig().map_centroid_radius]
    assert peak[0] < fin[0] - 5.0          # the peak: the strong part's outer end
    assert centre[0] > peak[0] + 5.0       # pulled toward the legs ...
    assert centre[0] < leg[0]              # ... and still on the strong part's side


def test_two_patches_give_two_candidates():
    sc = Scene(seed=3).add_patch((90, 80)).add_patch((300, 210), kick_hz=1.8)
    ts = stamps(10, 4.0)
    _, res = run(sc.frame, ts)
    r = done(res)[-1]
    assert len(r.candidates) >= 2
    # the map may give one patch two peaks (the two ends of its oscillating outline), so
    # both patches must be among the first four candidates rather than the first two
    hits = [any(near(r, k, xy) for k in r.candidates[:4]) for xy in ((90, 80), (300, 210))]
    assert all(hits)


NEGATIVES = {
    "slow 0.2 Hz": lambda: (Scene(seed=4).add_patch((W / 2, H / 2), kick_hz=0.2).frame, 10),
    "fast 5 Hz": lambda: (Scene(seed=5).add_patch((W / 2, H / 2), kick_hz=5.0).frame, 30),
    "rigid slow": lambda: (Scene(seed=6).add_patch((40, 100), (60, 20), kick_hz=0).frame, 10),
    "rigid fast": lambda: (Scene(seed=7).add_patch((20, 200), (150, -30), kick_hz=0).frame,
                           15),
    "flicker gain": lambda: (_flicker(gain=0.1), 10),
    "flicker offset": lambda: (_flicker(offset=10.0), 30),
    "noise": lambda: (Scene(seed=8, bg_std=0.0, noise=25.0).frame, 10),
    "stripes pan": lambda: (stripes(), 10),
    "stripes pan diagonal shake": lambda: (stripes(50.0, angle_deg=60.0, shake=6.0), 30),
}


def _flicker(gain=0.0, offset=0.0):
    sc = Scene(seed=9, bg_std=20.0)
    sc.gain = lambda t: 1.0 + gain * math.sin(2 * math.pi * 1.5 * (t - T0))
    sc.offset = lambda t: offset * math.sin(2 * math.pi * 1.5 * (t - T0))
    return sc.frame


@pytest.mark.parametrize("name", list(NEGATIVES))
def test_negatives_give_no_candidates(name):
    frame, fps = NEGATIVES[name]()
    _, res = run(frame, stamps(fps, 4.0))
    res = done(res)
    assert res
    assert sum(len(r.candidates) > 0 for r in res) == 0
    assert all(r.status != STATUS_OK for r in res)


def test_ego_motion_follows_a_camera_pan():
    """The global shift estimate tracks a pan of a textured scene (what keeps lane markers
    still in the sampled coordinates); with ego_motion off it stays zero."""
    sc = Scene(seed=10, bg_std=20.0, size=(W + 200, H))
    v = 45.0                                               # source px/s to the right

    def frame(t):
        x0 = int(round(100 - v * (t - T0)))                # content moves +x
        return sc.frame(t)[:, x0:x0 + W]
    ts = stamps(10, 2.0)
    det, _ = run(frame, ts)
    shift_src = det._ego[0] * W / det._geo.work_size[0]
    assert shift_src == pytest.approx(v * (ts[-1] - ts[0]), rel=0.08)
    assert abs(det._ego[1]) < 1.0
    det, _ = run(frame, ts, DetectorConfig(ego_motion=False))
    assert np.all(det._ego == 0)


def test_ego_motion_ignores_a_bright_bubble_sweeping_across_open_water():
    """Generated open-water footage (ocean_diagonal, seed 2, 7.8-9.2 s): an exhaled bubble
    rises fast across a plain, hazy background and wins the phase-correlation peak, a jump
    of several pixels per frame the rest of the frame does not share. Accepted, those
    jumps added up to ~100 working px in 1.4 s (the camera turned < 1 px) and misaligned
    the whole window, so the diver's kick faded for 3 s. The shift is verified against the
    frame and refused."""
    from diver_follow.footage import get_scene
    from diver_follow.footage.render import World
    from diver_follow.image import luminance

    world = World(get_scene("ocean_diagonal"), seed=2)
    world._prev = (7.7, world.scripted_camera(7.7))
    det = DirectionalDetector()
    for i in range(78, 93):
        world.t = i / 10.0
        det.process(luminance(world.render()[0]), world.t)
    assert np.hypot(*det._ego) < 8.0, det._ego


def test_ego_motion_follows_a_fast_pan():
    """A real pan of several pixels per frame is shared by the whole frame and followed."""
    sc = Scene(seed=10, bg_std=20.0, size=(W + 400, H))
    v = 180.0                                              # 4.5 working px per frame

    def pan(t):
        x0 = int(round(300 - v * (t - T0)))
        return sc.frame(t)[:, x0:x0 + W]
    ts = stamps(10, 1.5)
    det, _ = run(pan, ts)
    assert det._ego[0] * W / det._geo.work_size[0] == pytest.approx(v * (ts[-1] - ts[0]),
                                                                      rel=0.08)


@pytest.mark.parametrize("fps, drop, kick", [(10, 0.0, 1.5), (15, 0.0, 1.5), (30, 0.0, 1.5),
                                             (10, 0.0, 1.2), (30, 0.0, 1.8), (10, 0.2, 1.5),
                                             (30, 0.2, 1.3)])
def test_kick_frequency_within_one_bin(fps, drop, kick):
    sc = Scene(seed=11).add_patch((W / 2, H / 2), kick_hz=kick)
    ts = stamps(fps, 4.5, drop=drop)
    _, res = run(sc.frame, ts)
    res = done(res, SETTLE)
    assert len(res) >= 0.25 * len(ts)
    got = [float(r.kick_hz[best(r)]) for r in res if best(r) is not None]
    assert len(got) >= 0.9 * len(res)
    bin_hz = 1.0 / DetectorConfig().window_s
    assert np.all(np.abs(np.array(got) - kick) <= bin_hz)
    assert abs(np.median(got) - kick) <= 0.5 * bin_hz
    assert res[-1].frame_rate == pytest.approx(fps, rel=0.02)


def test_unresolvable_frame_rate_says_why():
    sc = Scene(seed=12).add_patch((W / 2, H / 2))
    _, res = run(sc.frame, stamps(3, 6.0))
    res = done(res)
    assert res
    for r in res:
        assert len(r.candidates) == 0
        assert r.status.startswith("unresolvable") and "Nyquist" in r.status
    assert r.freqs[-1] <= 1.5 + 1e-6


# --------------------------------------------------------------------------- resets


def test_reset_on_resolution_change_and_time_going_back():
    sc = Scene(seed=13).add_patch((W / 2, H / 2))
    small = Scene(seed=13, size=(320, 240)).add_patch((160, 120))
    det, res = run(sc.frame, stamps(10, 2.5))
    assert res[-1] is not None and res[-1].image_size == (W, H)
    t = stamps(10, 2.5)[-1]
    # resolution change: bootstrap again, then results at the new size
    new = [det.process(small.frame(t + 0.1 * (i + 1)), t + 0.1 * (i + 1)) for i in range(22)]
    assert all(r is None for r in new[:19]) and new[-1] is not None
    assert new[-1].image_size == (320, 240)
    # a bag loop: time goes back -> bootstrap again
    back = [det.process(small.frame(T0 + 0.1 * i), T0 + 0.1 * i) for i in range(21)]
    assert all(r is None for r in back[:19]) and back[-1] is not None
    # reset() itself
    det.reset()
    assert det.process(small.frame(T0 + 5), T0 + 5) is None


def test_set_config_thresholds_keep_window_geometry_resets():
    sc = Scene(seed=14).add_patch((W / 2, H / 2))
    ts = stamps(10, 3.0)
    det, res = run(sc.frame, ts[:25])
    assert res[-1] is not None
    assert det.cfg.hold_max_s > 0 and len(res[-1].candidates) > 0
    det.set_config(dataclasses.replace(det.cfg, map_threshold=1e5))
    r = det.process(sc.frame(ts[25]), ts[25])
    assert r is not None                                      # threshold only: no reset
    # the kick is gone; the confirmed detection is held (hold.py) as the one candidate
    assert len(r.candidates) == 1
    det.set_config(dataclasses.replace(det.cfg, hold_max_s=0.0))
    r = det.process(sc.frame(ts[26]), ts[26])
    assert r is not None and len(r.candidates) == 0          # hold off: nothing passes
    det.set_config(dataclasses.replace(det.cfg, anchors_x=5))
    assert det.process(sc.frame(ts[27]), ts[27]) is None     # geometry: reset


# --------------------------------------------------------------------------- paper modes


@pytest.mark.parametrize("scoring", ["ratio", "bhattacharyya"])
def test_paper_layout_modes(scoring):
    cfg = DetectorConfig(layout="paper", scoring=scoring, subwindow=0.25)
    sc = Scene(seed=15).add_patch((W / 2, H / 2), size=(40.0, 25.0))
    _, res = run(sc.frame, stamps(10, 3.0), cfg)
    r = done(res)[-1]
    assert len(r.direction) == 17
    assert r.direction[16] == 16 and np.allclose(r.start[16], r.end[16])   # toward/away
    assert len(r.candidates)
    if scoring == "ratio":
        assert 1.0 <= r.kick_hz[r.candidates[0]] <= 2.0


# --------------------------------------------------------------------------- reference


def test_bhattacharyya_properties():
    a = np.array([0.1, 2.0, 3.0, 0.5])
    assert bhattacharyya(a, a) == pytest.approx(1.0, abs=1e-6)
    assert bhattacharyya(3 * a, a) == pytest.approx(1.0, abs=1e-6)       # scale-free
    assert bhattacharyya(np.array([1.0, 0, 0, 0]), np.array([0, 0, 1.0, 0])) == 0.0
    assert bhattacharyya(np.zeros(4), a) == 0.0
    m = bhattacharyya(np.stack([a, a[::-1]]), a)
    assert m.shape == (2,) and m[0] > m[1]


def test_reference_save_load_round_trip(tmp_path):
    f = np.arange(1, 11) * 0.5
    a = np.exp(-0.5 * ((f - 1.5) / 0.4) ** 2) + 0.01
    p = tmp_path / "ref.yaml"
    save_reference(p, f, a, {"source": "unit test", "fps": 10.0}, comment="hello")
    text = p.read_text()
    assert text.startswith("#") and "# hello" in text
    ref = load_reference(p)
    assert isinstance(ref, Reference)
    assert np.allclose(ref.freqs, f) and np.allclose(ref.amplitude, a, atol=1e-6)
    assert ref.meta == {"source": "unit test", "fps": 10.0}
    assert bhattacharyya(ref.amplitude, a) == pytest.approx(1.0, abs=1e-6)
    bad = tmp_path / "bad.yaml"
    bad.write_text("freqs_hz: [1, 2]\namplitude: [1]\n")
    with pytest.raises(ValueError):
        load_reference(bad)
    bad.write_text("just: text\n")
    with pytest.raises(ValueError):
        load_reference(bad)


def reference_frames(seconds=12.0, fps=10.0):
    """The SYNTHETIC footage config/reference_spectrum.yaml is built from: the test patch
    kicking in place at the image centre, its kick swept linearly from 1.0 to 2.0 Hz."""
    f0, f1 = 1.0, 2.0

    def phase(t):
        u = t - T0
        return 2 * math.pi * (f0 * u + 0.5 * (f1 - f0) * u * u / seconds)
    sc = Scene(seed=20).add_patch((W / 2, H / 2), phase=phase)
    ts = stamps(fps, seconds)
    return [sc.frame(t) for t in ts], ts


ROI = (W / 2 - 40, H / 2 - 25, 80, 50)


def test_build_reference_peaks_in_band():
    frames, ts = reference_frames(seconds=6.0)
    freqs, amp = build_reference(frames, ts, ROI, DetectorConfig())
    assert freqs.shape == amp.shape and len(freqs) == 10
    assert 1.0 <= freqs[int(np.argmax(amp))] <= 2.0
    with pytest.raises(ValueError):
        build_reference(frames[:5], ts[:5], ROI, DetectorConfig())


def test_shipped_reference_is_the_synthetic_one():
    path = default_reference_path()
    assert path.name == "reference_spectrum.yaml" and path.exists()
    assert "SYNTHETIC" in Path(path).read_text()
    ref = load_reference(path)
    frames, ts = reference_frames()
    freqs, amp = build_reference(frames, ts, ROI, DetectorConfig())
    assert np.allclose(ref.freqs, freqs, atol=1e-4)
    assert bhattacharyya(ref.amplitude, amp) > 0.99
    # and the detector still finds the patch with it
    sc = Scene(seed=21).add_patch((W / 2, H / 2), kick_hz=1.6)
    _, res = run(sc.frame, stamps(10, 4.0), det=DirectionalDetector(reference=ref))
    r = done(res)[-1]
    assert len(r.candidates) and near(r, r.candidates[0], (W / 2, H / 2))


def test_probe_fast_path_replicates_the_border_like_the_generic_path():
    """Probes anchored on whole pixels take the folded-weights path; anchors off by 1e-7 px
    take the generic bilinear path, which clips positions to the image (replicated border).
    Near the borders, where trajectories leave the image, both must agree."""
    sc = Scene(seed=3).add_patch((60, 40), vel=(15, 5))
    det = DirectionalDetector(DetectorConfig())
    for t in stamps(10, 3.0):
        det.process(sc.frame(t), t)
    smp = det._window.samples(t)
    probes = Probes(det._window, det.cfg, smp, band_tables(det.cfg, smp.freqs), None)
    ww, wh = det._geo.work_size
    wx = np.array([0.0, 2.0, ww - 1.0, ww - 3.0, 60.0, 1.0])
    wy = np.array([0.0, wh - 1.0, 1.0, wh - 2.0, 60.0, 70.0])
    fast = probes.probe(wx, wy)
    slow = probes.probe(wx + np.r_[np.zeros(5), 1e-7], wy)
    scale = float(np.abs(slow["ampt"]).max())
    assert scale > 0
    np.testing.assert_allclose(fast["ampt"], slow["ampt"], atol=1e-3 * scale)
