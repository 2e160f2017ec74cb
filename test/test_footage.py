"""Tests of the synthetic footage generator: ground truth, determinism, kinematics."""

from __future__ import annotations

import dataclasses as dc
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from diver_follow.footage import (
    CSV_HEADER,
    DIRECTIONS,
    SCENES,
    CameraPath,
    CameraPose,
    DiverSpec,
    Dolphin,
    FishSchool,
    SceneSpec,
    World,
    contact_sheet,
    read_truth_csv,
    render_scene,
    write_truth_csv,
)
from diver_follow.footage.objects import DolphinModel, FishModel, body_axes

ROOT = Path(__file__).resolve().parents[1]
REQUIRED = (
    "pool_across",
    "pool_away",
    "ocean_diagonal",
    "ocean_toward",
    "two_divers",
    "pool_pan_negative",
    "rigid_object_negative",
    "vegetation_fish_negative",
)
#: the scenes that bring in what filmed clips show: name -> kick Hz of each diver by id
WORLD = {
    "reef_close_follow": {1: 0.4},
    "freedive_line_bifins": {1: 1.0, 2: 0.8},
    "freedive_monofin": {1: 0.4},
    "backlit_finned": {1: 1.5, 2: 1.6},
    "reef_fish_negative": {},
    "dolphins_negative": {},
    "pool_pan_shake_negative": {},
}


def _clean(spec: SceneSpec) -> SceneSpec:
    """The same scene without the JPEG round trip and without exhaled bubbles."""
    return dc.replace(
        spec,
        water=dc.replace(spec.water, jpeg_quality=None),
        divers=tuple(dc.replace(d, bubbles=False) for d in spec.divers),
    )


def _hover(fins=(0.06, 0.06, 0.07), hz=1.4, facing=(0.0, 0.0, 1.0), duration=12.8):
    """A diver kicking in place 5 m ahead of a still camera."""
    return SceneSpec(
        "hover",
        "test",
        SCENES["pool_across"].water,
        CameraPath(start=CameraPose(0.0, 2.0, 0.0, 0.0, 0.12)),
        divers=(
            DiverSpec(1, ((0.0, 0.0, 2.6, 5.0),), kick_hz=hz, facing=facing, meander=0.0,
                      bubbles=False, fins=fins),
        ),
        duration=duration,
    )


def test_required_scenes_exist_and_are_described():
    for name in REQUIRED:
        spec = SCENES[name]
        assert spec.name == name
        assert spec.description and spec.hard
        assert spec.negative == name.endswith("_negative")
    assert len(SCENES["two_divers"].divers) == 2
    with pytest.raises(ValueError, match="known scenes"):
        next(render_scene("no_such_scene"))


@pytest.mark.parametrize("name", REQUIRED)
def test_frames_have_the_documented_format(name):
    frames = list(render_scene(name, seed=0, fps=10.0, duration=0.3))
    assert [f.index for f in frames] == [0, 1, 2]
    assert [f.stamp for f in frames] == pytest.approx([0.0, 0.1, 0.2])
    for f in frames:
        assert f.image.shape == (576, 768, 3) and f.image.dtype == np.uint8
        assert f.scene == name and f.seed == 0
        # a real picture: not flat, not saturated
        assert 8.0 < float(f.image.std()) and 20 < float(f.image.mean()) < 235
        for d in f.truth.divers:
            assert d.direction in DIRECTIONS
            assert 1.0 <= d.kick_hz <= 2.0
            x, y, w, h = d.box
            assert 0 <= x and 0 <= y and x + w <= 768 and y + h <= 576 and w > 0 and h > 0
            assert d.centre == pytest.approx((x + w / 2, y + h / 2))


@pytest.mark.parametrize("name", ["pool_across", "pool_away", "two_divers", "ocean_toward"])
def test_pixels_that_change_with_the_diver_lie_in_its_box(name):
    spec = _clean(SCENES[name])
    with_d, without = World(spec, seed=4), World(spec, seed=4)
    checked = 0
    for t in (1.0, 6.3, 11.7, 17.2):
        with_d.t = without.t = t
        a, truth = with_d.render()
        b, _ = without.render(draw_divers=False)
        diff = np.abs(a.astype(np.int16) - b.astype(np.int16)).max(axis=2) > 0
        if not truth.divers:
            assert not diff.any()
            continue
        inside = np.zeros_like(diff)
        for d in truth.divers:
            x, y, w, h = d.box
            inside[max(0, y - 2):y + h + 2, max(0, x - 2):x + w + 2] = True  # 2 px of blur
        assert not (diff & ~inside).any(), f"t={t}: pixels changed outside the truth boxes"
        ys, xs = np.nonzero(diff)
        union = (min(d.box[0] for d in truth.divers), min(d.box[1] for d in truth.divers),
                 max(d.box[0] + d.box[2] for d in truth.divers),
                 max(d.box[1] + d.box[3] for d in truth.divers))
        changed = (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
        assert max(abs(u - c) for u, c in zip(union, changed)) <= 3, "box not tight"
        checked += 1
    assert checked >= 2


def test_with_compression_the_change_stays_near_the_box():
    spec = SCENES["pool_across"]
    spec = dc.replace(spec, divers=tuple(dc.replace(d, bubbles=False) for d in spec.divers))
    w1, w2 = World(spec, seed=2), World(spec, seed=2)
    w1.t = w2.t = 8.0
    a, truth = w1.render()
    b, _ = w2.render(draw_divers=False)
    energy = np.abs(a.astype(np.float64) - b.astype(np.float64)).sum(axis=2)
    x, y, w, h = truth.divers[0].box
    m = 10  # JPEG blocks and ringing
    near = energy[max(0, y - m):y + h + m, max(0, x - m):x + w + m].sum()
    assert near / energy.sum() > 0.97


@pytest.mark.parametrize("name", [n for n in REQUIRED if n.endswith("_negative")])
def test_negatives_have_no_diver_in_the_truth(name):
    for f in render_scene(name, seed=0, duration=2.0, fps=5.0):
        assert f.truth.divers == []


def test_rendering_is_deterministic_from_the_seed():
    a = list(render_scene("two_divers", seed=7, duration=0.5))
    b = list(render_scene("two_divers", seed=7, duration=0.5))
    c = list(render_scene("two_divers", seed=8, duration=0.5))
    for fa, fb, fc in zip(a, b, c):
        assert np.array_equal(fa.image, fb.image)
        assert fa.truth == fb.truth
        assert not np.array_equal(fa.image, fc.image)


_BLACK, _WHITE = (0.06, 0.06, 0.07), (0.8, 0.82, 0.82)


@pytest.mark.parametrize("hz,fins", [(1.1, _BLACK), (1.6, _WHITE), (1.9, _BLACK)])
def test_fins_flicker_at_the_kick_frequency(hz, fins):
    """Luminance of a small window where each fin tip bottoms out peaks at kick_hz.

    (Above 0.5 Hz: the pool light drifts slowly; the kick's harmonic at 2 f is weaker.)
    """
    # half size keeps the test fast; the fins and the water are the same
    frames = list(render_scene(_hover(fins=fins, hz=hz), seed=0, size=(384, 288)))
    n = len(frames)
    freqs = np.fft.rfftfreq(n, 0.1)
    bin_hz = freqs[1]
    truth_hz = np.mean([f.truth.divers[0].kick_hz for f in frames])
    grey = [cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY).astype(np.float64) for f in frames]
    for leg in (0, 1):
        tips = np.array([f.truth.divers[0].fin_tips[leg] for f in frames])
        # the kinematics: the tip's height oscillates at kick_hz
        ty = tips[:, 1] - tips[:, 1].mean()
        spec_y = np.abs(np.fft.rfft(ty * np.hanning(n)))
        assert abs(freqs[spec_y[1:].argmax() + 1] - truth_hz) <= bin_hz
        # the image: a 6x6 window (12x12 at full size) at the tip's lowest point
        cx, cy = tips[tips[:, 1].argmax()].astype(int)
        sig = np.array([g[cy - 3:cy + 3, cx - 3:cx + 3].mean() for g in grey])
        assert sig.std() > 3.0, "fin does not change the window's brightness"
        spec = np.abs(np.fft.rfft((sig - sig.mean()) * np.hanning(n)))
        band = freqs >= 0.5  # above the slow drift of the pool lighting
        peak = freqs[band][spec[band].argmax()]
        assert abs(peak - truth_hz) <= bin_hz, (fins, leg, peak, truth_hz)


def test_legs_kick_in_antiphase():
    frames = list(render_scene(_hover(hz=1.5, duration=4.0), seed=3))
    left = np.array([f.truth.divers[0].fin_tips[0][1] for f in frames])
    right = np.array([f.truth.divers[0].fin_tips[1][1] for f in frames])
    r = np.corrcoef(left - left.mean(), right - right.mean())[0, 1]
    assert r < -0.8
    # and the fins sweep a good distance (visible shape change, tens of pixels)
    assert np.ptp(left) > 30 and np.ptp(right) > 30


def _series(name, step=1.0):
    frames = [f for f in render_scene(name, seed=0, fps=1.0 / step)]
    return frames


def test_directions_and_apparent_size_follow_the_motion():
    away = [f for f in _series("pool_away") if f.truth.divers]
    area = [f.truth.divers[0].box[2] * f.truth.divers[0].box[3] for f in away]
    assert area[-1] < 0.3 * area[0]
    assert sum(f.truth.divers[0].direction == "away" for f in away) >= 0.8 * len(away)
    toward = [f for f in _series("ocean_toward") if f.truth.divers]
    area = [f.truth.divers[0].box[2] * f.truth.divers[0].box[3] for f in toward]
    assert area[-1] > 5 * area[0]
    assert sum(f.truth.divers[0].direction == "toward" for f in toward) >= 0.8 * len(toward)
    ranges = [f.truth.divers[0].range_m for f in toward]
    assert ranges[0] > 10.0 and ranges[-1] < 4.0
    across = [f for f in _series("pool_across") if f.truth.divers]
    assert sum(f.truth.divers[0].direction == "right" for f in across) >= 0.8 * len(across)
    two = _series("two_divers")
    crossing = [d for f in two for d in f.truth.divers if d.id == 2]
    assert sum(d.direction == "left" for d in crossing) >= 0.8 * len(crossing)
    assert max(len(f.truth.divers) for f in two) == 2
    # the crossing diver passes in front of the far one and hides part of it
    assert min(d.visible for f in two for d in f.truth.divers if d.id == 1) < 0.8


def test_ocean_haze_takes_the_contrast_of_distant_divers():
    frames = [f for f in _series("ocean_diagonal") if f.truth.divers]
    tr = [f.truth.divers[0].transmission for f in frames]
    assert tr[0] > 0.5 and tr[-1] < 0.35
    # the water itself is murkier than the pool: less contrast in the picture
    ocean = next(render_scene("ocean_diagonal", seed=0, duration=0.1)).image
    pool = next(render_scene("pool_across", seed=0, duration=0.1)).image
    assert ocean.std() < pool.std()


def test_truth_velocity_matches_the_box_motion():
    frames = [f for f in render_scene("pool_across", seed=0, fps=2.5) if f.truth.divers]
    frames = [f for f in frames if f.truth.divers[0].visible > 0.99]
    c = np.array([f.truth.divers[0].centre for f in frames])
    t = np.array([f.stamp for f in frames])
    v = np.array([f.truth.divers[0].velocity for f in frames])
    est = (c[-1] - c[0]) / (t[-1] - t[0])
    mean_v = v.mean(axis=0)
    assert abs(mean_v[0] - est[0]) < 0.25 * abs(est[0]) + 3.0


def test_world_renders_from_a_virtual_camera():
    w = World("pool_away", seed=0)
    w.step(2.0)
    assert w.t == pytest.approx(2.0)
    with pytest.raises(ValueError):
        w.step(-0.1)
    p = w.diver_position(1)
    base = CameraPose(0.0, 2.0, 0.0)
    # yaw toward the diver: it comes to the middle of the image
    yaw = math.atan2(p[0] - base.x, p[2] - base.z)
    _, truth = w.render(CameraPose(0.0, 2.0, 0.0, yaw=yaw + 0.3, pitch=0.2))
    off = truth.divers[0].centre[0] - 384
    _, truth2 = w.render(CameraPose(0.0, 2.0, 0.0, yaw=yaw, pitch=0.2))
    assert abs(truth2.divers[0].centre[0] - 384) < abs(off)
    # move the camera forward toward the diver: it looks bigger
    near = CameraPose(0.0, 2.0, 0.0, yaw=yaw, pitch=0.2).moved(forward=1.5)
    _, truth3 = w.render(near)
    area = lambda d: d.box[2] * d.box[3]  # noqa: E731
    assert area(truth3.divers[0]) > 1.3 * area(truth2.divers[0])
    assert truth3.divers[0].range_m < truth2.divers[0].range_m - 1.0
    # look away: no diver in the truth, still a valid image
    img, truth4 = w.render(CameraPose(0.0, 2.0, 0.0, yaw=yaw + math.pi))
    assert truth4.divers == [] and img.shape == (576, 768, 3)
    # zoom narrows the view: the diver gets bigger
    _, truth5 = w.render(dc.replace(CameraPose(0.0, 2.0, 0.0, yaw=yaw, pitch=0.2), zoom=1.6))
    assert area(truth5.divers[0]) > 2.0 * area(truth2.divers[0])


def test_other_image_sizes_work():
    f = next(render_scene("ocean_diagonal", seed=0, duration=0.1, size=(384, 288)))
    assert f.image.shape == (288, 384, 3)


def test_truth_csv_round_trip(tmp_path):
    frames = list(render_scene("two_divers", seed=1, fps=2.0, duration=10.0))
    frames += [dc.replace(f, index=f.index + 100, stamp=f.stamp + 50.0)
               for f in render_scene("pool_pan_negative", seed=1, fps=2.0, duration=1.0)]
    path = tmp_path / "truth.csv"
    assert write_truth_csv(path, iter(frames)) == len(frames)
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(CSV_HEADER)
    empty = [ln for ln in lines[1:] if ln.split(",")[2] == ""]
    assert len(empty) >= 2  # the negative frames are explicit rows
    back = read_truth_csv(path)
    assert [f.index for f in back] == [f.index for f in frames]
    for a, b in zip(frames, back):
        assert b.stamp == pytest.approx(a.stamp, abs=1e-6)
        assert len(a.truth.divers) == len(b.truth.divers)
        for da, db in zip(a.truth.divers, b.truth.divers):
            assert (da.id, da.box, da.direction) == (db.id, db.box, db.direction)
            assert db.centre == pytest.approx(da.centre, abs=0.01)
            assert db.kick_hz == pytest.approx(da.kick_hz, abs=1e-4)
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a ground-truth CSV"):
        read_truth_csv(bad)


def test_contact_sheet_is_small(tmp_path):
    p = contact_sheet("pool_across", tmp_path / "s.png")
    img = cv2.imread(str(p))
    assert img.shape == (144, 4 * 192, 3)
    assert p.stat().st_size < 60_000


def test_committed_contact_sheets():
    for name in REQUIRED + tuple(WORLD):
        p = ROOT / "docs" / "scenes" / f"{name}.png"
        assert p.exists(), f"missing {p}"
        assert p.stat().st_size < 60_000
        assert cv2.imread(str(p)) is not None


# ----------------------------------------------------------------- scenes from the world


def test_world_scenes_are_registered_and_say_they_are_generated():
    for name, kicks in WORLD.items():
        spec = SCENES[name]
        assert spec.name == name and spec.hard
        assert "GENERATED" in spec.description
        assert spec.negative == name.endswith("_negative") == (not kicks)
        assert {d.id: d.kick_hz for d in spec.divers} == kicks


@pytest.mark.parametrize("name", list(WORLD))
def test_world_scenes_are_deterministic_from_the_seed(name):
    kw = dict(fps=10.0, duration=0.3, size=(384, 288))
    a = [dc.replace(f) for f in render_scene(name, seed=5, **kw)]
    b = list(render_scene(name, seed=5, **kw))
    c = list(render_scene(name, seed=6, **kw))
    for fa, fb, fc in zip(a, b, c):
        assert np.array_equal(fa.image, fb.image) and fa.truth == fb.truth
        assert not np.array_equal(fa.image, fc.image)
        assert 8.0 < float(fa.image.std()) and 20 < float(fa.image.mean()) < 235


def _world_frames(name, fps=2.0, seed=0):
    return list(render_scene(name, seed=seed, fps=fps))


@pytest.mark.parametrize("name", [n for n, k in WORLD.items() if k])
def test_world_scene_truth_boxes_lie_in_the_image(name):
    frames = _world_frames(name)
    kicks = WORLD[name]
    seen = set()
    for f in frames:
        for d in f.truth.divers:
            x, y, w, h = d.box
            assert 0 <= x and 0 <= y and x + w <= 768 and y + h <= 576 and w > 0 and h > 0
            assert d.centre == pytest.approx((x + w / 2, y + h / 2))
            assert d.direction in DIRECTIONS
            assert d.kick_hz == pytest.approx(kicks[d.id], rel=0.035)
            seen.add(d.id)
    assert seen == set(kicks)


def _cut(box, W=768, H=576):
    x, y, w, h = box
    return x == 0 or y == 0 or x + w == W or y + h == H


def test_close_follow_diver_fills_the_frame_and_is_cut_by_its_edges():
    frames = [f for f in _world_frames("reef_close_follow", fps=4.0) if f.truth.divers]
    assert len(frames) == 80  # the camera keeps the diver in view throughout
    d = [f.truth.divers[0] for f in frames]
    width = np.array([x.box[2] / 768 for x in d])
    assert np.mean((width >= 0.4) & (width <= 0.8)) >= 0.8, np.round(width, 2)
    cut = np.array([_cut(x.box) for x in d])
    assert cut.mean() >= 0.6
    # a box on the border is the clipped part of a diver that reaches beyond it
    vis = np.array([x.visible for x in d])
    assert np.all(vis[cut] < 1.0) and np.all(vis[~cut] > 0.999)
    # the truth box is the visible part: the same diver with a wider lens is larger
    w = World("reef_close_follow", seed=0)
    w.t = frames[0].stamp
    wide = dc.replace(w.scripted_camera(), zoom=0.5)
    _, tw = w.render(wide)
    assert not _cut(tw.divers[0].box)
    assert tw.divers[0].box[2] * 2 > d[0].box[2] + 20


def _fin_wave(spec, seed=1, fps=10.0):
    """Per diver id: the left fin tip's height above the hips along the body's own
    up axis (m), sampled at ``fps`` over the scene."""
    w = World(spec, seed=seed)
    n = int(round(spec.duration * fps))
    out = {}
    for dm in w.divers:
        sig = []
        for i in range(n):
            t = i / fps
            dr = dm.drawable(t)
            _f, u, _s = body_axes(dm.heading(t)[0], dm.spec.back)
            sig.append(float((dr.points[dr.keys["fin_l"]] - dr.points[dr.keys["hips"]]) @ u))
        out[dm.spec.id] = np.asarray(sig)
    return out, np.fft.rfftfreq(n, 1.0 / fps)


@pytest.mark.parametrize("name", [n for n, k in WORLD.items() if k])
def test_world_scene_fins_kick_at_the_spec_frequency(name):
    spec = SCENES[name]
    waves, freqs = _fin_wave(spec)
    for did, hz in WORLD[name].items():
        sig = waves[did] - waves[did].mean()
        amp = np.abs(np.fft.rfft(sig * np.hanning(len(sig))))
        assert abs(freqs[amp[1:].argmax() + 1] - hz) <= freqs[1], (did, hz)
        assert np.ptp(sig) > 0.3  # a sweep of tens of cm


def test_monofin_kicks_both_legs_in_phase_and_bifins_in_antiphase():
    def corr(spec):
        w = World(spec, seed=0)
        dm = w.divers[0]
        tips = []
        for i in range(100):
            dr = dm.drawable(i / 10.0)
            tips.append(dr.points[dr.keys["fin_l"]] - dr.points[dr.keys["fin_r"]])
        tips = np.asarray(tips)
        return float(np.linalg.norm(tips, axis=1).max()), dm
    mono, _ = corr(SCENES["freedive_monofin"])
    bi, _ = corr(SCENES["freedive_line_bifins"])
    assert mono < 0.5 < bi  # one blade: the two tips stay together


def test_long_fins_and_undulation_change_the_diver():
    base = DiverSpec(1, ((0.0, 0.0, 5.0, 5.0),), meander=0.0, bubbles=False)
    hip = lambda dr: dr.points[dr.keys["hips"]]  # noqa: E731
    tip = lambda dr: dr.points[dr.keys["fin_l"]]  # noqa: E731
    rng = lambda: np.random.default_rng(0)  # noqa: E731
    from diver_follow.footage.objects import DiverModel
    short = DiverModel(base, rng()).drawable(1.0)
    long_ = DiverModel(dc.replace(base, fin_length=2.2), rng()).drawable(1.0)
    assert np.linalg.norm(tip(long_) - hip(short)) > np.linalg.norm(tip(short) - hip(short)) + 0.25
    still = [hip(DiverModel(base, rng()).drawable(t))[1] for t in np.arange(0, 2.5, 0.1)]
    wavy = [hip(DiverModel(dc.replace(base, undulation=1.0), rng()).drawable(t))[1]
            for t in np.arange(0, 2.5, 0.1)]
    assert np.ptp(wavy) > 5 * np.ptp(still)
    tank = DiverModel(base, rng()).drawable(1.0)
    free = DiverModel(dc.replace(base, scuba=False), rng()).drawable(1.0)
    assert len(free.prims) == len(tank.prims) - 2


def test_close_follow_camera_bobs_inside_the_kick_band():
    spec = SCENES["reef_close_follow"]
    w = World(spec, seed=0)
    t = np.arange(200) / 10.0
    pitch = np.array([w.scripted_camera(x).pitch for x in t])
    pitch -= np.convolve(pitch, np.ones(9) / 9, mode="same")  # take out the slow follow
    freqs = np.fft.rfftfreq(len(t), 0.1)
    amp = 2 * np.abs(np.fft.rfft(pitch * np.hanning(len(t)))) / np.hanning(len(t)).sum()
    k = int(np.argmin(np.abs(freqs - spec.camera.bob_hz)))
    assert 1.0 <= spec.camera.bob_hz <= 2.0 and spec.camera.bob_amp * w.camera_model.f0 > 3.0
    assert amp[k] > 0.6 * spec.camera.bob_amp  # ~3.6 px of bob at 768 px
    # and the camera follows the diver: it stays in view although it swims 4.4 m
    p0, p1 = w.diver_position(1, 0.0), w.diver_position(1, 20.0)
    assert abs(p1[0] - p0[0]) > 4.0


def test_pool_shake_negative_adds_a_4px_shake_at_1_3_and_2_1_hz():
    base, shaken = SCENES["pool_pan_negative"], SCENES["pool_pan_shake_negative"]
    assert dc.replace(shaken.camera, tremor=()) == base.camera
    assert shaken.water == base.water and shaken.objects == base.objects
    wa, wb = World(base, seed=3), World(shaken, seed=3)
    t = np.arange(400) / 20.0
    dyaw = np.array([wb.scripted_camera(x).yaw - wa.scripted_camera(x).yaw for x in t])
    freqs = np.fft.rfftfreq(len(t), 1 / 20.0)
    amp = 2 * np.abs(np.fft.rfft(dyaw)) / len(t)
    f0 = wa.camera_model.f0
    for hz in (1.3, 2.1):
        k = int(np.argmin(np.abs(freqs - hz)))
        assert f0 * amp[k] == pytest.approx(4.0, abs=0.3)
    assert f0 * np.delete(amp, [int(np.argmin(np.abs(freqs - h))) for h in (1.3, 2.1)]).max() < 0.3
    # in the pictures: the shaken frame is the plain one moved by that yaw
    i = int(np.argmax(np.abs(dyaw)))
    wa.t = wb.t = float(t[i])
    a, _ = wa.render()
    b, _ = wb.render()
    ga = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY).astype(np.float32)
    gb = cv2.cvtColor(b, cv2.COLOR_BGR2GRAY).astype(np.float32)
    (dx, _dy), _ = cv2.phaseCorrelate(ga, gb)
    assert abs(dx) > 4.0
    assert dx == pytest.approx(-f0 * math.tan(dyaw[i]), abs=1.0)


@pytest.mark.parametrize("name", [n for n, k in WORLD.items() if not k])
def test_world_negatives_have_no_diver_in_the_truth(name):
    for f in render_scene(name, seed=0, duration=20.0, fps=1.0, size=(384, 288)):
        assert f.truth.divers == []


def test_fish_school_mills_and_drifts_together():
    path = ((0.0, 0.0, 5.0, 5.0), (20.0, 2.0, 5.0, 5.0))
    spec = FishSchool(path, count=80, mill=0.4)
    fm = FishModel(spec, np.random.default_rng(0))
    still = FishModel(dc.replace(spec, mill=0.0), np.random.default_rng(0))

    def centres(model, t):
        dr = model.drawable(t)
        return np.array([dr.points[p.idx[0]] for p in dr.prims if p.kind == "cap"])

    a, b = centres(fm, 0.0), centres(fm, 5.0)
    # together: the school's centre drifts with the path (0.5 m in 5 s)
    assert b.mean(axis=0)[0] - a.mean(axis=0)[0] == pytest.approx(0.5, abs=0.15)
    # milling: about the vertical axis the fish turn by mill * t = 2 rad
    ra, rb = a - a.mean(axis=0), b - b.mean(axis=0)
    turn = np.angle(np.sum((rb[:, 0] + 1j * rb[:, 2]) * np.conj(ra[:, 0] + 1j * ra[:, 2])))
    assert abs(turn) == pytest.approx(2.0, abs=0.3)
    sa, sb = centres(still, 0.0), centres(still, 5.0)
    ra, rb = sa - sa.mean(axis=0), sb - sb.mean(axis=0)
    still_turn = np.angle(np.sum((rb[:, 0] + 1j * rb[:, 2]) * np.conj(ra[:, 0] + 1j * ra[:, 2])))
    assert abs(still_turn) < 0.3
    assert len(centres(fm, 0.0)) == 80


@pytest.mark.parametrize("hz", [1.3, 2.6])
def test_dolphin_flukes_beat_at_the_tail_frequency(hz):
    dm = DolphinModel(Dolphin(((0.0, 0.0, 5.0, 8.0), (20.0, 10.0, 5.0, 8.0)), tail_hz=hz),
                      np.random.default_rng(0))
    fps = 10.0
    n = 200
    sig = []
    for i in range(n):
        dr = dm.drawable(i / fps)
        fluke = dr.points[[k for p in dr.prims if p.kind == "poly" for k in p.idx][:5]]
        sig.append(float(fluke.mean(axis=0)[1]))  # depth of the flukes
    sig = np.asarray(sig) - np.mean(sig)
    freqs = np.fft.rfftfreq(n, 1 / fps)
    amp = np.abs(np.fft.rfft(sig * np.hanning(n)))
    assert abs(freqs[amp[1:].argmax() + 1] - hz) <= freqs[1]
    assert np.ptp(sig) > 0.2  # a large body: the flukes sweep tens of cm


@pytest.mark.parametrize("name", ["pool", "negative"])
def test_committed_bags_regenerate_byte_identically(name, tmp_path):
    """The scenes behind the committed bags render the same bytes as when the bags were
    made (their camera follows a diver, or pans, sways, shakes and bobs)."""
    from diver_follow.footage import make_default_bags

    make_default_bags(tmp_path, names=[name])
    committed = {p.name: p.read_bytes() for p in (ROOT / "bags" / name).iterdir()}
    fresh = {p.name: p.read_bytes() for p in (tmp_path / name).iterdir()}
    assert fresh.keys() == committed.keys()
    for k in committed:
        assert fresh[k] == committed[k], k


def _floor_quad(z_near: float):
    """A 4 m wide floor quad 0.5 m below a camera at (0, 2, 0) looking along +z, from
    depth ``z_near`` to 6 m (world z = camera depth here)."""
    from diver_follow.footage.objects import Drawable, Prim
    pts = np.array([[-2.0, 2.5, z_near], [2.0, 2.5, z_near], [2.0, 2.5, 6.0],
                    [-2.0, 2.5, 6.0]])
    return Drawable(pts, [Prim("poly", (0, 1, 2, 3), (), (0.8, 0.8, 0.8))], "box")


def test_clip_near_cuts_a_polygon_to_its_part_in_front():
    from diver_follow.footage.raster import NEAR, clip_near
    dr = _floor_quad(-1.0)                     # its near edge behind the camera
    z = dr.points[:, 2].copy()
    pts, prims = clip_near(dr.points, z, dr.prims)
    ids = prims[0].idx
    assert len(ids) == 4 and set(ids) >= {2, 3}     # the far corners kept
    assert np.all(pts[list(ids), 2] >= NEAR - 1e-12)
    cut = [i for i in ids if i >= 4]
    assert len(cut) == 2 and np.allclose(pts[cut, 2], NEAR)
    assert np.allclose(sorted(pts[cut, 0]), [-2.0, 2.0])   # on the quad's side edges
    # a polygon wholly in front (or wholly behind) is left alone, points and all
    front = _floor_quad(0.5)
    p2, q2 = clip_near(front.points, front.points[:, 2].copy(), front.prims)
    assert p2 is front.points and q2 is front.prims


def test_clip_near_cuts_capsules_and_rails_at_their_crossings():
    from diver_follow.footage.objects import Prim
    from diver_follow.footage.raster import NEAR, clip_near
    # points along the optical axis at depths -1, 1, 3, -1, 2 (x = depth for a check)
    d = np.array([-1.0, 1.0, 3.0, -1.0, 2.0])
    pts = np.stack([d, np.zeros(5), d], axis=1)
    cap_back = Prim("cap", (0, 1), (0.1, 0.3), (1.0, 1.0, 1.0))     # first end behind
    cap_front = Prim("cap", (1, 0), (0.3, 0.1), (1.0, 1.0, 1.0))    # second end behind
    rail = Prim("rail", (1, 2, 3, 4), (0.05,), (1.0, 1.0, 1.0))     # front, back, front
    p2, q = clip_near(pts, d.copy(), [cap_back, cap_front, rail])
    # a cap keeps its end in front; its other end moves to the plane, radius interpolated
    t = (NEAR + 1.0) / 2.0
    assert q[0].idx[1] == 1 and p2[q[0].idx[0], 2] == pytest.approx(NEAR)
    assert q[0].radius == pytest.approx((0.1 + t * 0.2, 0.3))
    assert q[1].idx[0] == 1 and p2[q[1].idx[1], 2] == pytest.approx(NEAR)
    assert q[1].radius == pytest.approx((0.3, 0.1 + t * 0.2))
    # the rail splits into its two runs in front, each ended at the plane
    runs = [q[2].idx, q[3].idx]
    assert len(q) == 4 and runs[0][:2] == (1, 2) and runs[1][-1] == 4
    assert p2[runs[0][-1], 2] == pytest.approx(NEAR) and p2[runs[1][0], 2] == pytest.approx(NEAR)
    assert len(runs[0]) == 3 and len(runs[1]) == 2
    # the original points are kept at their indices
    assert np.array_equal(p2[:5], pts)


def test_a_face_crossing_the_near_plane_is_drawn():
    """A face with corners behind the camera (a rock overhang looked up under) used to be
    dropped whole on the frames where a corner crossed: the rock flickered out."""
    from diver_follow.footage.camera import Camera
    from diver_follow.footage.catalogue import POOL
    from diver_follow.footage.raster import clip_sprite, rasterise
    cam = CameraPose(0.0, 2.0, 0.0)
    veil = np.zeros((4, 4, 3), np.float32)
    whole = rasterise(_floor_quad(0.5), cam, veil, Camera((160, 120)), POOL)
    crossing = rasterise(_floor_quad(-1.0), cam, veil, Camera((160, 120)), POOL)
    assert whole is not None and crossing is not None
    # the crossing face covers the bottom row of the image under the camera
    ys, xs = np.nonzero(crossing.alpha8 > 128)
    assert crossing.y0 + ys.max() >= 119 and crossing.x0 + xs.min() <= 80 <= crossing.x0 + xs.max()
    # and the same pixels as the face cut at 0.5 m (whose near edge is already below the
    # image): the cut changes only what the camera cannot see
    def covered(sp):
        (iy0, iy1, ix0, ix1), src = clip_sprite(sp, 160, 120)
        return int((sp.alpha8[src] > 128).sum())
    assert covered(crossing) == covered(whole) > 0


def test_the_backlit_scenes_near_rock_stays_in_every_frame():
    """The scene whose rock vanished: with faces dropped at the near plane, frames 1 and 2
    of seed 2 lost the rock that fills the left of the view."""
    for f in render_scene("backlit_finned", seed=2, fps=10.0, duration=0.5):
        grey = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)
        assert grey[197:204, 37:44].mean() < 60, f"frame {f.index}: the rock is missing"
