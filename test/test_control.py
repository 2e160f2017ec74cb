"""Controller core: one test per PID behaviour (after control_toolbox's pid_tests.cpp),
the servo watchdog, a fuzz for finiteness, and a closed-loop check of the default gains.

Pure Python; no rclpy, no wall clock. Times are simulated seconds.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from diver_follow.control import (MODES, PID, SERVO_PARAMS, Command, Estimate, PIDGains,
                                  ServoConfig, ServoController, ServoLoop, default_config)
from diver_follow.stamps import JUMP_CONFIRM
from diver_follow.params import ParamError, build_config, param_value

W, H = 768, 576
INF = math.inf


def est(t, x=W / 2, y=H / 2, state="tracking", **kw):
    return Estimate(t, state, x, y, W, H, **kw)


def positive_zero(v):
    return v == 0.0 and math.copysign(1.0, v) == 1.0


# ======================================================================================
# PID, one behaviour per test
# ======================================================================================


def test_p_only():
    pid = PID(kp=0.5)
    assert pid.update(0.5, 0.0, 1.0) == 0.25
    assert pid.update(1.0, 0.0, 1.0) == 0.5
    assert pid.update(-1.0, 0.0, 1.0) == -0.5
    assert pid.update(0.0, -1.0, 1.0) == 0.5        # error = setpoint - measurement
    assert pid.update(4.0, 0.0, 1.0) == 1.0         # saturated to the output clamp
    assert pid.integral == 0.0


def test_i_only():
    # Forward Euler, one step behind (control_toolbox): the command uses the integral
    # accumulated up to the previous sample.
    pid = PID(ki=1.0, antiwindup="none")
    assert pid.update(0.25, 0.0, 1.0) == 0.0
    assert pid.update(0.25, 0.0, 1.0) == 0.25
    assert pid.update(0.25, 0.0, 1.0) == 0.5
    assert pid.update(-0.5, 0.0, 1.0) == 0.75
    assert pid.update(0.0, 0.0, 1.0) == 0.25
    assert pid.integral == 0.25


def test_d_only_on_measurement_finite_difference_and_filter():
    pid = PID(kd=0.5)
    assert pid.update(0.0, 0.0, 0.5) == 0.0         # first sample: no history, no D
    assert pid.update(0.0, 0.25, 0.5) == -0.25      # rate 0.5/s -> -kd*rate
    assert pid.update(0.0, 0.25, 0.5) == 0.0
    # Low-pass: tau = dt -> alpha = 1/2.
    pid = PID(kd=1.0, d_filter_tau=1.0)
    pid.update(0.0, 0.0, 1.0)
    assert pid.update(0.0, 0.5, 1.0) == -0.25       # raw rate 0.5, filtered 0.25
    assert pid.update(0.0, 0.5, 1.0) == -0.125      # raw 0, filtered 0.125


def test_d_only_from_measured_rate():
    pid = PID(kd=0.5, d_filter_tau=1.0)
    pid.update(0.0, 0.0, 0.5)
    assert pid.update(0.0, 0.0, 0.5, measurement_rate=1.0) == -0.5   # used as is
    # NaN rate: fall back to the finite difference (0 here), not a bad sample.
    # The filter carries on from the measured rate (alpha = 0.5/1.5), so no step.
    assert pid.update(0.0, 0.0, 0.5, measurement_rate=math.nan) == pytest.approx(-1.0 / 3.0)
    assert pid.bad_samples == 0


def test_full_pid():
    pid = PID(kp=0.5, ki=0.25, kd=0.125, antiwindup="none")
    assert pid.update(1.0, 0.0, 0.5) == 0.5         # p 0.5, i 0, d 0
    assert pid.integral == 0.125
    assert pid.update(1.0, 0.5, 0.5) == 0.25        # p 0.25, i 0.125, d -0.125
    assert pid.integral == 0.1875
    assert pid.update(1.0, 0.5, 0.5) == 0.4375      # p 0.25, i 0.1875, d 0
    assert pid.terms == {"p": 0.25, "i": 0.1875, "d": 0.0, "u_unsat": 0.4375, "u": 0.4375}


def test_back_calculation_antiwindup():
    # One step, by the formula: i += ki*e*dt + min(kt*dt, 1)*(u_sat - u_unsat).
    pid = PID(kp=1.0, ki=1.0, kt=1.0, antiwindup="back_calculation")
    assert pid.update(2.0, 0.0, 0.25) == 1.0
    assert pid.integral == pytest.approx(0.5 + 0.25 * (1.0 - 2.0))
    # kt*dt is capped at 1 so a long dt cannot over-correct.
    pid = PID(kp=1.0, ki=1.0, kt=100.0, antiwindup="back_calculation")
    pid.update(2.0, 0.0, 0.25)
    assert pid.integral == pytest.approx(0.5 - 1.0)
    # kt = 0: control_toolbox's default, ki/kp (kd = 0) = 1/s here.
    auto = PID(kp=1.0, ki=1.0, kt=0.0, antiwindup="back_calculation")
    auto.update(2.0, 0.0, 0.25)
    assert auto.integral == pytest.approx(0.25)

    # Against no anti-windup: saturate for 2 s, then reverse the error.
    bc = PID(kp=1.0, ki=1.0, kt=2.0, antiwindup="back_calculation")
    raw = PID(kp=1.0, ki=1.0, antiwindup="none")
    for _ in range(8):
        bc.update(2.0, 0.0, 0.25)
        raw.update(2.0, 0.0, 0.25)
    assert abs(bc.integral) < 1e-12                  # held where p alone hits the limit
    assert raw.integral == pytest.approx(4.0)        # wound up
    assert bc.update(-0.5, 0.0, 0.25) == pytest.approx(-0.5)   # leaves saturation at once
    assert raw.update(-0.5, 0.0, 0.25) == 1.0                  # still stuck at the limit


def test_antiwindup_ignores_slew_limit():
    # While the slew limit holds the output back, the integrator runs as normal: only
    # the clamp counts as saturation (else every acquisition would unwind it).
    for aw in ("back_calculation", "conditional"):
        pid = PID(kp=1.0, ki=1.0, kt=1.0, antiwindup=aw, rate_limit=0.5)
        assert pid.update(0.4, 0.0, 0.1) == pytest.approx(0.05)
        assert pid.integral == pytest.approx(0.04)


def test_conditional_antiwindup():
    pid = PID(kp=1.0, ki=1.0, antiwindup="conditional")
    for _ in range(4):                               # saturated, error pushes further
        assert pid.update(2.0, 0.0, 0.25) == 1.0
    assert pid.integral == 0.0
    pid.update(-0.5, 0.0, 0.25)                      # not saturated: integrates
    assert pid.integral == pytest.approx(-0.125)
    # Saturated (by D) but the error pulls out of the limit: integrates.
    pid = PID(ki=1.0, kd=1.0, antiwindup="conditional")
    pid.update(0.0, 0.5, 0.25, measurement_rate=-5.0)
    assert pid.command == 1.0
    assert pid.integral == pytest.approx(-0.125)


def test_output_clamp():
    pid = PID(kp=1.0, u_min=-0.5, u_max=0.5)
    for e, u in [(0.25, 0.25), (0.5, 0.5), (1.0, 0.5), (10.0, 0.5), (100.0, 0.5),
                 (-0.25, -0.25), (-1.0, -0.5), (-100.0, -0.5)]:
        assert pid.update(e, 0.0, 1.0) == u


def test_no_clamp():
    # No u clamp: the output follows p*e; only the final [-1, 1] saturation applies.
    pid = PID(kp=0.01, u_min=-INF, u_max=INF)
    assert pid.update(50.0, 0.0, 1.0) == 0.5
    assert pid.update(-75.0, 0.0, 1.0) == -0.75
    assert pid.update(200.0, 0.0, 1.0) == 1.0
    assert pid.update(-1e9, 0.0, 1.0) == -1.0
    clamped = PID(kp=0.01, u_min=-0.25, u_max=0.25)
    assert clamped.update(50.0, 0.0, 1.0) == 0.25


def test_integral_clamp():
    pid = PID(ki=1.0, i_min=-0.2, i_max=0.3, antiwindup="none")
    outs = [pid.update(1.0, 0.0, 1.0) for _ in range(4)]
    assert outs == [0.0, 0.3, 0.3, 0.3]
    assert pid.integral == 0.3
    for _ in range(4):
        pid.update(-1.0, 0.0, 1.0)
    assert pid.integral == -0.2
    assert pid.command == -0.2


def test_dt_zero_keeps_last_command():
    pid = PID(kp=0.5, ki=0.5, kd=0.1, antiwindup="none")
    twin = PID(kp=0.5, ki=0.5, kd=0.1, antiwindup="none")
    for m in (0.0, 0.1, 0.2):
        pid.update(1.0, m, 0.1)
        twin.update(1.0, m, 0.1)
    last, integ = pid.command, pid.integral
    assert pid.update(-5.0, 7.0, 0.0) == last       # nothing updated
    assert pid.integral == integ
    assert pid.update(1.0, 0.3, 0.1) == twin.update(1.0, 0.3, 0.1)


def test_dt_negative_raises():
    pid = PID(kp=1.0, ki=1.0)
    pid.update(0.5, 0.0, 0.1)
    before = (pid.command, pid.integral)
    with pytest.raises(ValueError, match="negative dt"):
        pid.update(0.5, 0.0, -0.1)
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError):
            pid.update(0.5, 0.0, bad)
    assert (pid.command, pid.integral) == before


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nan_error_never_enters_integrator(bad):
    pid = PID(kp=0.5, ki=1.0, kd=0.2, antiwindup="none")
    twin = PID(kp=0.5, ki=1.0, kd=0.2, antiwindup="none")
    for m in (0.0, 0.1):
        pid.update(0.5, m, 0.1)
        twin.update(0.5, m, 0.1)
    last, integ = pid.command, pid.integral
    assert pid.update(0.5, bad, 0.1) == last        # measurement
    assert pid.update(bad, 0.1, 0.1) == last        # setpoint
    assert pid.integral == integ
    assert pid.bad_samples == 2
    # Terms that overflow are refused the same way.
    assert pid.update(0.5, 1.7e308, 1e-300) == last
    assert pid.bad_samples == 3
    for m in (0.2, 0.3):                             # and nothing leaked into the state
        assert pid.update(0.5, m, 0.1) == twin.update(0.5, m, 0.1)


def test_bad_bounds_rejected():
    for kw in (dict(i_min=0.5, i_max=0.2), dict(u_min=0.5, u_max=-0.5),
               dict(u_min=0.0, u_max=0.0), dict(i_min=0.0, i_max=0.0),
               dict(i_min=0.1, i_max=0.5),
               dict(kp=-1.0), dict(ki=math.nan), dict(antiwindup="magic")):
        with pytest.raises(ValueError):
            PID(**kw)
        with pytest.raises(ValueError):
            PIDGains(**kw).validate()
    pid = PID(kp=1.0)
    with pytest.raises(ValueError):
        pid.set_gains(u_min=1.0, u_max=-1.0)
    assert pid.gains.u_max == 1.0                     # old gains kept
    # Through the parameter table: cross-field rules from ServoConfig.check().
    with pytest.raises(ParamError, match="i_min"):
        build_config(ServoConfig, SERVO_PARAMS, {"yaw.i_min": 0.3, "yaw.i_max": 0.1})
    with pytest.raises(ParamError, match=r"yaw\.i_min \(0\) must be < yaw\.i_max"):
        build_config(ServoConfig, SERVO_PARAMS, {"yaw.i_min": 0.0, "yaw.i_max": 0.0})
    with pytest.raises(ParamError, match=r"heave\.u_min"):
        build_config(ServoConfig, SERVO_PARAMS, {"heave.u_min": 0.0, "heave.u_max": 0.0})
    with pytest.raises(ParamError, match="stale_timeout"):
        build_config(ServoConfig, SERVO_PARAMS, {"stale_timeout": 0.02, "rate": 20.0})
    with pytest.raises(ParamError):                   # table range
        build_config(ServoConfig, SERVO_PARAMS, {"yaw.kp": -1.0})
    cfg = default_config()
    with pytest.raises(ValueError, match="sign"):
        dataclasses.replace(cfg, yaw_sign=0).check()
    with pytest.raises(ValueError, match="u_min"):
        dataclasses.replace(cfg, surge=dataclasses.replace(cfg.surge, u_min=0.4,
                                                            u_max=0.1)).check()
    servo = ServoController(cfg)
    with pytest.raises(ValueError):
        servo.set_config(dataclasses.replace(
            cfg, yaw=dataclasses.replace(cfg.yaw, i_min=0.5, i_max=-0.5)))
    assert servo.config is cfg


def test_bumpless_gain_change():
    def warmed(**kw):
        pid = PID(kp=0.5, ki=0.5, antiwindup="none", u_min=-INF, u_max=INF, **kw)
        for _ in range(20):
            pid.update(0.4, 0.0, 0.1)
        return pid

    step = 0.5 * 0.4 * 0.1                           # one normal integral increment
    # ki change: the integrator stores the integral of ki*e, so nothing jumps.
    pid = warmed()
    u0 = pid.command
    pid.set_gains(ki=2.0)
    assert pid.update(0.4, 0.0, 0.1) == pytest.approx(u0 + step)
    naive_jump = (2.0 - 0.5) * (20 * 0.4 * 0.1)      # ki * integral(e) form would jump
    assert naive_jump > 1.0
    # kp change: the change of p is transferred into the integral term.
    pid = warmed()
    u0 = pid.command
    pid.set_gains(kp=1.5)
    assert pid.update(0.4, 0.0, 0.1) == pytest.approx(u0 + step)
    # ...which is the mechanism: without the transfer the output jumps by dkp*e.
    pid = warmed()
    u0 = pid.command
    pid.set_gains(kp=1.5, bumpless=False)
    assert pid.update(0.4, 0.0, 0.1) == pytest.approx(u0 + step + 1.0 * 0.4)
    # ki == 0: nothing can absorb a kp step; the slew limit bounds it.
    pid = PID(kp=0.5, rate_limit=1.0)
    for _ in range(20):
        pid.update(0.4, 0.0, 0.1)
    pid.set_gains(kp=1.5)
    assert pid.update(0.4, 0.0, 0.1) == pytest.approx(0.2 + 0.1)


def test_rate_limit():
    pid = PID(kp=1.0, rate_limit=1.0)
    outs = [pid.update(0.5, 0.0, 0.1) for _ in range(7)]
    assert outs == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.5, 0.5])
    assert pid.update(-0.5, 0.0, 0.5) == pytest.approx(0.0)   # 1/s * 0.5 s
    assert pid.update(-0.5, 0.0, 0.5) == pytest.approx(-0.5)
    free = PID(kp=1.0)
    assert free.update(0.5, 0.0, 0.1) == 0.5
    # Saturation comes after the slew limit.
    assert PID(kp=10.0, rate_limit=100.0).update(1.0, 0.0, 1.0) == 1.0


def test_deadband():
    pid = PID(kp=1.0, ki=1.0, deadband=0.1, antiwindup="none")
    assert pid.update(0.05, 0.0, 0.5) == 0.0
    assert pid.update(-0.1, 0.0, 0.5) == 0.0         # inclusive
    assert pid.integral == 0.0
    assert pid.update(0.2, 0.0, 0.5) == 0.2
    assert pid.integral == pytest.approx(0.1)
    assert pid.update(0.05, 0.0, 0.5) == pytest.approx(0.1)   # P silent, I holds
    assert pid.integral == pytest.approx(0.1)


def test_derivative_on_measurement_no_kick_on_setpoint_step():
    pid = PID(kd=1.0)
    pid.update(0.0, 0.3, 0.1)
    assert pid.update(1.0, 0.3, 0.1) == 0.0          # setpoint step: no kick
    assert pid.update(1.0, 0.4, 0.1) == pytest.approx(-1.0)   # measurement moves: D acts
    pid = PID(kp=0.5, kd=1.0)
    pid.update(0.0, 0.3, 0.1)
    before = pid.command
    # Derivative on error would add kd*1.0/0.1 = 10 here.
    assert pid.update(1.0, 0.3, 0.1) == pytest.approx(before + 0.5)


def test_reset():
    pid = PID(kp=0.5, ki=1.0, kd=0.5, rate_limit=1.0, antiwindup="none")
    for m in (0.0, 0.1, 0.2):
        pid.update(1.0, m, 0.1)
    pid.reset()
    assert (pid.command, pid.integral) == (0.0, 0.0)
    assert pid.update(1.0, 5.0, 0.1) == pytest.approx(-0.1)   # no D from old history
    pid.reset(command=0.5)
    assert pid.update(0.0, 0.0, 0.1) == pytest.approx(0.4)    # slews from 0.5


# ======================================================================================
# Parameters
# ======================================================================================


def test_table_matches_config():
    names = [s.name for s in SERVO_PARAMS]
    assert len(names) == len(set(names))
    fields = [f.name for f in dataclasses.fields(ServoConfig)]
    assert fields == ["yaw", "heave", "surge"] + [n for n in names if "." not in n]
    cfg = build_config(ServoConfig, SERVO_PARAMS, {})
    assert all(param_value(cfg, s.name) == s.default for s in SERVO_PARAMS)
    assert isinstance(cfg.yaw, PIDGains) and cfg.axis_gains("heave") is cfg.heave
    cfg.check()
    assert cfg == default_config()
    assert (cfg.setpoint_x, cfg.setpoint_y, cfg.enabled_at_start) == (0.5, 0.5, False)
    for axis in ("yaw", "heave", "surge"):
        for suffix in ("kp", "ki", "kd", "i_min", "i_max", "u_min", "u_max", "antiwindup",
                       "kt", "deadband", "d_filter_tau", "rate_limit"):
            assert f"{axis}.{suffix}" in names
    for s in SERVO_PARAMS:
        assert s.description
        if s.kind is float:
            assert s.unit, s.name
    cfg2 = build_config(ServoConfig, SERVO_PARAMS, {"yaw.kp": 2, "yaw.antiwindup": "none"})
    assert cfg2.yaw.kp == 2.0 and cfg2.axis_gains("yaw").antiwindup == "none"
    # YAML nests dotted names: {"yaw": {"kp": ..}} is the same as {"yaw.kp": ..}.
    assert build_config(ServoConfig, SERVO_PARAMS, {"yaw": {"kp": 2, "antiwindup": "none"}}) \
        == cfg2
    with pytest.raises(ParamError, match=r"unknown parameter\(s\): yaw\.kpp"):
        build_config(ServoConfig, SERVO_PARAMS, {"yaw": {"kpp": 2}})


# ======================================================================================
# Servo: mapping, watchdog, enable
# ======================================================================================


def servo(**over):
    s = ServoController(default_config(**over))
    s.enable(True)
    return s


def feed(s, t0, t1, x=W / 2, y=H / 2, fps=15.0, tick=20.0, state="tracking", **kw):
    """Estimates at ``fps`` and servo ticks at ``tick`` Hz over [t0, t1); returns
    [(now, command)] and the last estimate."""
    out = []
    n = int(round((t1 - t0) * tick))
    e = None
    for k in range(n):
        now = t0 + k / tick
        stamp = t0 + math.floor((now - t0) * fps + 1e-9) / fps
        e = est(stamp, x, y, state=state, **kw)
        out.append((now, s.update(now, e)))
    return out, e


def test_wrench_mapping_and_signs():
    s = servo(**{"yaw.rate_limit": 0.0, "heave.rate_limit": 0.0})
    s.update(0.0, est(0.0, x=0.75 * W, y=0.75 * H))
    c = s.update(0.1, est(0.1, x=0.75 * W, y=0.75 * H))
    assert c.mode == "active"
    assert c.yaw < 0.0          # diver right -> turn right: negative torque.z (FLU)
    assert c.heave < 0.0        # diver below -> go down: negative force.z
    assert c.pitch == 0.0 and c.surge == 0.0
    assert c.to_wrench_tuple() == ((c.surge, 0.0, c.heave), (0.0, c.pitch, c.yaw))
    p = servo(vertical_axis="pitch", yaw_sign=-1, yaw=dict(rate_limit=0.0),
              heave=dict(rate_limit=0.0))
    p.update(0.0, est(0.0, x=0.75 * W, y=0.75 * H))
    cp = p.update(0.1, est(0.1, x=0.75 * W, y=0.75 * H))
    assert cp.yaw == pytest.approx(-c.yaw)
    assert cp.pitch == pytest.approx(-c.heave)  # pitch_sign -1: nose down, +torque.y
    assert cp.pitch > 0.0 and cp.heave == 0.0
    # The yaw error is normalised: (x - setpoint_x*w)/(w/2), P part = kp * that.
    q = servo(setpoint_x=0.25, yaw=dict(rate_limit=0.0, ki=0.0, kd=0.0))
    cq = q.update(0.0, est(0.0, x=0.5 * W))
    assert cq.yaw == pytest.approx(-1.2 * (0.5 * W - 0.25 * W) / (W / 2))


def test_surge_from_range_proxy():
    s = servo(surge=dict(rate_limit=0.0, deadband=0.0))
    c = s.update(0.0, est(0.0, range_proxy=0.15))      # half the desired size: too far
    assert c.surge == pytest.approx(0.6 * (1.0 - 0.15 / 0.3))
    c = s.update(0.1, est(0.1, range_proxy=0.6))       # twice the size: too close
    assert c.surge < 0.0
    # No proxy at all: surge stays 0 while yaw works.
    s = servo(yaw=dict(rate_limit=0.0))
    c = s.update(0.0, est(0.0, x=0.8 * W))
    assert c.mode == "active" and c.yaw != 0.0 and c.surge == 0.0
    # Proxy lost for longer than stale_timeout: surge ramps to 0, yaw carries on.
    s = servo(surge=dict(rate_limit=0.0))
    feed(s, 0.0, 1.0, x=0.6 * W, range_proxy=0.1)
    assert s.diagnostics()["surge"]["output"] > 0.0
    run, _ = feed(s, 1.0, 4.0, x=0.6 * W, range_proxy=math.nan)
    late = [c for now, c in run if now >= 1.0 + 0.5 + 1.0]
    assert late and all(c.surge == 0.0 and c.yaw != 0.0 and c.mode == "active" for c in late)


def test_implausible_position_is_a_bad_sample():
    s = servo()
    s.update(0.0, est(0.0, x=0.7 * W))
    c0 = s.update(0.05, est(0.05, x=0.7 * W))
    pid = s.axis_pid("yaw")
    for k, x in enumerate((1e6, -1e6, math.nan, math.inf)):   # > 5 widths off: garbage
        c = s.update(0.1 + 0.05 * k, est(0.1 + 0.05 * k, x=x))
        assert c.yaw == c0.yaw
    assert pid.bad_samples == 4
    c = s.update(0.3, Estimate(0.3, "tracking", 0.7 * W, H / 2, 0.0, H))   # zero width
    assert c.yaw == c0.yaw and pid.bad_samples == 5


def test_estimates_microseconds_apart_do_not_spike_d():
    s = servo(yaw=dict(rate_limit=0.0))
    s.update(0.0, est(0.0, x=0.6 * W))
    c0 = s.update(0.05, est(0.05, x=0.6 * W))
    c1 = s.update(0.05, est(0.050001, x=0.6 * W + 2.0))   # 2 px in 1 us: 5e3 /s rate
    assert c1.yaw == c0.yaw
    c2 = s.update(0.1, est(0.1, x=0.6 * W + 2.0))         # merged into a 50 ms step
    assert abs(c2.yaw - c0.yaw) < 0.05


def test_holds_between_estimates():
    s = servo()
    s.update(0.0, est(0.0, x=0.7 * W))
    e = est(0.05, x=0.7 * W)
    c1 = s.update(0.05, e)
    integ = s.axis_pid("yaw").integral
    c2 = s.update(0.10, e)                             # same estimate: held, no PID step
    c3 = s.update(0.15, e)
    assert c1 == c2 == c3
    assert s.axis_pid("yaw").integral == integ


def test_watchdog_stale_estimate_ramps_to_zero_and_stays():
    cfg_over = dict(stale_timeout=0.5, ramp_down_time=1.0, vertical_axis="both")
    s = servo(**cfg_over)
    _, last = feed(s, 0.0, 2.0, x=0.8 * W, y=0.3 * H)
    t_last = last.stamp
    held = s.update(2.0, last)
    assert held.mode == "active" and held.yaw < 0.0 and held.heave > 0.0
    assert s.axis_pid("yaw").integral != 0.0
    onset = t_last + 0.5
    prev = abs(held.yaw)
    saw_ramp = False
    for k in range(1, 80):                             # 20 Hz ticks, same stale estimate
        now = 2.0 + k / 20.0
        c = s.update(now, last)
        if now <= onset:
            assert c == dataclasses.replace(held, mode="active")   # held, not extrapolated
        elif now < onset + 1.0:
            assert c.mode == "ramping_down"
            frac = 1.0 - (now - onset) / 1.0
            assert c.yaw == pytest.approx(held.yaw * frac)
            assert c.heave == pytest.approx(held.heave * frac)
            assert abs(c.yaw) <= prev
            prev = abs(c.yaw)
            saw_ramp = True
            assert s.axis_pid("yaw").integral == 0.0
        if now >= t_last + 0.5 + 1.0:
            assert c.mode == "stale"
            assert all(positive_zero(v) for v in (c.surge, c.heave, c.pitch, c.yaw))
    assert saw_ramp
    # A None estimate (node has none) ramps from now as well.
    s2 = servo()
    feed(s2, 0.0, 1.0, x=0.8 * W)
    first = s2.update(1.0, None)
    assert first.mode == "ramping_down"
    assert s2.update(2.0, None) == Command.zero("stale")


def test_watchdog_lost_ramps_to_zero_and_resets_integrator():
    s = servo(ramp_down_time=0.5)
    feed(s, 0.0, 2.0, x=0.8 * W)
    yaw_pid = s.axis_pid("yaw")
    assert yaw_pid.integral < 0.0
    run, _ = feed(s, 2.0, 3.5, x=0.8 * W, state="lost")
    assert yaw_pid.integral == 0.0
    assert run[0][1].mode == "ramping_down"
    for now, c in run:
        if now >= 2.0 + 0.5:
            assert c == Command.zero("lost")
    # Re-acquired: starts from zero (integrator empty, output slews from 0).
    c = s.update(3.5, est(3.5, x=0.8 * W))
    assert c.mode == "active"
    assert 0.0 < -c.yaw <= 2.0 * (1.0 / 20.0) + 1e-12     # rate_limit * first dt
    # Re-acquired half-way down the ramp: carries on from the ramp value (slew-limited),
    # neither jumping back up nor dropping to zero.
    s = servo(ramp_down_time=1.0)
    feed(s, 0.0, 2.0, x=0.8 * W)
    held = s.update(2.0, est(2.0, x=0.8 * W)).yaw
    c = s.update(2.5, est(2.0, x=0.8 * W, state="lost"))
    assert c.yaw == pytest.approx(0.5 * held)
    c = s.update(2.55, est(2.55, x=0.8 * W))
    assert c.mode == "active"
    assert abs(c.yaw - 0.5 * held) <= 2.0 / 20.0 + 1e-12
    # Never tracked (searching): zeros.
    s2 = servo()
    run, _ = feed(s2, 0.0, 1.0, x=0.8 * W, state="searching")
    assert all(c == Command.zero("lost") for _, c in run)


def test_disabled_outputs_exact_zeros():
    s = ServoController(default_config())              # enabled_at_start = False
    assert not s.enabled
    run, _ = feed(s, 0.0, 1.0, x=0.9 * W, y=0.1 * H, range_proxy=0.05)
    for _, c in run:
        assert c.mode == "disabled"
        assert all(positive_zero(v) for v in (c.surge, c.heave, c.pitch, c.yaw))
    s.enable(True)
    run, _ = feed(s, 1.0, 2.0, x=0.9 * W, y=0.1 * H, range_proxy=0.05)
    assert run[-1][1].mode == "active" and run[-1][1].yaw != 0.0
    assert s.axis_pid("yaw").integral != 0.0
    s.enable(False)
    assert s.axis_pid("yaw").integral == 0.0         # at once, not at the next update
    c = s.update(2.0, est(2.0, x=0.9 * W))
    assert c == Command.zero("disabled")
    assert all(s.axis_pid(a).integral == 0.0 and s.axis_pid(a).command == 0.0
               for a in ("yaw", "heave", "surge"))
    s.enable(True)                                       # bumpless: from zero
    c = s.update(2.05, est(2.05, x=0.9 * W))
    assert 0.0 < -c.yaw <= 2.0 / 20.0 + 1e-12
    assert s.axis_pid("yaw").integral == pytest.approx(-0.1 * 0.8 / 20.0)  # one step of ki*e


def test_live_config_change_is_bumpless():
    over = {"yaw.rate_limit": 0.0, "yaw.deadband": 0.0}
    s, ref = servo(**over), servo(**over)
    for k in range(30):
        e = est(k / 20.0, x=0.7 * W)
        s.update(k / 20.0, e)
        ref.update(k / 20.0, e)
    # (The transfer into the integrator is limited by yaw.i_max = 0.4: keep dkp*e below.)
    s.set_config(default_config(**over, **{"yaw.kp": 1.8, "yaw.ki": 0.4, "yaw.kd": 1.0}))
    e = est(1.5, x=0.7 * W)
    c, cr = s.update(1.5, e), ref.update(1.5, e)
    assert abs(c.yaw - cr.yaw) < 1e-9                # naive: (1.8-1.2)*0.4 = 0.24 jump
    assert s.config.yaw.kp == 1.8
    c, cr = s.update(1.55, est(1.55, x=0.7 * W)), ref.update(1.55, est(1.55, x=0.7 * W))
    assert abs(c.yaw - cr.yaw) < 0.01                # then only the new ki acts


def test_clock_jump_back_resets():
    s = servo()
    feed(s, 10.0, 11.0, x=0.8 * W)
    c = s.update(0.0, est(0.0, x=0.8 * W))              # bag loop
    assert c == Command.zero("stale") and s.clock_resets == 1
    assert s.axis_pid("yaw").integral == 0.0
    run, _ = feed(s, 0.05, 1.0, x=0.8 * W)
    assert run[-1][1].mode == "active"
    # An estimate stamped far in the future is not trusted either.
    c = s.update(1.0, est(5.0, x=0.8 * W))
    assert c.mode in ("ramping_down", "stale")


def test_fuzz_never_nan_always_in_range():
    rng = np.random.default_rng(20240605)
    weird = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-308, 0.0, -1.0]
    states = ["tracking", "tracking", "tracking", "lost", "searching", "", "TRACKING"]

    def val(scale):
        return float(rng.choice(weird)) if rng.random() < 0.15 else float(
            rng.normal(0.5, 1.0) * scale)

    for trial in range(6):
        over = dict(rate=float(rng.uniform(5.0, 60.0)),
                    ramp_down_time=float(rng.choice([0.0, 0.3, 1.0])),
                    **{"yaw.antiwindup": str(rng.choice(["back_calculation", "conditional",
                                                         "none"])),
                       "heave.kt": float(rng.choice([0.0, 1.0, 50.0]))},
                    vertical_axis=str(rng.choice(["heave", "pitch", "both"])))
        s = ServoController(default_config(**over))
        s.enable(True)
        now, stamp = 0.0, 0.0
        for _ in range(1500):
            now += float(rng.choice([0.0, -0.5, 0.05, 0.01, 1e-9, 2.0],
                                    p=[0.1, 0.03, 0.6, 0.17, 0.05, 0.05]))
            stamp = now - float(rng.choice([0.0, 0.1, 1.0, -0.01, -3.0]))
            if rng.random() < 0.05:
                stamp = float(rng.choice(weird))
            e = None if rng.random() < 0.05 else Estimate(
                stamp, str(rng.choice(states)), val(W), val(H),
                float(rng.choice([W, H, 0, -1, 1e12, math.nan])), float(rng.choice([H, 1])),
                val(100.0), val(100.0), val(0.3))
            if rng.random() < 0.01:
                s.enable(not s.enabled)
            if rng.random() < 0.01:
                s.set_config(default_config(**over, **{"yaw.kp": float(rng.uniform(0, 20))}))
            c = s.update(now, e)
            assert c.mode in MODES
            for v in (c.surge, c.heave, c.pitch, c.yaw):
                assert math.isfinite(v) and -1.0 <= v <= 1.0, (trial, c)
    # The bare PID with garbage, dt >= 0.
    pid = PID(kp=5.0, ki=5.0, kd=5.0, rate_limit=3.0, d_filter_tau=0.1)
    for _ in range(3000):
        u = pid.update(val(1.0), val(1.0), float(rng.choice([0.0, 1e-12, 0.05, 10.0])),
                       val(10.0) if rng.random() < 0.5 else None)
        assert math.isfinite(u) and -1.0 <= u <= 1.0
        assert math.isfinite(pid.integral)


# ======================================================================================
# Closed loop with the default gains
# ======================================================================================

F = 600.0   # focal length, px: 768 px wide -> about 65 deg horizontal FOV


def closed_loop(cfg, T=20.0, fps=15.0, latency=0.1, x0=0.75, y0=0.7, drift_x=0.0,
                drift_y=0.0, noise=1.5, use_vel=False, yaw_gain=0.6, yaw_tau=0.4,
                heave_gain=0.3, heave_tau=0.6, rng_seed=1):
    """Aqua-sized vehicle behind a 768x576 camera. Full yaw command: ``yaw_gain`` rad/s
    after a first-order lag ``yaw_tau``; full heave: ``heave_gain`` m/s with lag
    ``heave_tau``, diver at 2.5 m. The diver's bearing drifts at ``drift_*`` rad/s.
    Frames at ``fps``, seen by the servo ``latency`` s later, pixel noise ``noise``.
    Returns arrays t, ex, ey (normalised image errors from the true bearing)."""
    rng = np.random.default_rng(rng_seed)
    s = ServoController(cfg)
    s.enable(True)
    dt = 1.0 / 400.0
    rng_z = 2.5
    bx = math.atan((x0 * W - W / 2) / F)     # bearing right of the optical axis, rad
    by = math.atan((y0 * H - H / 2) / F)     # bearing below the optical axis, rad
    wz = vz = 0.0                            # yaw rate (FLU, left +), heave speed (up +)
    tz = fz = 0.0
    queue, current = [], None
    next_frame = next_tick = 0.0
    ts, ex, ey = [], [], []
    t = 0.0
    for _ in range(int(T / dt)):
        if t >= next_frame - 1e-12:
            vx = F * (wz + drift_x) / math.cos(bx) ** 2 if use_vel else math.nan
            vy = F * (vz / rng_z + drift_y) / math.cos(by) ** 2 if use_vel else math.nan
            queue.append((t + latency, est(
                t, W / 2 + F * math.tan(bx) + rng.normal(0.0, noise),
                H / 2 + F * math.tan(by) + rng.normal(0.0, noise), vx=vx, vy=vy)))
            next_frame += 1.0 / fps
        while queue and queue[0][0] <= t + 1e-12:
            current = queue.pop(0)[1]
        if t >= next_tick - 1e-12:
            c = s.update(t, current)
            assert c.mode == "active" or current is None or t < latency + 0.1
            tz, fz = c.yaw, c.heave
            next_tick += 1.0 / cfg.rate
        wz += dt * (yaw_gain * tz - wz) / yaw_tau
        vz += dt * (heave_gain * fz - vz) / heave_tau
        # Turning left (wz > 0) moves the diver right in the image; rising moves it down.
        bx += dt * (wz + drift_x)
        by += dt * (vz / rng_z + drift_y)
        ts.append(t)
        ex.append(F * math.tan(bx) / (W / 2))
        ey.append(F * math.tan(by) / (H / 2))
        t += dt
    return np.array(ts), np.array(ex), np.array(ey)


def settling(t, e, band=0.05):
    """(settling time into |e| <= band, overshoot past zero as a fraction of |e0|)."""
    outside = np.nonzero(np.abs(e) > band)[0]
    ts = float(t[outside[-1]]) if outside.size else 0.0
    over = max(0.0, float(np.max(-np.sign(e[0]) * e))) / abs(e[0])
    return ts, over


# (scenario, yaw settle bound s, heave settle bound s, overshoot bound, final |e| bound)
CLOSED_LOOP_CASES = [
    (dict(), 3.0, 4.0, 0.12, 0.03),                                  # nominal, 15 fps
    (dict(fps=10.0, latency=0.2), 3.0, 4.0, 0.12, 0.03),
    (dict(fps=30.0, use_vel=True), 3.0, 4.0, 0.12, 0.03),            # tracker velocity
    (dict(x0=0.98, y0=0.98), 10.0, 6.0, 0.10, 0.04),                 # diver at the corner
    (dict(drift_x=0.08, drift_y=0.03), 5.0, 7.0, 0.05, 0.03),        # diver swims across
    (dict(yaw_gain=1.2, heave_gain=0.6, latency=0.3, fps=10.0), 7.0, 4.0, 0.30, 0.03),
]


@pytest.mark.parametrize("case", CLOSED_LOOP_CASES, ids=lambda c: str(c[0]) or "nominal")
def test_closed_loop_converges_with_default_gains(case):
    scenario, ts_yaw, ts_heave, over_max, final = case
    t, ex, ey = closed_loop(default_config(), **scenario)
    sy, oy = settling(t, ex)
    sh, oh = settling(t, ey)
    assert sy <= ts_yaw and sh <= ts_heave, (sy, sh)
    assert oy <= over_max and oh <= over_max, (oy, oh)
    tail = t > t[-1] - 5.0
    assert np.max(np.abs(ex[tail])) <= final and np.max(np.abs(ey[tail])) <= final


def test_closed_loop_fails_with_wrong_sign():
    # The check can fail: with yaw_sign flipped the diver leaves the image.
    t, ex, _ = closed_loop(default_config(yaw_sign=-1), T=6.0)
    assert np.max(np.abs(ex)) > 1.0


# ======================================================================================
# The servo on the shared stamp clock (ServoLoop): issue 15.1/15.2, issue 17.2/17.6
# ======================================================================================


def run_loop(loop, stamps_arrivals, tick=20.0, x=0.7 * W, **kw):
    """Feed (stamp, arrival) estimates in arrival order with timer ticks at ``tick`` Hz in
    between (local clock = arrival time base); returns [(kind, stamp, command)]."""
    out = []
    t = stamps_arrivals[0][1]
    for stamp, arrival in stamps_arrivals:
        while t < arrival:
            c = loop.on_tick(t)
            if c is not None:
                out.append(("tick", None, c))
            t += 1.0 / tick
        out.append(("est", stamp, loop.on_estimate(est(stamp, x=x, **kw), arrival)))
    return out


def jittered(n=150, fps=10.0, t0=1000.0, clock0=5.0, seed=1):
    """In-order stamps at ``fps`` whose delay varies 10-180 ms (late but in order)."""
    rng = np.random.default_rng(seed)
    out, last = [], -math.inf
    for k in range(n):
        stamp = t0 + k / fps
        arrival = max(clock0 + k / fps + rng.uniform(0.01, 0.18), last + 1e-3)
        out.append((stamp, arrival))
        last = arrival
    return out


def test_late_but_in_order_estimates_never_zero_the_command():
    """Issue 15.1: stamps arriving a little late must not look like time going backwards
    (the servo once stepped at "last stamp + time since arrival" and reset on every late
    estimate): no clock reset, every command after acquisition is active and non-zero."""
    loop = ServoLoop(default_config(enabled_at_start=True))
    run = run_loop(loop, jittered())
    cmds = [c for _, _, c in run if c is not None]
    assert loop.ctl.clock_resets == 0
    assert all(c.mode == "active" for c in cmds), {c.mode for c in cmds}
    assert sum(c.yaw == 0.0 for c in cmds[5:]) == 0
    assert loop.counts()["commands_zeroed_while_tracking"] == 0


def test_coasting_counts_as_lost_and_a_stale_measurement_is_stale():
    """Issue 15.2: the rule lives in the core: a "coasting" state is lost; a "tracking"
    estimate whose last measurement is older than stale_timeout is stale; a coasting
    estimate within it holds the command (no PID step on a predicted position)."""
    s = servo(yaw=dict(rate_limit=0.0))
    for k in range(10):
        c = s.update(0.1 * k, est(0.1 * k, x=0.7 * W))
    held = c.yaw
    assert c.mode == "active" and held != 0.0
    c = s.update(1.0, est(1.0, x=0.2 * W, coasting=True, time_since_update=0.1))
    assert c.mode == "active" and c.yaw == held           # held, not stepped
    c = s.update(1.5, est(1.5, x=0.2 * W, coasting=True, time_since_update=1.41))
    assert c.mode == "ramping_down" and abs(c.yaw) < abs(held)
    run, _ = feed(s, 1.6, 4.0, coasting=True, time_since_update=1.41)
    assert run[-1][1].mode == "stale" and run[-1][1].yaw == 0.0
    s = servo(yaw=dict(rate_limit=0.0))
    feed(s, 0.0, 1.0, x=0.7 * W)
    run, _ = feed(s, 1.0, 3.5, x=0.7 * W, state="coasting")
    assert run[-1][1].mode == "lost" and run[-1][1].yaw == 0.0


@pytest.mark.parametrize("stale_timeout", [0.5, 3.0, 8.0])
def test_a_frozen_stamp_goes_stale_whatever_the_stale_timeout(stale_timeout):
    """An upstream that keeps re-sending one estimate (the same stamp, 10 Hz) is stale once
    stale_timeout has passed since that stamp, however long the timeout: the repeats carry
    no new time, so they must not pull the clock back towards the frozen stamp (once they
    did, after the clock's 2 s window, and with a timeout of 2 s or more the servo kept
    thrusting on a frozen track for ever)."""
    loop = ServoLoop(default_config(enabled_at_start=True, stale_timeout=stale_timeout,
                                    yaw=dict(rate_limit=0.0)))
    seq = [(1000.0 + 0.1 * k, 5.0 + 0.1 * k + 0.02) for k in range(20)]
    seq += [(1000.0 + 0.1 * 19, 5.0 + 0.1 * k + 0.02) for k in range(20, 200)]  # frozen
    run = run_loop(loop, seq, x=0.7 * W)
    by_arrival = [(a, c) for (_, a), (_, _, c) in zip(seq, [r for r in run if r[0] == "est"])]
    late = [c for a, c in by_arrival if a > 5.0 + 1.9 + stale_timeout + 1.0 + 0.3]  # ramp 1 s
    assert late and all(c is not None and c.yaw == 0.0 for c in late), \
        sorted({(c.mode, c.yaw) for c in late if c is not None})
    early = [c for a, c in by_arrival if 5.0 + 1.9 < a < 5.0 + 1.9 + stale_timeout - 0.2]
    assert early and all(c.yaw != 0.0 for c in early)    # fresh until then: still steering


@pytest.mark.parametrize("proxy", [0.0, -0.2, -INF, INF, math.nan])
def test_non_physical_range_proxy_commands_no_surge(proxy):
    """Issue 17.6: range_proxy <= 0 (or non-finite) is never a reason to thrust forward."""
    s = servo(surge=dict(rate_limit=0.0))
    run, _ = feed(s, 0.0, 3.0, range_proxy=proxy)
    assert all(c.surge == 0.0 for _, c in run)


@pytest.mark.parametrize("offset", [1e8, -1e8, -30.0, 11.0])
def test_a_lone_outlier_stamp_is_dropped_by_the_servo(offset):
    """Issue 17.2: one track message stamped far off neither resets nor stops the servo."""
    loop = ServoLoop(default_config(enabled_at_start=True, yaw=dict(rate_limit=0.0)))
    seq = [(1000.0 + 0.1 * k, 5.0 + 0.1 * k + 0.02) for k in range(40)]
    run = run_loop(loop, seq[:20])
    assert loop.on_estimate(est(1001.95 + offset, x=0.7 * W), 7.0) is None
    run += run_loop(loop, seq[20:])
    assert loop.ctl.clock_resets == 0 and loop.counts()["stamp_outliers"] == 1
    assert all(c.mode == "active" for _, _, c in run if c is not None)


def test_a_sustained_jump_resets_the_servo_once():
    loop = ServoLoop(default_config(enabled_at_start=True))
    first = [(1000.0 + 0.1 * k, 5.0 + 0.1 * k) for k in range(20)]
    loop_back = [(10.0 + 0.1 * k, 7.0 + 0.1 * k) for k in range(20)]
    run_loop(loop, first)
    out = run_loop(loop, loop_back)
    est_out = [c for kind, _, c in out if kind == "est"]
    assert est_out[:JUMP_CONFIRM - 1] == [None] * (JUMP_CONFIRM - 1)
    assert all(c is not None and c.mode == "active" for c in est_out[JUMP_CONFIRM:])
    assert loop.counts()["stamp_jumps"] == 1 and loop.ctl.clock_resets == 0


def test_a_clock_that_goes_back_zeroes_at_once():
    """The node's clock stepping back (an NTP step, a bag looped with --clock) voids the
    mapping from it into the stamp timeline: the next tick answers zeros and the servo
    starts afresh. (Before, a tick on a clock behind the last arrival returned None until
    the clock caught up, so nothing was sent and the last command stood.)"""
    loop = ServoLoop(default_config(enabled_at_start=True, yaw=dict(rate_limit=0.0)))
    run = run_loop(loop, [(1000.0 + 0.1 * k, 5.0 + 0.1 * k) for k in range(20)])
    assert run[-1][2].yaw != 0.0 and run[-1][2].mode == "active"
    c = loop.on_tick(5.0 + 1.9 - 60.0)
    assert c is not None and c.yaw == 0.0 and c.mode == "stale"
    assert loop.counts()["clock_jumps_back"] == 1
    assert loop.estimate is None
    later = [loop.on_tick(5.0 + 1.9 - 60.0 + 0.05 * k) for k in range(1, 40)]
    assert all(c is not None and c.yaw == 0.0 for c in later)
    # a new track after the jump is used as a new start
    c = loop.on_estimate(est(2000.0, x=0.7 * W), 5.0 + 1.9 - 58.0)
    assert c is not None and c.mode == "active" and c.yaw != 0.0
    assert loop.counts()["clock_jumps_back"] == 1


@pytest.mark.parametrize("repeat", [True, False])
def test_a_clock_that_stands_still_is_backed_by_the_steady_clock(repeat):
    """use_sim_time with no (or a paused) /clock: the node's clock stands still, its
    timer never fires and nothing ages. The steady backstop (ticks every 0.25 s) zeroes
    the command at its first tick more than stale_timeout + ramp_down_time after the last
    new track arrived, whether the upstream stops or keeps re-sending one track, and a
    re-sent track after that stays unused; a newer track brings the servo back."""
    cfg = default_config(enabled_at_start=True, yaw=dict(rate_limit=0.0))
    loop = ServoLoop(cfg)
    clock = 0.0          # sim time before any /clock: always 0
    events = [(100.0 + 0.1 * k, "est", 1000.0 + 0.1 * k) for k in range(20)]
    last_new = events[-1][0]
    if repeat:           # the upstream re-sends the last track at 10 Hz for 6 s
        events += [(last_new + 0.1 * k, "est", 1000.0 + 1.9) for k in range(1, 60)]
    events += [(100.07 + 0.25 * j, "tick", None) for j in range(32)]
    out = []
    for steady, kind, stamp in sorted(events, key=lambda e: e[0]):
        if kind == "est":
            c = loop.on_estimate(est(stamp, x=0.7 * W), clock, steady)
        else:
            c = loop.on_steady_tick(steady, clock)
        out.append((steady, kind, c))
    active = [c for s, k, c in out if k == "est" and s <= last_new]
    assert active[-1].yaw != 0.0 and active[-1].mode == "active"
    deadline = last_new + cfg.stale_timeout + cfg.ramp_down_time
    ticks = [(s, c) for s, k, c in out if k == "tick" and s > last_new]
    assert all(c is None for s, c in ticks if s <= deadline)      # the backstop waits
    first = next(s for s, c in ticks if c is not None)
    assert deadline < first <= deadline + 0.25                   # then one tick at most
    late = [c for s, _, c in out if s >= first]
    assert late and all(c is not None and c.yaw == 0.0 and c.surge == 0.0 for c in late), \
        sorted({(c.mode, c.yaw) for c in late if c is not None})
    assert loop.counts()["clock_stalls"] == 1
    c = loop.on_estimate(est(1000.0 + 2.0, x=0.7 * W), clock, 110.0)
    assert c.mode == "active" and c.yaw != 0.0


def test_the_steady_backstop_is_silent_while_the_clock_runs():
    """A clock that runs, however slowly or coarsely (a bag replayed at a tenth of real
    time with /clock published once a second): the steady backstop never answers, also
    after the tracks stop, and the clock's own timer zeroes the command as usual."""
    cfg = default_config(enabled_at_start=True, yaw=dict(rate_limit=0.0))
    loop = ServoLoop(cfg)
    out = []
    for k in range(400):              # 100 s of steady time, steady ticks every 0.25 s
        steady = 0.25 * k
        clock = 0.1 * math.floor(steady)          # /clock: 0.1 s of sim time per second
        if k % 4 == 0 and k < 200:                # a new track each second, then none
            loop.on_estimate(est(1000.0 + clock, x=0.7 * W), clock + 0.001, steady)
        out.append(loop.on_steady_tick(steady, clock + 0.001))
        if k % 4 == 2:          # the node's timer, reading the same (stepwise) sim clock
            tick = loop.on_tick(clock + 0.001)
    assert all(c is None for c in out) and loop.counts()["clock_stalls"] == 0
    assert tick is not None and tick.yaw == 0.0 and tick.mode in ("stale", "lost")


def test_zeroing_every_gain_zeroes_the_axis():
    """An operator who sets kp, ki and kd to 0 (``ros2 param set``) gets 0 on that axis: a
    change to ki == 0 clears the integral term, which nothing would unwind otherwise
    (it once stayed at its last value, -0.28 here, for as long as the track lasted)."""
    pid = PID(kp=0.5, ki=0.5, kd=0.1, antiwindup="none")
    for _ in range(20):
        pid.update(0.4, 0.0, 0.1)
    assert pid.integral > 0.1
    pid.set_gains(kp=0.0, ki=0.0, kd=0.0)
    assert pid.integral == 0.0
    assert [pid.update(0.4, 0.0, 0.1) for _ in range(5)][-1] == 0.0
    # the same through the servo: every yaw gain to 0 while tracking
    loop = ServoLoop(default_config(enabled_at_start=True, yaw=dict(rate_limit=0.0)))
    run_loop(loop, [(1000.0 + 0.1 * k, 5.0 + 0.1 * k) for k in range(30)], x=0.9 * W)
    assert loop.ctl.axis_pid("yaw").integral != 0.0
    cfg = loop.ctl.config
    loop.set_config(dataclasses.replace(cfg, yaw=dataclasses.replace(cfg.yaw, kp=0.0, ki=0.0,
                                                                     kd=0.0)))
    c = loop.on_estimate(est(1000.0 + 3.0, x=0.9 * W), 5.0 + 3.0)
    assert c.mode == "active" and c.yaw == 0.0
