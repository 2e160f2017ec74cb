"""Tests of the ROS-free UKF tracker core (diver_follow.tracking) on generated data.

All stamps are synthetic (10 Hz frames) and all randomness is seeded, so every number
here is deterministic; nothing reads the wall clock.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from diver_follow.params import ParamError, build_config
from diver_follow.stamps import JUMP_CONFIRM
from diver_follow.tracking import (
    TRACKER_PARAMS,
    Candidate,
    DiverMotionModel,
    DiverTracker,
    reported_state,
    Signature,
    TrackerConfig,
    bhattacharyya,
)

ROOT = Path(__file__).resolve().parent.parent
DT = 0.1
SIZE = (640, 480)
SIGMA = 10.0  # default meas_noise_px
FREQS = np.arange(0.0, 5.01, 1.0 / 3.0)  # a 3 s window


def cfg_with(**values) -> TrackerConfig:
    return TrackerConfig.from_values(values)


def spectrum(kick_hz: float, rng=None) -> np.ndarray:
    a = 0.15 + np.exp(-0.5 * ((FREQS - kick_hz) / 0.3) ** 2)
    if rng is not None:
        a = np.abs(a + rng.normal(0.0, 0.03, a.shape))
    return a


def direction_of(v) -> tuple[int, tuple[float, float]]:
    """The detector's answer for motion v: one of 16 unit directions, or 0 = toward/away."""
    s = math.hypot(v[0], v[1])
    if s < 1e-6:
        return 0, (0.0, 0.0)
    k = int(round(math.atan2(v[1], v[0]) / (2 * math.pi / 16))) % 16
    b = k * 2 * math.pi / 16
    return k + 1, (math.cos(b), math.sin(b))


def cand(p, v=(0.0, 0.0), score=1.0, kick=1.2, rng=None, noise=SIGMA, spec=True) -> Candidate:
    rng = rng if rng is not None else np.random.default_rng(0)
    z = np.asarray(p, dtype=float) + rng.normal(0.0, noise, 2)
    d, u = direction_of(v)
    k = kick + (rng.normal(0.0, 0.05) if noise > 0 else 0.0)
    return Candidate(float(z[0]), float(z[1]), score, d, u, k,
                     spectrum(kick, rng) if spec else None, FREQS if spec else None)


def trajectory(kind: str, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    P = np.zeros((n, 2))
    V = np.zeros((n, 2))
    if kind == "cv":
        p, v = np.array([120.0, 240.0]), np.array([40.0, 0.0])
        for k in range(n):
            p = p + v * DT
            P[k], V[k] = p, v
    elif kind == "turn":  # a circle at 30 deg/s, 50 px/s
        p, th = np.array([320.0, 120.0]), 0.0
        for k in range(n):
            th += math.radians(30.0) * DT
            v = 50.0 * np.array([math.cos(th), math.sin(th)])
            p = p + v * DT
            P[k], V[k] = p, v
    elif kind == "zigzag":  # 64 deg turns every 3 s
        p, v = np.array([120.0, 240.0]), np.array([40.0, 25.0])
        for k in range(n):
            if k and k % 30 == 0:
                v = np.array([v[0], -v[1]])
            p = p + v * DT
            P[k], V[k] = p, v
    elif kind == "surge":  # kick-driven speed undulation along a fixed heading
        p, e = np.array([120.0, 200.0]), np.array([math.cos(0.3), math.sin(0.3)])
        for k in range(n):
            t = k * DT
            sp = 45.0 * (1 + 0.6 * math.sin(2 * math.pi * 1.2 * t)) + 20 * math.sin(0.3 * t)
            p = p + sp * e * DT
            P[k], V[k] = p, sp * e
    elif kind == "away":  # swimming away from the camera: no image heading, small wander
        p = np.array([320.0, 240.0])
        for k in range(n):
            p = p + rng.normal(0.0, [12.0, 16.0]) * math.sqrt(DT)
            P[k] = p
    else:
        raise ValueError(kind)
    return P, V


def run_scenario(kind: str, seed: int, cfg: TrackerConfig | None = None, n: int = 120,
                 drop: float = 0.0, gap: tuple[float, float] | None = None):
    """Track one generated diver; return (tracker, truth, estimates, list of frames used)."""
    rng = np.random.default_rng(seed)
    P, V = trajectory(kind, n, rng)
    tr = DiverTracker(cfg or cfg_with(), SIZE)
    ests = []
    for k in range(n):
        t = k * DT
        in_gap = gap is not None and gap[0] <= t < gap[1]
        cs = [] if (in_gap or rng.random() < drop) else [cand(P[k], V[k], rng=rng)]
        ests.append(tr.step(t, cs))
    return tr, P, ests


def rmse(P, ests, start: int = 10) -> float:
    e = [math.hypot(est.x - p[0], est.y - p[1]) for p, est in zip(P[start:], ests[start:])]
    assert all(math.isfinite(x) for x in e), "track missing after start-up"
    return float(np.sqrt(np.mean(np.square(e))))


MEAS_RMSE = SIGMA * math.sqrt(2.0)  # radial RMSE of a raw detection


# --------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------

def test_config_fields_are_exactly_the_table():
    import dataclasses

    assert [f.name for f in dataclasses.fields(TrackerConfig)] == [s.name for s in TRACKER_PARAMS]
    cfg = build_config(TrackerConfig, TRACKER_PARAMS, {})
    for spec in TRACKER_PARAMS:
        assert getattr(cfg, spec.name) == spec.default
        assert spec.description
    assert cfg.state_model == "position" and cfg.dim_x == 2
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.gate_chi2 = 1.0


@pytest.mark.parametrize("values, words", [
    ({"predict_timeout": 2.0, "lost_timeout": 2.0}, "predict_timeout < lost_timeout"),
    ({"lost_timeout": 7.0}, "lost_timeout < forget_timeout"),
    ({"sigma_sideways": 17.0}, "sigma_forward >= sigma_vertical >= sigma_sideways"),
    ({"sigma_forward": 15.0}, "sigma_forward >= sigma_vertical"),
    ({"reacquire_min_similarity": 0.01}, "reacquire_min_similarity"),
    ({"ukf_alpha": 1e-3}, "ukf_alpha"),
    ({"state_model": "accel"}, "state_model"),
    ({"confirm_hits": 0}, "confirm_hits"),
    ({"meas_noise_px": 0.0}, "meas_noise_px"),
    ({"no_such_key": 1.0}, "unknown"),
])
def test_config_rejects(values, words):
    with pytest.raises(ParamError) as info:
        build_config(TrackerConfig, TRACKER_PARAMS, values)
    assert words in str(info.value)


def test_paper_state_uses_five_sigma_points_velocity_nine():
    for model, n in (("position", 5), ("velocity", 9)):
        tr = DiverTracker(cfg_with(state_model=model, confirm_hits=1), SIZE)
        tr.step(0.0, [cand((100, 100), noise=0)])
        assert tr._track.ukf.x.shape == (n // 2,)
        assert tr._track.ukf.points_fn.num_sigmas() == n


def test_module_does_not_import_rclpy():
    code = "import sys, diver_follow.tracking; print('rclpy' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       env={"PYTHONPATH": str(ROOT), "PATH": ""})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"


# --------------------------------------------------------------------------------------
# motion model
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("state_model", ["position", "velocity"])
def test_a_tiny_integration_step_costs_bounded_work(state_model):
    """``integration_step_s`` 0.001 with ``predict_timeout`` 600 s are both allowed; one
    transition then takes at most MAX_SUBSTEPS Euler sub-steps (it once took up to
    600,000, half a second a prediction, and the node's callbacks starved), and the
    answer stays the integral it approximates (the drift is smooth)."""
    from diver_follow.tracking.motion import MAX_SUBSTEPS

    cfg = cfg_with(integration_step_s=0.001, predict_timeout=600.0, lost_timeout=700.0,
                   forget_timeout=800.0, state_model=state_model)
    m = DiverMotionModel(cfg)
    calls = []
    pull = m.border_pull
    m.border_pull = lambda p: (calls.append(1), pull(p))[1]
    x = np.array([300.0, 200.0] + ([20.0, 0.0] if state_model == "velocity" else []))
    heading, u = np.array([1.0, 0.0]), np.array([20.0, 0.0])
    out = m.fx(x, 0.5, 0.5, heading, u)
    assert len(calls) == MAX_SUBSTEPS and np.all(np.isfinite(out))
    fine = DiverMotionModel(cfg_with(integration_step_s=0.5 / MAX_SUBSTEPS,
                                     state_model=state_model))
    np.testing.assert_allclose(out, fine.fx(x, 0.5, 0.5, heading, u))
    calls.clear()
    m.fx(x, 60.0, 60.0, heading, u)
    assert len(calls) == MAX_SUBSTEPS


def test_process_noise_anisotropic_in_heading_frame():
    cfg = cfg_with()
    m = DiverMotionModel(cfg)
    for ang in (0.0, 0.7, math.pi / 2):
        e = np.array([math.cos(ang), math.sin(ang)])
        C = m.noise_density(e)
        w, vecs = np.linalg.eigh(C)
        assert abs(abs(vecs[:, -1] @ e) - 1.0) < 1e-9  # largest spread along the heading
        assert w[-1] == pytest.approx(cfg.sigma_forward ** 2)
    # heading horizontal: across = up/down; heading vertical: across = sideways
    assert m.noise_density(np.array([1.0, 0.0]))[1, 1] == pytest.approx(cfg.sigma_vertical ** 2)
    assert m.noise_density(np.array([0.0, 1.0]))[0, 0] == pytest.approx(cfg.sigma_sideways ** 2)
    # toward/away (no image heading): x = sideways, y = up/down
    np.testing.assert_allclose(m.noise_density(np.zeros(2)),
                               np.diag([cfg.sigma_sideways ** 2, cfg.sigma_vertical ** 2]))
    np.testing.assert_allclose(m.Q(0.2, np.array([1.0, 0.0]), 2),
                               0.2 * m.noise_density(np.array([1.0, 0.0])))


def test_transition_is_nonlinear_drift_saturates_and_border_pulls_inward():
    cfg = cfg_with()
    m = DiverMotionModel(cfg)
    m.image_size = SIZE
    h = np.array([1.0, 0.0])
    mid = np.array([320.0, 240.0])
    # forward drift from the track velocity, sideways share perp_drift_gain
    moved = m.fx(mid, 1.0, 1.0, h, np.array([40.0, 40.0])) - mid
    g = np.array([40.0, cfg.perp_drift_gain * 40.0])
    vmax = cfg.max_speed_px_s
    expected = g / np.linalg.norm(g) * vmax * math.tanh(np.linalg.norm(g) / vmax)
    np.testing.assert_allclose(moved, expected, rtol=1e-6)
    # tanh saturation: 10x the input speed gives far less than 10x the motion
    slow = m.fx(mid, 0.1, 0.1, h, np.array([30.0, 0.0]))[0] - mid[0]
    fast = m.fx(mid, 0.1, 0.1, h, np.array([300.0, 0.0]))[0] - mid[0]
    assert slow == pytest.approx(3.0, rel=0.02)
    assert 0.1 * 100.0 < fast < 0.1 * vmax
    # border pull: inward near each border, negligible inside, bounded outside
    for p, sign in (((2.0, 240.0), (+1, 0)), ((638.0, 240.0), (-1, 0)),
                    ((320.0, 3.0), (0, +1)), ((320.0, 478.0), (0, -1))):
        d = m.fx(np.array(p), 1.0, 1.0, h, np.zeros(2)) - np.array(p)
        assert np.sign(np.round(d, 6)).tolist() == list(sign)
    assert np.linalg.norm(m.fx(mid, 1.0, 1.0, h, np.zeros(2)) - mid) < 1e-3
    far = m.fx(np.array([-1e4, 240.0]), 1.0, 1.0, h, np.zeros(2))[0] + 1e4
    assert 0.0 < far <= cfg.border_pull_px_s * 1.0 + 1e-9
    # nonlinear in the state: f(a) + f(b) != f(a + b) - f(0) near the border
    a, b = np.array([5.0, 240.0]), np.array([10.0, 0.0])
    lin = m.fx(a, 1.0, 1.0, h, np.zeros(2)) + m.fx(b + mid, 1.0, 1.0, h, np.zeros(2)) - mid
    assert np.linalg.norm(m.fx(a + b, 1.0, 1.0, h, np.zeros(2)) - lin) > 1.0
    # beyond the predict horizon (drift_dt = 0) the mean is held
    np.testing.assert_array_equal(m.fx(mid, 3.0, 0.0, h, np.array([40.0, 0.0])), mid)


def test_signature_similarity():
    sig = Signature()
    rng = np.random.default_rng(1)
    for _ in range(10):
        sig.update(cand((0, 0), kick=1.2, rng=rng), 0.2)
    same = sig.similarity(cand((0, 0), kick=1.2, rng=rng), 0.3)
    other = sig.similarity(cand((0, 0), kick=1.9, rng=rng), 0.3)
    assert same > 0.8 and other < 0.1
    assert bhattacharyya(spectrum(1.2), spectrum(1.2)) == pytest.approx(1.0)
    assert bhattacharyya(spectrum(1.2), spectrum(1.9)) < 0.9
    # another frequency grid is resampled; no spectrum and no kick -> unknown
    c = Candidate(0, 0, 1.0, 1, (1, 0), 1.2, spectrum(1.2)[::2], FREQS[::2])
    assert sig.similarity(c, 0.3) > 0.8
    assert math.isnan(sig.similarity(Candidate(0, 0, 1.0), 0.3))

    # the signature's own grid (an equal array: the fast path) scores exactly as a grid
    # within rounding of it (the tolerant comparison), neither resampled
    own = sig.similarity(Candidate(0, 0, 1.0, 1, (1, 0), 1.2, spectrum(1.2), FREQS.copy()),
                         0.3)
    near = sig.similarity(Candidate(0, 0, 1.0, 1, (1, 0), 1.2, spectrum(1.2), FREQS + 1e-12),
                          0.3)
    assert own == near and own > 0.8


def test_similarity_is_computed_only_where_it_counts(monkeypatch):
    """A tracking track asks for the similarity of the candidates inside its gate only (a
    candidate outside it is skipped whatever it is like); a lost track asks for every
    candidate's, since one outside the gate may re-acquire it."""
    cfg = cfg_with()
    tr = DiverTracker(cfg, SIZE)
    t = acquire(tr, kick=1.2, frames=15)
    asked = []
    real = Signature.similarity

    def spy(self, c, sigma):
        asked.append((c.x, c.y))
        return real(self, c, sigma)

    monkeypatch.setattr(Signature, "similarity", spy)
    rng = np.random.default_rng(5)
    near, far = cand((322.0, 241.0), rng=rng, noise=0.0), cand((40.0, 40.0), rng=rng, noise=0.0)
    assert tr.step(t + DT, [far, near]).state == "tracking"
    assert asked == [(near.x, near.y)]
    t += DT + cfg.lost_timeout + 0.2
    assert tr.step(t, []).state == "lost"
    asked.clear()
    out = tr.stats["gated_out"]
    e = tr.step(t + DT, [cand((40.0, 40.0), kick=1.2, rng=rng, noise=0.0)])
    assert tr.stats["gated_out"] == out + 1      # outside the lost track's gate
    assert asked == [(40.0, 40.0)] and e.state == "tracking"


# --------------------------------------------------------------------------------------
# tracking on generated trajectories
# --------------------------------------------------------------------------------------

def test_initial_estimate_is_highest_score_candidate():
    tr = DiverTracker(cfg_with(confirm_hits=1), SIZE)
    cs = [Candidate(100, 100, 0.5), Candidate(400, 300, 2.0), Candidate(50, 400, 1.0)]
    est = tr.step(0.0, cs)
    assert est.state == "tracking" and (est.x, est.y) == (400.0, 300.0)
    assert tr.stats["acquisitions"] == 1


def test_constant_velocity():
    errs, vel = [], []
    for seed in range(5):
        tr, P, ests = run_scenario("cv", seed)
        assert [e.state for e in ests[:3]] == ["searching", "searching", "tracking"]
        assert all(e.state == "tracking" for e in ests[2:])
        errs.append(rmse(P, ests))
        vel.append(np.mean([e.velocity for e in ests[60:]], axis=0))
        assert tr.stats["resets"] == 0 and tr.warnings == []
    assert np.mean(errs) < 0.7 * MEAS_RMSE
    np.testing.assert_allclose(np.mean(vel, axis=0), [40.0, 0.0], atol=5.0)


@pytest.mark.parametrize("kind", ["turn", "zigzag", "surge", "away"])
def test_manoeuvres_are_followed(kind):
    errs = []
    for seed in range(4):
        tr, P, ests = run_scenario(kind, seed)
        assert all(e.state == "tracking" for e in ests[2:]), kind
        errs.append(rmse(P, ests))
    assert np.mean(errs) < 0.75 * MEAS_RMSE, (kind, errs)


def test_dropped_measurements_coast_then_hold():
    cfg = cfg_with()
    tr, P, ests = run_scenario("cv", 3, cfg, drop=0.3, gap=(6.0, 7.5))
    first = next(i for i, e in enumerate(ests) if e.state == "tracking")
    assert first < 10 and all(e.state == "tracking" for e in ests[first:])
    gap = [e for e in ests if 6.0 <= e.stamp < 7.5]
    assert gap and all(e.coasting for e in gap)
    # predicted (moving) for predict_timeout after the last measurement, then held
    last = max(e.stamp for e in ests if e.stamp < 6.0 and not e.coasting)
    moving = [e for e in gap if e.stamp - last <= cfg.predict_timeout]
    held = [e for e in gap if e.stamp - last > cfg.predict_timeout + 1e-9]
    assert moving[-1].x - moving[0].x > 10.0
    assert max(e.x for e in held) - min(e.x for e in held) < 1e-6
    # the covariance (and so the gate) keeps growing; confidence falls
    assert gap[-1].cov[0, 0] > gap[0].cov[0, 0] and gap[-1].confidence < gap[0].confidence
    assert rmse(P, ests) < MEAS_RMSE
    after = [e for e in ests if e.stamp >= 7.5]
    assert after[3].time_since_update < 0.5 and abs(after[-1].x - P[-1][0]) < 3 * SIGMA


def test_outliers_are_gated_and_counted():
    rng = np.random.default_rng(7)
    P, V = trajectory("cv", 120, rng)
    tr = DiverTracker(cfg_with(), SIZE)
    ests, outliers = [], 0
    for k in range(120):
        cs = [cand(P[k], V[k], rng=rng)]
        if k >= 10 and k % 4 == 0:  # a strong false detection 120 px away, ranked first
            off = 120.0 * np.array([math.cos(k), math.sin(k)])
            cs.insert(0, cand(P[k] + off, V[k], score=3.0, kick=1.2, rng=rng))
            outliers += 1
        if k >= 10 and k % 10 == 5:  # or alone
            cs = [cand(P[k] + (0.0, -150.0), V[k], score=3.0, rng=rng)]
            outliers += 1
        ests.append(tr.step(k * DT, cs))
    # every outlier is rejected (and at most a rare true detection beyond the 99 % gate)
    assert outliers <= tr.stats["gated_out"] <= outliers + 3
    lone = 11  # frames with only the outlier
    assert 119 - lone - 3 <= tr.stats["updates"] <= 119 - lone
    assert all(e.state == "tracking" for e in ests[2:])
    assert rmse(P, ests) < 0.8 * MEAS_RMSE


def crossing(cfg: TrackerConfig, seed: int):
    """Diver A (1.2 Hz) swims right, diver B (1.9 Hz) left, 8 px apart; at the crossing A
    is hidden behind B for 1 s; both are detected with similar scores."""
    rng = np.random.default_rng(seed)
    tr = DiverTracker(cfg, SIZE)
    pa, pb = np.array([150.0, 240.0]), np.array([490.0, 248.0])
    va, vb = np.array([40.0, 0.0]), np.array([-40.0, 0.0])
    for k in range(100):
        t = k * DT
        pa, pb = pa + va * DT, pb + vb * DT
        a = cand(pa, va, score=1.0 + rng.normal(0, 0.05), kick=1.2, rng=rng, noise=6.0)
        b = cand(pb, vb, score=1.0 + rng.normal(0, 0.05), kick=1.9, rng=rng, noise=6.0)
        if k < 3:
            cs = [a]  # A is found first
        elif 3.8 <= t < 4.8:
            cs = [b]  # A hidden behind B
        else:
            cs = sorted([a, b], key=lambda c: -c.score)
        est = tr.step(t, cs)
    return est, pa, pb, tr


def test_crossing_diver_does_not_steal_the_track():
    for seed in range(4):
        est, pa, pb, tr = crossing(cfg_with(), seed)
        assert est.state == "tracking"
        assert math.hypot(est.x - pa[0], est.y - pa[1]) < 3 * SIGMA
        assert est.kick_hz == pytest.approx(1.2, abs=0.1)
        assert tr.stats["signature_rejected"] > 0
    # the scenario is hard: without the kick signature the crossing diver wins
    stolen = 0
    for seed in range(4):
        est, pa, pb, _ = crossing(cfg_with(signature_weight=0.0, signature_min_similarity=0.0,
                                           reacquire_min_similarity=0.0), seed)
        stolen += math.hypot(est.x - pb[0], est.y - pb[1]) < 3 * SIGMA
    assert stolen >= 3


# --------------------------------------------------------------------------------------
# lifecycle
# --------------------------------------------------------------------------------------

def acquire(tr: DiverTracker, p=(320.0, 240.0), frames: int = 10, t0: float = 0.0,
            kick: float = 1.2, seed: int = 0) -> float:
    rng = np.random.default_rng(seed)
    for k in range(frames):
        tr.step(t0 + k * DT, [cand(p, rng=rng, kick=kick, noise=2.0)])
    return t0 + (frames - 1) * DT


def test_lifecycle_searching_tracking_lost_searching_and_back():
    cfg = cfg_with(confirm_hits=4, predict_timeout=0.4, lost_timeout=1.5, forget_timeout=4.0)
    tr = DiverTracker(cfg, SIZE)
    states = [tr.step(k * DT, [cand((320, 240), noise=1.0)]).state for k in range(6)]
    assert states == ["searching"] * 3 + ["tracking"] * 3
    assert tr.stats["acquisitions"] == 1
    t_last = 5 * DT
    seen = {}
    for dt in (0.2, 0.4, 0.6, 1.4, 1.6, 3.9, 4.1):
        e = tr.step(t_last + dt, [])
        seen[dt] = (e.state, e.coasting, math.isnan(e.x))
    assert seen[0.2] == ("tracking", True, False)
    assert seen[0.6] == ("tracking", True, False)
    assert seen[1.4] == ("tracking", True, False)
    assert seen[1.6] == ("lost", True, False)
    assert seen[3.9] == ("lost", True, False)
    assert seen[4.1] == ("searching", False, True)
    assert tr.stats["lost_events"] == 1 and tr.stats["forgotten"] == 1
    # a new diver: back to tracking after confirm_hits detections
    t = t_last + 4.2
    states = [tr.step(t + k * DT, [cand((100, 100), noise=1.0)]).state for k in range(4)]
    assert states == ["searching"] * 3 + ["tracking"]
    assert tr.stats["acquisitions"] == 2


def test_tentative_track_is_replaced_or_dropped():
    tr = DiverTracker(cfg_with(), SIZE)
    tr.step(0.0, [Candidate(100, 100, 1.0)])
    tr.step(0.1, [Candidate(500, 400, 1.0)])  # far outside the gate: restart there
    assert tr._track is not None and abs(tr._track.ukf.x[0] - 500) < 1e-9
    assert tr.step(0.2, [Candidate(501, 401, 1.0)]).state == "searching"  # 2 of 3 hits
    tr.step(0.3, [])
    tr.step(0.9, [])  # longer than predict_timeout without candidates
    assert tr._track is None and tr.stats["tentative_dropped"] == 1


def test_reacquisition_in_lost_prefers_the_lost_divers_signature():
    cfg = cfg_with()
    tr = DiverTracker(cfg, SIZE)
    t = acquire(tr, kick=1.2, frames=15)
    t += cfg.lost_timeout + 0.2
    assert tr.step(t, []).state == "lost"
    rng = np.random.default_rng(3)
    impostor = cand((330.0, 240.0), kick=1.9, score=1.2, rng=rng, noise=0.0)  # nearer, best
    diver = cand((350.0, 260.0), kick=1.2, score=1.0, rng=rng, noise=0.0)
    e = tr.step(t + DT, [impostor, diver])
    assert e.state == "tracking" and tr.stats["reacquisitions"] == 1
    assert math.hypot(e.x - 350.0, e.y - 260.0) < math.hypot(e.x - 330.0, e.y - 240.0)


def test_reacquisition_outside_the_gate_needs_a_matching_signature():
    cfg = cfg_with()
    tr = DiverTracker(cfg, SIZE)
    t = acquire(tr, kick=1.2, frames=15) + cfg.lost_timeout + 0.2
    assert tr.step(t, []).state == "lost"
    rng = np.random.default_rng(4)
    e = tr.step(t + DT, [cand((40.0, 40.0), kick=1.9, rng=rng, noise=0.0)])  # wrong diver
    assert e.state == "lost" and tr.stats["reacquisitions"] == 0
    e = tr.step(t + 2 * DT, [cand((40.0, 40.0), kick=1.2, rng=rng, noise=0.0)])
    assert e.state == "tracking" and tr.stats["reacquisitions"] == 1
    assert (e.x, e.y) == pytest.approx((40.0, 40.0), abs=1.0)
    assert e.kick_hz == pytest.approx(1.2, abs=0.1)


def two_divers(cfg: TrackerConfig, seed: int, a_until: float = 3.0, n: int = 80,
               b_score: float = 1.0, a_score: float = 1.0):
    """Diver A (1.2 Hz) is found first and detected until ``a_until`` (then it stops
    kicking or swims off: no more detections); diver B (1.9 Hz), 370 px away and
    swimming left at 30 px/s, is detected from 1 s on. Returns the estimates and B."""
    rng = np.random.default_rng(seed)
    tr = DiverTracker(cfg, SIZE)
    pa, pb, vb = np.array([150.0, 240.0]), np.array([520.0, 300.0]), np.array([-30.0, 0.0])
    ests, bs = [], []
    for k in range(n):
        t = k * DT
        pb = pb + vb * DT
        cs = []
        if t < a_until:
            cs.append(cand(pa, score=a_score, kick=1.2, rng=rng, noise=4.0))
        if t >= 1.0:
            cs.append(cand(pb, vb, score=b_score, kick=1.9, rng=rng, noise=4.0))
        ests.append(tr.step(t, sorted(cs, key=lambda c: -c.score)))
        bs.append(pb.copy())
    return tr, ests, bs


def test_a_stale_track_hands_over_to_another_divers_tracklet():
    cfg = cfg_with()
    for seed in range(3):
        tr, ests, bs = two_divers(cfg, seed)
        # A leaves at 3.0 s; after switch_after_s without a measurement the track is on B
        t_switch = next(e.stamp for e in ests if math.hypot(e.x - bs[round(e.stamp / DT)][0],
                                                             e.y - bs[round(e.stamp / DT)][1])
                        < 3 * SIGMA)
        assert 3.0 + cfg.switch_after_s - DT <= t_switch <= 3.0 + cfg.switch_after_s + 2 * DT
        assert tr.stats["switches"] == 1
        assert all(e.state == "tracking" for e in ests if e.stamp >= 0.3)
        after = [(e, b) for e, b in zip(ests, bs) if e.stamp > t_switch + 0.5]
        assert all(math.hypot(e.x - b[0], e.y - b[1]) < 3 * SIGMA for e, b in after)
        assert ests[-1].kick_hz == pytest.approx(1.9, abs=0.1)  # B's signature now
    # without the hand-over the track waits at A and is lost (B's kick does not match)
    tr, ests, bs = two_divers(cfg_with(switch_after_s=0.0), 0)
    assert tr.stats["switches"] == 0 and ests[-1].state == "lost"
    assert math.hypot(ests[-1].x - 150.0, ests[-1].y - 240.0) < 3 * SIGMA


def test_a_far_stronger_lasting_kick_takes_over_a_weak_track():
    cfg = cfg_with()
    tr, ests, bs = two_divers(cfg, 1, a_until=99.0, b_score=5.0, a_score=1.0)
    assert tr.stats["switches"] == 1
    e, b = ests[-1], bs[-1]
    assert math.hypot(e.x - b[0], e.y - b[1]) < 3 * SIGMA
    # B lasts switch_after_s before it may take over
    first_on_b = next(e.stamp for e, b in zip(ests, bs) if math.hypot(e.x - b[0], e.y - b[1])
                      < 3 * SIGMA)
    assert first_on_b >= 1.0 + cfg.switch_after_s - 1e-9
    # a similar kick never does (the crossing test above: a similar one steals nothing)
    tr, ests, bs = two_divers(cfg, 1, a_until=99.0, b_score=2.0, a_score=1.0)
    assert tr.stats["switches"] == 0
    assert math.hypot(ests[-1].x - 150.0, ests[-1].y - 240.0) < 3 * SIGMA
    tr, ests, bs = two_divers(cfg_with(switch_evidence_ratio=0.0), 1, a_until=99.0,
                              b_score=5.0)
    assert tr.stats["switches"] == 0


def test_a_track_left_on_a_fading_remnant_hands_over():
    """The tracked diver's detection decays to a remnant (its score below half the
    track's running evidence: the diver swam on, behind the other, or stopped kicking)
    while another diver is detected steadily: after switch_after_s of that the track
    hands over, as if no measurement had come."""
    cfg = cfg_with()
    rng = np.random.default_rng(8)
    tr = DiverTracker(cfg, SIZE)
    t, drop = 0.0, 3.0
    for k in range(70):
        t = k * DT
        cs = [cand((320.0, 240.0), kick=1.2, score=8.0 if t < drop else 2.0, rng=rng,
                   noise=1.0)]
        if t >= 1.0:
            cs.append(cand((560.0, 100.0), kick=1.9, score=5.0, rng=rng, noise=1.0))
        e = tr.step(t, cs)
        if 0.3 <= t < drop - DT + cfg.switch_after_s - 1e-9:  # last good one: drop - DT
            assert math.hypot(e.x - 320.0, e.y - 240.0) < 3 * SIGMA, t
    assert tr.stats["switches"] == 1
    assert math.hypot(e.x - 560.0, e.y - 100.0) < 3 * SIGMA
    # a track whose own detection keeps its level is kept (no hand-over to a similar one)
    tr = DiverTracker(cfg, SIZE)
    for k in range(70):
        cs = [cand((320.0, 240.0), kick=1.2, score=4.0, rng=rng, noise=1.0),
              cand((560.0, 100.0), kick=1.9, score=5.0, rng=rng, noise=1.0)]
        e = tr.step(k * DT, cs if k else cs[:1])
    assert tr.stats["switches"] == 0
    assert math.hypot(e.x - 320.0, e.y - 240.0) < 3 * SIGMA


def test_hand_over_needs_a_confirmed_tracklet_and_skips_a_fading_one():
    cfg = cfg_with()
    tr = DiverTracker(cfg, SIZE)
    t = acquire(tr, kick=1.2, frames=10)
    rng = np.random.default_rng(5)
    # no measurement for longer than switch_after_s; another candidate shows up only
    # every third frame (never confirm_hits frames in a row within predict_timeout)
    for k in range(1, 40):
        cs = [cand((500.0, 100.0), kick=1.9, rng=rng, noise=1.0)] if k % 6 == 0 else []
        e = tr.step(t + k * DT, cs)
    assert tr.stats["switches"] == 0 and e.state == "lost"
    # when the track goes stale, a remnant whose score has just fallen below half its
    # running evidence (a detection that moved on) is passed over for a steady newcomer
    tr = DiverTracker(cfg, SIZE)
    acquire(tr, kick=1.2, frames=10)
    t = 0.9
    remnant, newcomer = (500.0, 100.0), (200.0, 420.0)
    stale = 3.0 + cfg.switch_after_s  # the track's last measurement is at 3.0 s
    while t < 7.0:
        t += DT
        score = 8.0 if t < stale - 0.3 else 2.0
        cs = [cand(remnant, kick=1.9, score=score, rng=rng, noise=1.0)]
        if t < 3.0:
            cs.append(cand((320.0, 240.0), kick=1.2, score=4.0, rng=rng, noise=1.0))
        if t >= stale + 0.05:
            cs.append(cand(newcomer, kick=1.5, score=6.0, rng=rng, noise=1.0))
        e = tr.step(t, cs)
        if t < 3.0 + cfg.switch_after_s - 1e-9:
            assert tr.stats["switches"] == 0
    assert tr.stats["switches"] == 1
    assert math.hypot(e.x - newcomer[0], e.y - newcomer[1]) < 3 * SIGMA


# --------------------------------------------------------------------------------------
# time handling
# --------------------------------------------------------------------------------------

def test_a_frame_sent_again_is_not_a_new_measurement():
    """A frame stamped at the filter's own time (a spectra message sent again) holds no
    new measurement: the filter, its hits and its tracklets are untouched and it is
    counted. (Once it was an update without a predict: three copies of one false
    detection confirmed a track, and a frozen stamp re-applied one measurement until
    the covariance was a hundredth of the measurement noise.)"""
    tr = DiverTracker(cfg_with(confirm_hits=3), SIZE)
    one = [Candidate(325.0, 240.0, 1.0)]
    states = [tr.step(5.0, one).state for _ in range(3)]
    assert states == ["searching"] * 3 and tr.stats["duplicate_stamps"] == 2
    assert tr.stats["acquisitions"] == 0
    tr = DiverTracker(cfg_with(), SIZE)
    t = acquire(tr)
    ukf = tr._track.ukf
    x_before, P_before = ukf.x.copy(), ukf.P.copy()
    updates, hits = tr.stats["updates"], tr._track.hits
    for _ in range(100):
        e = tr.step(t, [Candidate(325.0, 240.0, 1.0)])
    assert tr.stats["duplicate_stamps"] == 100 and tr.stats["updates"] == updates
    assert tr._track.hits == hits
    np.testing.assert_array_equal(ukf.x, x_before)
    np.testing.assert_array_equal(ukf.P, P_before)
    assert e.state == "tracking" and e.stamp == t and np.all(np.isfinite(e.cov))
    # the next new stamp is used as usual
    tr.step(t + DT, [Candidate(325.0, 240.0, 1.0)])
    assert tr.stats["updates"] == updates + 1


def test_sustained_jump_back_resets_the_track_and_says_why():
    tr = DiverTracker(cfg_with(), SIZE)
    t = acquire(tr, t0=100.0)
    for k in range(JUMP_CONFIRM - 1):  # the first frames of a bag loop: outliers so far
        e = tr.step(3.0 + k * DT, [Candidate(50.0, 60.0, 1.0)])
        assert e.state == "tracking" and tr.stats["resets"] == 0
    e = tr.step(3.0 + (JUMP_CONFIRM - 1) * DT, [Candidate(50.0, 60.0, 1.0)])
    assert tr.stats["resets"] == 1 and "back" in tr.last_reset_reason
    assert tr.stats["stamp_jumps"] == 1 and tr.stats["stamp_outliers"] == JUMP_CONFIRM - 1
    assert any("bag loop" in w for w in tr.warnings)
    assert e.state == "searching" and tr.time == pytest.approx(3.0 + (JUMP_CONFIRM - 1) * DT)
    assert abs(tr._track.ukf.x[0] - 50.0) < 1e-9  # the frame starts the new track
    # with a tolerance a slightly older frame is ignored instead
    tr2 = DiverTracker(cfg_with(stale_tolerance_s=0.05), SIZE)
    t = acquire(tr2)
    e = tr2.step(t - 0.03, [Candidate(0.0, 0.0, 1.0)])
    assert tr2.stats["stale_frames"] == 1 and tr2.stats["resets"] == 0
    assert e.state == "tracking" and tr2.time == pytest.approx(t)


@pytest.mark.parametrize("offset", [1e8, 30.0, -1e8, -50.0, -1.0])
def test_a_lone_outlier_stamp_is_dropped_and_counted(offset):
    """Issue 17.2: one frame stamped far in the future or the past keeps the track."""
    tr = DiverTracker(cfg_with(), SIZE)
    rng = np.random.default_rng(3)
    t = 0.0
    for k in range(30):
        t = 100.0 + k * DT
        tr.step(t, [cand((100 + 4.0 * k, 240.0), (40.0, 0.0), rng=rng, noise=1.0)])
    assert tr.state == "tracking"
    e = tr.step(t + offset, [cand((500.0, 100.0), rng=rng, noise=1.0)])
    assert e.state == "tracking" and tr.stats["stamp_outliers"] == 1
    assert tr.time == pytest.approx(t)
    for k in range(30, 40):
        t = 100.0 + k * DT
        e = tr.step(t, [cand((100 + 4.0 * k, 240.0), (40.0, 0.0), rng=rng, noise=1.0)])
        assert e.state == "tracking" and not e.coasting
    assert tr.stats["resets"] == 0 and tr.stats["stamp_jumps"] == 0


def test_reported_state_is_coasting_past_predict_timeout():
    """Issue 15.2: the published state is the truth: an unmeasured track past
    predict_timeout is "coasting", not "tracking"."""
    cfg = cfg_with()
    tr = DiverTracker(cfg, SIZE)
    t = acquire(tr)
    e = tr.step(t + 0.1, [])
    assert e.coasting and reported_state(e, cfg.predict_timeout) == "tracking"
    e = tr.predict_to(t + cfg.predict_timeout + 0.2)
    assert e.state == "tracking" and reported_state(e, cfg.predict_timeout) == "coasting"
    e = tr.predict_to(t + cfg.lost_timeout + 0.2)
    assert reported_state(e, cfg.predict_timeout) == "lost"


def test_long_gap_is_a_gap_not_a_long_drift():
    cfg = cfg_with()
    tr = DiverTracker(cfg, SIZE)
    rng = np.random.default_rng(2)
    for k in range(30):
        e = tr.step(k * DT, [cand((100 + 4.0 * k, 240.0), (40.0, 0.0), rng=rng, noise=1.0)])
    x_last = e.x
    e = tr.step(2.9 + 3.0, [])
    assert tr.stats["gaps"] == 1 and e.state == "lost"
    # drift only over predict_timeout: about 40 px/s * 0.5 s, not 40 px/s * 3 s
    assert 0.5 * 40 * cfg.predict_timeout < e.x - x_last < 1.5 * 40 * cfg.predict_timeout
    e = tr.step(2.9 + 3.0 + cfg.forget_timeout, [])
    assert e.state == "searching" and tr.stats["gaps"] == 2


def test_predict_to_looks_ahead_without_moving_the_filter():
    tr = DiverTracker(cfg_with(), SIZE)
    rng = np.random.default_rng(5)
    for k in range(30):
        tr.step(k * DT, [cand((100 + 4.0 * k, 240.0), (40.0, 0.0), rng=rng, noise=1.0)])
    t = 2.9
    x0 = tr._track.ukf.x.copy()
    a = tr.predict_to(t + 0.3)
    b = tr.predict_to(t + 0.3)
    assert a.x == b.x and a.x > x0[0] + 5.0 and a.coasting and a.stamp == t + 0.3
    np.testing.assert_array_equal(tr._track.ukf.x, x0)
    assert tr.time == pytest.approx(t)
    # a frame stamped before the timer's look-ahead is still in order
    e = tr.step(t + 0.1, [cand((100 + 4.0 * 31, 240.0), rng=rng, noise=1.0)])
    assert tr.stats["resets"] == 0 and e.state == "tracking" and not e.coasting
    # the look-ahead equals a predict-only frame at the same stamp
    c = tr.predict_to(t + 0.4)
    d = tr.step(t + 0.4, [])
    assert c.x == pytest.approx(d.x) and c.cov == pytest.approx(d.cov)
    # lifecycle at the asked time without committing it
    assert tr.predict_to(t + 0.1 + 2.5).state == "lost" and tr.state == "tracking"
    assert tr.predict_to(t + 0.1 + 7.0).state == "searching"
    assert tr.predict_to(0.0).stamp == pytest.approx(t + 0.4)  # nothing before the filter


# --------------------------------------------------------------------------------------
# numerical hygiene and robustness
# --------------------------------------------------------------------------------------

def test_nan_and_malformed_candidates_are_ignored():
    tr = DiverTracker(cfg_with(), SIZE)
    t = acquire(tr)
    bad = [Candidate(math.nan, 10.0, 5.0), Candidate(10.0, math.inf, 5.0),
           Candidate(10.0, 10.0, math.nan), None,
           Candidate(321.0, 240.0, 1.0, 3, (math.nan, 1.0), math.nan,
                     np.full(16, np.nan), FREQS)]
    e = tr.step(t + DT, bad)
    assert tr.stats["invalid_candidates"] == 4
    assert e.state == "tracking" and not e.coasting
    assert all(math.isfinite(v) for v in (e.x, e.y, *e.velocity)) and np.all(np.isfinite(e.cov))
    e = tr.step(t + 2 * DT, [Candidate(math.nan, math.nan, 1.0)])
    assert e.state == "tracking" and e.coasting and math.isfinite(e.x)
    e = tr.step(math.nan, [])
    assert any("non-finite stamp" in w for w in tr.warnings)


@pytest.mark.parametrize("bad", ["indefinite", "nan", "negative"])
def test_bad_covariance_resets_with_a_warning(bad):
    tr = DiverTracker(cfg_with(), SIZE)
    t = acquire(tr)
    P = {"indefinite": np.array([[100.0, 300.0], [300.0, 100.0]]),
         "nan": np.full((2, 2), np.nan),
         "negative": -np.eye(2)}[bad]
    tr._track.ukf.P = P
    e = tr.step(t + DT, [Candidate(320.0, 240.0, 1.0)])
    assert tr.stats["resets"] == 1
    assert any("numerical" in w for w in tr.warnings)
    assert e.state == "searching" and np.all(np.isfinite(tr._track.ukf.P))
    tr.warnings.clear()
    t2 = acquire(tr, t0=t + 0.2)
    assert tr.step(t2 + DT, [Candidate(320.0, 240.0, 1.0)]).state == "tracking"
    assert tr.warnings == []


def test_covariance_stays_symmetric_positive_definite():
    tr, _, ests = run_scenario("turn", 11, drop=0.2)
    assert sum(e.state == "tracking" for e in ests) > 100
    for e in (e for e in ests if e.state == "tracking"):
        assert np.array_equal(e.cov, e.cov.T)
        assert np.linalg.eigvalsh(e.cov)[0] > 0
        assert 0.0 <= e.confidence <= 1.0


def test_score_scales_measurement_noise():
    from diver_follow.tracking.ukf import meas_cov

    cfg = cfg_with(meas_noise_score_gain=1.0)
    assert meas_cov(cfg, 2.0, 2.0)[0, 0] == pytest.approx(SIGMA ** 2)
    assert meas_cov(cfg, 0.5, 2.0)[0, 0] == pytest.approx((SIGMA * 1.75) ** 2)
    assert meas_cov(cfg_with(), 0.5, 2.0)[0, 0] == pytest.approx(SIGMA ** 2)


def test_set_config_and_reset():
    tr = DiverTracker(cfg_with(), SIZE)
    t = acquire(tr)
    tr.set_config(cfg_with(gate_chi2=13.8, ukf_alpha=0.5))
    assert tr.state == "tracking" and tr.stats["resets"] == 0
    assert tr.step(t + DT, [Candidate(320.0, 240.0, 1.0)]).state == "tracking"
    tr.set_config(cfg_with(state_model="velocity"))
    assert tr.state == "searching" and "state_model" in tr.last_reset_reason
    tr.reset("operator asked")
    assert tr.stats["resets"] == 2 and tr.warnings[-1].endswith("operator asked")
    assert len(tr.drain_warnings()) == 2 and tr.warnings == []
    for i in range(500):
        tr.reset(f"r{i}")
    assert len(tr.warnings) == 100 and tr.warnings[-1].endswith("r499")


def test_works_without_image_size():
    tr = DiverTracker(cfg_with(confirm_hits=1))
    e = tr.step(0.0, [Candidate(-5.0, 2.0, 1.0)])
    e = tr.step(1.0, [])
    assert e.x == pytest.approx(-5.0)  # no border pull without an image size
    tr.step(2.0, [], image_size=SIZE)
    assert tr.model.image_size == SIZE


# --------------------------------------------------------------------------------------
# the paper's convergence claim and filter consistency
# --------------------------------------------------------------------------------------

def updates_to_converge(initial_error: float, seed: int, cfg: TrackerConfig, n: int = 30):
    """Updates after the start until the position error is below 2 measurement sigmas
    and stays there for 10 frames (n = never)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 2 * math.pi)
    off = initial_error * np.array([math.cos(a), math.sin(a)])
    tr = DiverTracker(cfg, SIZE)
    p, v = np.array([200.0, 240.0]), np.array([40.0, 0.0])
    ok = []
    for k in range(n):
        p = p + v * DT
        c = Candidate(*(p + off), 1.0, 1, (1.0, 0.0)) if k == 0 else cand(p, v, rng=rng)
        e = tr.step(k * DT, [c])
        ok.append(e.state != "searching" and math.hypot(e.x - p[0], e.y - p[1]) < 2 * SIGMA)
    return next((i for i in range(n - 10) if all(ok[i:i + 10])), n)


@pytest.mark.parametrize("initial_error", [30.0, 100.0])
def test_ukf_converges_within_the_papers_5_to_7_iterations(initial_error):
    # the bare filter: no gate, confirmed at once, default initial sigma (20 px)
    cfg = cfg_with(gate_chi2=1000.0, confirm_hits=1)
    ks = np.array([updates_to_converge(initial_error, s, cfg) for s in range(60)])
    assert np.median(ks) <= 3
    assert np.percentile(ks, 90) <= 7


def test_tracker_replaces_a_far_start_instead_of_pulling_it_in():
    cfg = cfg_with()  # with the gate and confirm_hits = 3
    ks = [updates_to_converge(150.0, s, cfg) for s in range(30)]
    assert np.median(ks) <= 3  # the confirmation frames, then converged
    assert np.percentile(ks, 90) <= 7


def nis_nees(cfg: TrackerConfig, runs: int, truth_r_scale: float = 1.0, n: int = 100,
             burn: int = 20):
    """Monte Carlo runs whose truth follows the model's assumptions (drift along a known
    heading plus the heading-frame random walk C dt, no image borders). Returns (runs x
    steps) arrays: NIS of every measurement against the look-ahead prediction (so
    gated-out ones count too) and NEES of the posterior."""
    model = DiverMotionModel(cfg)
    nis = np.zeros((runs, n - burn))
    nees = np.zeros((runs, n - burn))
    for r in range(runs):
        rng = np.random.default_rng(900 + r)
        ang = rng.uniform(0, 2 * math.pi)
        e = np.array([math.cos(ang), math.sin(ang)])
        L = np.linalg.cholesky(model.noise_density(e) * DT)
        tr = DiverTracker(cfg)  # no image borders: the truth has none
        p = np.array([320.0, 240.0]) - 200 * e
        for k in range(n):
            p = p + 40.0 * e * DT + L @ rng.normal(size=2)
            z = p + rng.normal(0.0, cfg.meas_noise_px * truth_r_scale, 2)
            pr = tr.predict_to(k * DT)
            est = tr.step(k * DT, [Candidate(z[0], z[1], 1.0, 1, tuple(e), 1.2)])
            if k >= burn:
                assert pr.state == "tracking"
                y = z - (pr.x, pr.y)
                S = pr.cov + np.eye(2) * cfg.meas_noise_px ** 2
                nis[r, k - burn] = y @ np.linalg.solve(S, y)
                d = np.array([est.x, est.y]) - p
                nees[r, k - burn] = d @ np.linalg.solve(est.cov, d)
    return nis, nees


def test_average_nis_is_inside_the_chi_square_band():
    runs = 30
    nis, nees = nis_nees(cfg_with(), runs=runs)
    # time-and-ensemble average of N chi2(2) samples: 99 % band
    N = nis.size
    lo, hi = chi2.ppf([0.005, 0.995], 2 * N) / N
    assert lo < nis.mean() < hi, (nis.mean(), lo, hi)
    # ensemble average at each step (independent runs): 95 % band, >= 90 % of the steps
    lo_k, hi_k = chi2.ppf([0.025, 0.975], 2 * runs) / runs
    inside = np.mean((nis.mean(axis=0) > lo_k) & (nis.mean(axis=0) < hi_k))
    assert inside >= 0.9, inside
    assert lo < nees.mean() < hi + 0.1  # NEES samples are correlated in time
    # the test has teeth: a 1.3x wrong measurement noise fails both
    bad, _ = nis_nees(cfg_with(), runs=runs, truth_r_scale=1.3)
    assert not lo < bad.mean() < hi
    assert np.mean((bad.mean(axis=0) > lo_k) & (bad.mean(axis=0) < hi_k)) < 0.5


def test_position_state_is_not_worse_than_velocity_state():
    """Why 'position' (the paper's 2-D state) stays the default: on a mix of manoeuvres
    with 30 % dropped detections the 4-D state is not more accurate."""
    res = {}
    for model in ("position", "velocity"):
        cfg = cfg_with(state_model=model)
        res[model] = np.mean([rmse(*run_scenario(kind, s, cfg, drop=0.3)[1:])
                              for kind in ("cv", "turn", "away") for s in range(4)])
    assert res["position"] <= res["velocity"]
    assert res["velocity"] < MEAS_RMSE  # the option works, it is just not better


def _garbage_cloud(rng, stamp):
    """A decodable diver/spectra cloud of 1-3 points whose finite numbers are garbage:
    centres far outside the 320x240 image (up to 1e38 px, randomly scaled, so that
    successive ones can fall in a tentative track's widening gate), as a QA flood sends."""
    from types import SimpleNamespace

    from diver_follow import wire
    from diver_follow.nodes.common import header_at

    huge = [1e38, -1e38, 1e30, 1e15, -1e9, 5e6, 2e4, -700.0, 1e10, 1e20]
    k, f = int(rng.integers(1, 4)), 5
    centre = np.column_stack([rng.uniform(0, 300, k), rng.uniform(0, 240, k)])
    for i in range(k):
        if rng.random() < 0.6:
            centre[i, 0] = rng.choice(huge) * rng.uniform(0.5, 1.5)
        if rng.random() < 0.3:
            centre[i, 1] = rng.choice(huge) * rng.uniform(0.5, 1.5)
    res = SimpleNamespace(
        freqs=np.linspace(0.5, 4.0, f), direction=np.arange(k), centre=centre,
        start=centre, end=centre, velocity=np.tile([1.0, 0.0], (k, 1)),
        score=rng.uniform(0.1, 5.0, k), candidates=np.arange(k),
        band_energy=np.full(k, 2.0), ratio=np.ones(k), similarity=np.full(k, 0.8),
        kick_hz=np.full(k, 1.5), frame_rate=10.0, image_size=(320, 240),
        amplitude=rng.uniform(0, 1, (k, f)))
    return wire.encode_spectra(res, header_at(stamp, "cam"))


def test_garbage_flood_never_reaches_the_filter():
    """Issue 17.5: a flood of decodable clouds with absurd coordinates. Accepted, they
    reach the UKF: a tentative track follows garbage, its velocity spread and so its
    covariance explode, and an update loses positive definiteness (a "numerical failure"
    reset). The wire gate refuses them with a reason and the filter never fails."""
    pytest.importorskip("sensor_msgs.msg")
    from diver_follow import wire
    from diver_follow.pipeline import candidates_from_spectra

    rng = np.random.default_rng(0)
    failures = refused = 0
    for run in range(40):
        tr = DiverTracker(cfg_with(), (320, 240))
        for i in range(60):
            msg = _garbage_cloud(rng, 100.0 + 0.1 * i)
            try:
                spectra = wire.decode_spectra(msg)
            except wire.WireError as exc:
                assert "outside the 320x240 image" in str(exc)
                refused += 1
                continue
            with np.errstate(all="ignore"):
                tr.step(spectra.stamp, candidates_from_spectra(spectra), spectra.image_size)
        failures += sum("numerical failure" in w for w in tr.warnings)
    assert refused > 0
    assert failures == 0


def test_candidates_outside_the_image_never_reach_the_filter():
    """The core gate, for callers without the wire (the offline pipeline)."""
    tr = DiverTracker(cfg_with(), SIZE)
    t = acquire(tr)
    bad = [Candidate(3e38, 240.0, 9.0), Candidate(320.0, -1e15, 9.0),
           Candidate(1e7, 1e7, 9.0)]
    for k in range(1, 20):
        e = tr.step(t + k * DT, bad + [Candidate(320.0, 240.0, 1.0)])
        assert e.state == "tracking" and abs(e.x - 320.0) < 30.0
    assert tr.stats["invalid_candidates"] == 3 * 19 and tr.stats["resets"] == 0


def test_the_range_proxy_is_never_carried_over_a_step_that_did_not_measure_it():
    """The surge axis's range proxy (``pipeline.RangeProxy``): the filtered 1/sqrt(band
    energy) of the candidate nearest a measured estimate, NaN on a step with no candidate
    near it, while coasting, or with no usable energy, and forgotten when the track is
    not "tracking". (It once kept the last value for ever: the surge PID stepped on a
    frozen range while the diver came closer, and its own watchdog never fired.)"""
    from types import SimpleNamespace as NS

    from diver_follow.pipeline import RangeProxy

    def spectra(*cands):      # (x, y, band energy) per candidate
        return NS(candidates=list(range(len(cands))),
                  centre=np.array([c[:2] for c in cands], float).reshape(-1, 2),
                  band_energy=np.array([c[2] for c in cands], float))

    def est(x=100.0, y=100.0, state="tracking", coasting=False):
        return NS(x=x, y=y, state=state, coasting=coasting)

    r = RangeProxy(radius_px=80.0, smoothing=0.5)
    assert r.update(spectra((110.0, 100.0, 4.0)), est()) == pytest.approx(0.5)
    assert r.update(spectra((110.0, 100.0, 1.0)), est()) == pytest.approx(0.75)  # filtered
    assert math.isnan(r.update(spectra((300.0, 100.0, 1.0)), est()))           # none near
    assert math.isnan(r.update(spectra(), est()))                               # none at all
    assert math.isnan(r.update(spectra((100.0, 100.0, 1.0)), est(coasting=True)))
    assert math.isnan(r.update(spectra((100.0, 100.0, 0.0)), est()))            # no energy
    assert math.isnan(r.update(spectra((100.0, 100.0, math.nan)), est()))
    # back on the same track: the filter resumes from where it was
    assert r.update(spectra((100.0, 100.0, 1.0)), est()) == pytest.approx(0.875)
    # a lost track forgets it: the next diver starts from its own range
    assert math.isnan(r.update(spectra((100.0, 100.0, 1.0)), est(state="lost")))
    assert r.update(spectra((100.0, 100.0, 16.0)), est()) == pytest.approx(0.25)
