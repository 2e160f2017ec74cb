"""Visual servo core: PID with control_toolbox semantics, slew limit, watchdog. No rclpy.

The servo node turns the tracker's image position of the diver into thrust commands. This
module holds everything between the two that is not message plumbing:

``PID``
    One axis. Semantics follow ros-controls/control_toolbox (``src/pid.cpp``, Jazzy):

    * ``u_unsat = p + i + d`` with ``p = kp * e`` (``e = setpoint - measurement``),
      ``i`` the stored integral term and ``d = -kd * d(measurement)/dt``: the derivative
      acts on the MEASUREMENT, so a setpoint step does not kick. The rate is the measured
      one if the caller passes it (the tracker's velocity), else a finite difference
      through a first-order low-pass with time constant ``d_filter_tau``.
    * ``u_sat = clip(u_unsat, u_min, u_max)`` clipped to [-1, 1]; then the slew limit
      ``rate_limit`` (units/s, 0 = off) and saturation to [-1, 1] again give the command
      ``u``. The command is never NaN.
    * The integral term is the integral of ``ki * e`` (control_toolbox's ``i_term_``) and
      is clamped to ``[i_min, i_max]`` (output units). It is updated after the command is
      formed (forward Euler, one step behind, as in control_toolbox).
    * Anti-windup acts on the clamp (``u_sat``), not on the slew limit, which is a comfort
      filter: feeding it back would unwind the integrator on every acquisition and leave a
      slow tail. ``back_calculation``:
      ``i += ki*e*dt + min(kt*dt, 1) * (u_sat - u_unsat)`` with the tracking gain ``kt``
      (1/s, the inverse of control_toolbox's ``tracking_time_constant``; ``kt = 0`` picks
      control_toolbox's default ``sqrt(ki/kd)`` or ``ki/kp``); ``min(., 1)`` keeps a long
      ``dt`` from over-correcting. ``conditional`` (the default here): integrate unless
      the output is clamped AND the integration would push it further into the clamp
      (``ki*e*(u_unsat - u_sat) > 0``; for a clamp symmetric about 0 this is
      control_toolbox's ``e*u_unsat > 0``). ``none``: always integrate (the integral clamp
      still applies). Back-calculation drives the integral term to the opposite sign when
      P alone exceeds the clamp (it holds ``u_unsat`` at the limit), which on this plant
      left a long tail after large acquisitions; hence conditional by default.
    * Deadband: for ``|e| <= deadband`` the error counts as zero for P and the integrator
      is frozen (control_toolbox freezes only the integrator; zeroing P as well keeps the
      thrusters quiet on pixel jitter). D still acts.
    * ``dt == 0`` returns the last command and changes nothing; ``dt < 0`` (or a
      non-finite ``dt``) raises ValueError.
    * A non-finite setpoint or measurement (or a sample whose terms overflow) changes no
      state, returns the last command and increments ``bad_samples``. (control_toolbox
      returns NaN there; here the output must stay finite.) A non-finite measured rate
      just falls back to the finite difference.
    * Bumpless gain change (``set_gains``): because the integrator stores the integral of
      ``ki*e`` (not of ``e``), a ``ki`` change does not move the output. A ``kp``/``kd``
      change is made bumpless by transferring the change of ``p + d`` (at the last sample)
      into the integral term, when ``ki > 0`` and within ``[i_min, i_max]``; with
      ``ki == 0`` there is no state to absorb it and only the slew limit bounds the step.
      Setting ``ki = 0`` freezes the integral term where it is; ``reset()`` clears it.

``ServoController``
    Three PIDs (yaw from the horizontal image error, heave from the vertical one, surge
    from a range proxy), a watchdog and the axis/sign mapping to a wrench. See its
    docstring for the conventions.

``ServoLoop``
    What the servo node runs: a ``ServoController`` fed on the shared stamp clock
    (``stamps.StampTimeline``), with the outlier-stamp rule and its counters.

``SERVO_PARAMS`` / ``ServoConfig``
    The servo node's parameter table and the frozen config built from it with
    ``params.build_config(ServoConfig, SERVO_PARAMS, values)``.

The default gains were tuned, and are checked by the closed-loop test in
``test/test_control.py``, against a plant of the size of
the Aqua amphibious robot seen through a 768x576 camera (focal length about 600 px, so
about 65 deg horizontal field of view) at 10-30 Hz: full yaw command gives about 0.6 rad/s
with a 0.4 s first-order lag, full heave about 0.3 m/s with a 0.6 s lag, the diver at about
2.5 m, 0.1 s of camera-to-estimate latency. They are a starting point for a real vehicle,
not a substitute for tuning on it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from .params import ParamSpec, build_config
from .types import TRACK_STATES, Estimate

__all__ = [
    "ANTIWINDUP_STRATEGIES", "AXES", "Command", "Estimate", "MODES", "PID", "PIDGains",
    "SERVO_PARAMS", "ServoConfig", "ServoController", "ServoLoop", "TRACK_STATES",
    "default_config",
]

ANTIWINDUP_STRATEGIES = ("back_calculation", "conditional", "none")
AXES = ("surge", "heave", "yaw")
MODES = ("disabled", "active", "stale", "lost", "ramping_down")
VERTICAL_AXES = ("heave", "pitch", "both")

# Plausibility bounds on what the servo feeds its PIDs. A normalised image coordinate
# beyond +-MAX_IMAGE_COORD (the target more than 5 image widths off centre), a rate beyond
# MAX_RATE (normalised units/s) or a range ratio outside [0, MAX_RANGE_RATIO] is garbage from
# upstream and is treated like NaN.
MAX_IMAGE_COORD = 10.0
# Estimates closer together than this (s) are not stepped separately: a finite-difference
# derivative over microseconds is noise.
MIN_DT = 1.0e-3
MAX_RATE = 1.0e3
MAX_RANGE_RATIO = 100.0
# A track stamp more than this (s) after the last one is an outlier unless it starts a
# sustained new timeline (stamps.StampGuard).
MAX_STAMP_STEP = 10.0


def _finite(*values: float) -> bool:
    try:
        return all(math.isfinite(v) for v in values)
    except TypeError:
        return False


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


# --------------------------------------------------------------------------------------
# PID
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PIDGains:
    """Gains and limits of one PID axis (see the module docstring for the semantics).

    ``i_min``/``i_max`` clamp the integral term and ``u_min``/``u_max`` the output, both in
    output units; either may be infinite (no clamp). The final saturation to [-1, 1] always
    applies. ``rate_limit`` is in output units per second, 0 = no slew limit.
    """

    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    i_min: float = -math.inf
    i_max: float = math.inf
    u_min: float = -1.0
    u_max: float = 1.0
    antiwindup: str = "back_calculation"
    kt: float = 0.0
    deadband: float = 0.0
    d_filter_tau: float = 0.0
    rate_limit: float = 0.0

    def validate(self) -> None:
        """Raise ValueError naming the first rule this set of gains breaks."""
        for name in ("kp", "ki", "kd", "kt", "deadband", "d_filter_tau", "rate_limit"):
            v = getattr(self, name)
            if not _finite(v) or v < 0.0:
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")
        for name in ("i_min", "i_max", "u_min", "u_max"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or math.isnan(v):
                raise ValueError(f"{name} must be a number, got {v!r}")
        if not self.i_min < self.i_max:
            raise ValueError(f"i_min ({self.i_min:g}) must be < i_max ({self.i_max:g})")
        if not self.u_min < self.u_max:
            raise ValueError(f"u_min ({self.u_min:g}) must be < u_max ({self.u_max:g})")
        if not self.i_min <= 0.0 <= self.i_max:
            raise ValueError(f"[i_min, i_max] = [{self.i_min:g}, {self.i_max:g}] must contain 0"
                             " (reset() sets the integral term to 0)")
        if not self.u_min <= 0.0 <= self.u_max:
            raise ValueError(f"[u_min, u_max] = [{self.u_min:g}, {self.u_max:g}] must contain 0"
                             " (the watchdog commands 0)")
        if self.antiwindup not in ANTIWINDUP_STRATEGIES:
            raise ValueError(f"antiwindup {self.antiwindup!r} is not one of "
                             + ", ".join(ANTIWINDUP_STRATEGIES))

    def tracking_gain(self) -> float:
        """Back-calculation gain in 1/s; ``kt = 0`` gives control_toolbox's default.

        control_toolbox's default tracking time constant is ``sqrt(kd/ki)`` if ``kd != 0``
        else ``kp/ki``; the gain is its inverse. Without ki (no integral action) or
        without a usable default, inf: unwind fully in one step (capped by min(kt*dt, 1)).
        """
        if self.kt > 0.0:
            return self.kt
        if self.ki > 0.0 and self.kd > 0.0:
            return math.sqrt(self.ki / self.kd)
        if self.ki > 0.0 and self.kp > 0.0:
            return self.ki / self.kp
        return math.inf


class PID:
    """One PID axis with control_toolbox semantics; see the module docstring.

    ``PID(kp=.., ki=.., ...)`` or ``PID(gains=PIDGains(...))``. Call
    ``update(setpoint, measurement, dt, measurement_rate=None)`` once per sample.
    """

    def __init__(self, gains: PIDGains | None = None, **kwargs: Any) -> None:
        if gains is not None and kwargs:
            raise TypeError("pass either gains or keyword gains, not both")
        gains = gains if gains is not None else PIDGains(**kwargs)
        gains.validate()
        self._g = gains
        self.bad_samples = 0
        self.reset()

    # -- state ------------------------------------------------------------------------

    def reset(self, command: float = 0.0) -> None:
        """Clear integral, derivative filter and history; the last command becomes
        ``command`` (the slew limit starts from there; use it for bumpless hand-over)."""
        self._i = 0.0
        self._d_filt = 0.0
        self._prev_meas: float | None = None
        self._cmd = _clip(float(command), -1.0, 1.0) if _finite(command) else 0.0
        self._u_unsat = self._cmd
        self._last_e = 0.0        # error after the deadband
        self._last_rate = 0.0     # measurement rate used for D
        self._last_p = 0.0
        self._last_d = 0.0
        self._has_sample = False

    @property
    def gains(self) -> PIDGains:
        return self._g

    @property
    def command(self) -> float:
        """The last command returned (0 after reset)."""
        return self._cmd

    @property
    def integral(self) -> float:
        """The integral term (integral of ki*e, clamped), in output units."""
        return self._i

    @property
    def terms(self) -> dict[str, float]:
        """Last p, i (as used in the command), d, unsaturated and final command."""
        return {"p": self._last_p, "i": self._u_unsat - self._last_p - self._last_d,
                "d": self._last_d, "u_unsat": self._u_unsat, "u": self._cmd}

    def set_gains(self, gains: PIDGains | None = None, *, bumpless: bool = True,
                  **changes: Any) -> None:
        """Swap in new gains without a bump (see module docstring). Raises ValueError on
        invalid gains and then keeps the old ones."""
        if gains is not None and changes:
            raise TypeError("pass either gains or keyword changes, not both")
        new = gains if gains is not None else dataclasses.replace(self._g, **changes)
        new.validate()
        old_pd = self._last_p + self._last_d
        new_p = new.kp * self._last_e
        new_d = -new.kd * self._last_rate
        i = self._i
        if bumpless and self._has_sample and new.ki > 0.0:
            i += old_pd - (new_p + new_d)
        self._i = _clip(i, new.i_min, new.i_max)
        self._g = new

    # -- step -------------------------------------------------------------------------

    def update(self, setpoint: float, measurement: float, dt: float,
               measurement_rate: float | None = None) -> float:
        """One PID step; returns the command in [-1, 1]."""
        if not _finite(dt):
            raise ValueError(f"PID dt must be finite, got {dt!r}")
        if dt < 0.0:
            raise ValueError(f"PID called with negative dt ({dt!r} s)")
        if dt == 0.0:
            return self._cmd
        if not _finite(setpoint, measurement):
            self.bad_samples += 1
            return self._cmd
        g = self._g
        error = setpoint - measurement
        in_deadband = abs(error) <= g.deadband
        e = 0.0 if in_deadband else error

        # Derivative on measurement.
        if measurement_rate is not None and _finite(measurement_rate):
            rate = float(measurement_rate)
            d_filt = rate
        elif self._prev_meas is not None:
            raw = (measurement - self._prev_meas) / dt
            alpha = dt / (g.d_filter_tau + dt)
            d_filt = self._d_filt + alpha * (raw - self._d_filt)
            rate = d_filt
        else:
            rate = 0.0
            d_filt = 0.0

        p = g.kp * e
        d = -g.kd * rate
        u_unsat = p + self._i + d
        if not _finite(u_unsat, d_filt, rate):
            self.bad_samples += 1
            return self._cmd

        # Clamp; the anti-windup sees this saturation (the actuator limit) but not the
        # slew limit after it, which is a comfort filter and would otherwise wind the
        # integrator the other way on every acquisition and leave a slow tail.
        u_sat = _clip(_clip(u_unsat, g.u_min, g.u_max), -1.0, 1.0)
        u = u_sat
        if g.rate_limit > 0.0:
            step = g.rate_limit * dt
            u = _clip(u, self._cmd - step, self._cmd + step)
        u = _clip(u, -1.0, 1.0)

        i = self._i
        if not in_deadband:
            if g.antiwindup == "back_calculation":
                if g.ki != 0.0:
                    i += dt * g.ki * e + min(g.tracking_gain() * dt, 1.0) * (u_sat - u_unsat)
            elif g.antiwindup == "conditional":
                if not (u_sat != u_unsat and g.ki * e * (u_unsat - u_sat) > 0.0):
                    i += dt * g.ki * e
            else:
                i += dt * g.ki * e
        i = _clip(i, g.i_min, g.i_max)
        if not math.isfinite(i):  # cannot happen with finite terms; belt and braces
            i = self._i

        self._i = i
        self._d_filt = d_filt
        self._prev_meas = measurement
        self._last_e = e
        self._last_rate = rate
        self._last_p = p
        self._last_d = d
        self._u_unsat = u_unsat
        self._cmd = u
        self._has_sample = True
        return u


# --------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------

_AXIS_DEFAULTS: dict[str, dict[str, Any]] = {
    # yaw: horizontal image error (normalised by w/2) -> yaw torque.
    "yaw": dict(kp=1.2, ki=0.1, kd=0.5, i_min=-0.4, i_max=0.4, u_min=-1.0, u_max=1.0,
                antiwindup="conditional", kt=1.0, deadband=0.01, d_filter_tau=0.1,
                rate_limit=2.0),
    # heave: vertical image error (normalised by h/2) -> heave force and/or pitch torque.
    # Tuned for heave, whose image response is much slower than yaw's; for pitch start
    # from the yaw gains.
    "heave": dict(kp=3.0, ki=0.2, kd=1.5, i_min=-0.5, i_max=0.5, u_min=-1.0, u_max=1.0,
                  antiwindup="conditional", kt=1.0, deadband=0.01, d_filter_tau=0.1,
                  rate_limit=2.0),
    # surge: 1 - range_proxy/surge_setpoint -> surge force. Gentle near a diver.
    "surge": dict(kp=0.6, ki=0.05, kd=0.0, i_min=-0.2, i_max=0.2, u_min=-0.3, u_max=0.5,
                  antiwindup="conditional", kt=1.0, deadband=0.05, d_filter_tau=0.3,
                  rate_limit=0.5),
}

_AXIS_WHAT = {
    "yaw": "yaw (horizontal image error)",
    "heave": "heave (vertical image error)",
    "surge": "surge (range proxy error)",
}


def _axis_specs(axis: str) -> list[ParamSpec]:
    d = _AXIS_DEFAULTS[axis]
    w = _AXIS_WHAT[axis]
    return [
        ParamSpec(f"{axis}_kp", d["kp"], f"{w}: proportional gain", "1 (command per error)",
                  0.0, 20.0),
        ParamSpec(f"{axis}_ki", d["ki"], f"{w}: integral gain", "1/s", 0.0, 20.0),
        ParamSpec(f"{axis}_kd", d["kd"], f"{w}: derivative gain, on the measurement", "s",
                  0.0, 10.0),
        ParamSpec(f"{axis}_i_min", d["i_min"], f"{w}: lower clamp of the integral term",
                  "command", -1.0, 1.0),
        ParamSpec(f"{axis}_i_max", d["i_max"], f"{w}: upper clamp of the integral term",
                  "command", -1.0, 1.0),
        ParamSpec(f"{axis}_u_min", d["u_min"], f"{w}: lower output clamp", "command",
                  -1.0, 1.0),
        ParamSpec(f"{axis}_u_max", d["u_max"], f"{w}: upper output clamp", "command",
                  -1.0, 1.0),
        ParamSpec(f"{axis}_antiwindup", d["antiwindup"], f"{w}: anti-windup strategy",
                  choices=ANTIWINDUP_STRATEGIES),
        ParamSpec(f"{axis}_kt", d["kt"],
                  f"{w}: back-calculation tracking gain (0 = control_toolbox default)",
                  "1/s", 0.0, 100.0),
        ParamSpec(f"{axis}_deadband", d["deadband"],
                  f"{w}: error deadband (P zero, integrator frozen inside)", "error units",
                  0.0, 1.0),
        ParamSpec(f"{axis}_d_filter_tau", d["d_filter_tau"],
                  f"{w}: time constant of the derivative low-pass (0 = none)", "s",
                  0.0, 10.0),
        ParamSpec(f"{axis}_rate_limit", d["rate_limit"],
                  f"{w}: output slew limit (0 = none)", "command/s", 0.0, 100.0),
    ]


SERVO_PARAMS: tuple[ParamSpec, ...] = tuple(
    _axis_specs("yaw") + _axis_specs("heave") + _axis_specs("surge") + [
        ParamSpec("setpoint_x", 0.5, "where the diver should sit horizontally in the image",
                  "fraction of image width", 0.0, 1.0),
        ParamSpec("setpoint_y", 0.5, "where the diver should sit vertically in the image",
                  "fraction of image height", 0.0, 1.0),
        ParamSpec("surge_setpoint", 0.3,
                  "desired range proxy (e.g. diver height / image height); the proxy must "
                  "grow as the diver gets closer", "range_proxy units", 1e-3, 1e3),
        ParamSpec("stale_timeout", 0.5,
                  "a track whose last measurement is older than this (now - stamp + "
                  "time_since_update) is stale: ramp to zero", "s", 0.01, 10.0),
        ParamSpec("ramp_down_time", 1.0,
                  "time to ramp the commands linearly to zero when stale or lost", "s",
                  0.0, 10.0),
        ParamSpec("rate", 20.0, "servo update rate the node calls update() at", "Hz",
                  1.0, 200.0, read_only=True),
        ParamSpec("enabled_at_start", False, "start with the servo enabled",
                  read_only=True),
        ParamSpec("vertical_axis", "heave",
                  "which wrench axis the vertical image error drives",
                  choices=VERTICAL_AXES, read_only=True),
        ParamSpec("surge_sign", 1, "sign from surge PID output to force.x", "", -1, 1,
                  read_only=True),
        ParamSpec("heave_sign", 1, "sign from vertical PID output to force.z", "", -1, 1,
                  read_only=True),
        ParamSpec("pitch_sign", -1, "sign from vertical PID output to torque.y", "", -1, 1,
                  read_only=True),
        ParamSpec("yaw_sign", 1, "sign from yaw PID output to torque.z", "", -1, 1,
                  read_only=True),
    ])


@dataclass(frozen=True)
class ServoConfig:
    """Immutable servo configuration; field names are exactly ``SERVO_PARAMS``' names.

    Build with ``params.build_config(ServoConfig, SERVO_PARAMS, values)`` or
    ``default_config()``.
    """

    yaw_kp: float
    yaw_ki: float
    yaw_kd: float
    yaw_i_min: float
    yaw_i_max: float
    yaw_u_min: float
    yaw_u_max: float
    yaw_antiwindup: str
    yaw_kt: float
    yaw_deadband: float
    yaw_d_filter_tau: float
    yaw_rate_limit: float
    heave_kp: float
    heave_ki: float
    heave_kd: float
    heave_i_min: float
    heave_i_max: float
    heave_u_min: float
    heave_u_max: float
    heave_antiwindup: str
    heave_kt: float
    heave_deadband: float
    heave_d_filter_tau: float
    heave_rate_limit: float
    surge_kp: float
    surge_ki: float
    surge_kd: float
    surge_i_min: float
    surge_i_max: float
    surge_u_min: float
    surge_u_max: float
    surge_antiwindup: str
    surge_kt: float
    surge_deadband: float
    surge_d_filter_tau: float
    surge_rate_limit: float
    setpoint_x: float
    setpoint_y: float
    surge_setpoint: float
    stale_timeout: float
    ramp_down_time: float
    rate: float
    enabled_at_start: bool
    vertical_axis: str
    surge_sign: int
    heave_sign: int
    pitch_sign: int
    yaw_sign: int

    def axis_gains(self, axis: str) -> PIDGains:
        if axis not in AXES:
            raise ValueError(f"unknown axis {axis!r}")
        return PIDGains(**{f.name: getattr(self, f"{axis}_{f.name}")
                           for f in dataclasses.fields(PIDGains)})

    def check(self) -> None:
        """Cross-field rules; raises ValueError with the reason."""
        for axis in AXES:
            try:
                self.axis_gains(axis).validate()
            except ValueError as exc:
                raise ValueError(f"{axis}: {exc}") from None
        for name in ("surge_sign", "heave_sign", "pitch_sign", "yaw_sign"):
            if getattr(self, name) not in (-1, 1):
                raise ValueError(f"{name} must be -1 or +1, got {getattr(self, name)!r}")
        if self.vertical_axis not in VERTICAL_AXES:
            raise ValueError(f"vertical_axis {self.vertical_axis!r} is not one of "
                             + ", ".join(VERTICAL_AXES))
        if not (_finite(self.setpoint_x, self.setpoint_y)
                and 0.0 <= self.setpoint_x <= 1.0 and 0.0 <= self.setpoint_y <= 1.0):
            raise ValueError("setpoint_x and setpoint_y must lie in [0, 1]")
        if not (_finite(self.surge_setpoint) and self.surge_setpoint > 0.0):
            raise ValueError(f"surge_setpoint must be > 0, got {self.surge_setpoint!r}")
        if not (_finite(self.rate) and self.rate > 0.0):
            raise ValueError(f"rate must be > 0, got {self.rate!r}")
        if not (_finite(self.stale_timeout) and self.stale_timeout * self.rate >= 1.0):
            raise ValueError(f"stale_timeout ({self.stale_timeout!r} s) must span at least one"
                             f" servo period (1/rate = {1.0 / self.rate:g} s)")
        if not (_finite(self.ramp_down_time) and self.ramp_down_time >= 0.0):
            raise ValueError(f"ramp_down_time must be >= 0, got {self.ramp_down_time!r}")


def default_config(**overrides: Any) -> ServoConfig:
    """The table's defaults, with ``overrides`` applied and validated."""
    return build_config(ServoConfig, SERVO_PARAMS, overrides)


# --------------------------------------------------------------------------------------
# Servo
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Command:
    """Servo output in wrench axes, each in [-1, 1] (normalised thrust), plus the mode.

    Wrench mapping (body frame FLU, REP 103): ``force.x = surge``, ``force.z = heave``,
    ``torque.y = pitch``, ``torque.z = yaw``; force.y, torque.x are always 0. The sign
    parameters are already applied.
    """

    surge: float
    heave: float
    pitch: float
    yaw: float
    mode: str

    @classmethod
    def zero(cls, mode: str) -> Command:
        return cls(0.0, 0.0, 0.0, 0.0, mode)

    def to_wrench_tuple(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """((force.x, force.y, force.z), (torque.x, torque.y, torque.z))."""
        return (self.surge, 0.0, self.heave), (0.0, self.pitch, self.yaw)


class _Axis:
    """One servo axis: PID plus its watchdog ramp."""

    def __init__(self, gains: PIDGains) -> None:
        self.pid = PID(gains)
        self.reset()

    def reset(self) -> None:
        self.pid.reset()
        self.output = 0.0           # raw axis output (before sign mapping)
        self.last_good: float | None = None   # stamp of the last finite measurement
        self.last_step: float | None = None   # stamp of the last PID step
        self.ramping = False
        self.ramp_from = 0.0
        self.ramp_t0 = 0.0
        self.live = False

    def step(self, stamp: float, sp: float, meas: float, rate: float,
             first_dt: float, max_dt: float) -> None:
        """Feed one new sample (called once per new estimate while the track is good)."""
        if not _finite(sp, meas):
            self.pid.update(sp, meas, first_dt)  # counts the bad sample, holds
            return
        if self.ramping:
            # Hand over from the ramp to the PID without a step: the slew limit starts
            # from where the ramp got to; the integrator starts from zero.
            self.pid.reset(command=self.output)
            self.ramping = False
            self.last_step = None
        dt = first_dt if self.last_step is None else _clip(stamp - self.last_step, 0.0, max_dt)
        if dt >= MIN_DT:  # closer estimates wait and are merged into the next step
            self.pid.update(sp, meas, dt, rate if _finite(rate) else None)
            self.last_step = stamp
        self.last_good = stamp

    def hold_or_ramp(self, now: float, live: bool, onset: float, ramp_time: float) -> None:
        self.live = live
        if live:
            self.output = self.pid.command
            return
        if not self.ramping:
            self.ramping = True
            self.ramp_from = self.output
            self.ramp_t0 = min(onset, now)
            self.pid.reset()
            self.last_good = None
            self.last_step = None
        if ramp_time <= 0.0:
            frac = 0.0
        else:
            frac = _clip(1.0 - (now - self.ramp_t0) / ramp_time, 0.0, 1.0)
        self.output = 0.0 if frac <= 0.0 else self.ramp_from * frac


class ServoController:
    """Visual servo: Estimate -> Command, with watchdog, enable and live gain changes.

    Axes and errors (all normalised, the PIDs drive them to zero):

    * yaw: image error ``e_x = (x - setpoint_x*w) / (w/2)``. The yaw PID sees measurement
      ``x/(w/2) - 1`` and setpoint ``2*setpoint_x - 1`` (so its error is ``-e_x``) and rate
      ``vx/(w/2)``. Diver right of the setpoint -> negative output -> with ``yaw_sign=+1``
      negative torque.z, i.e. turn right (FLU, z up).
    * heave: the same with ``y``, ``h``, ``vy``. Diver below -> negative output -> with
      ``heave_sign=+1`` force.z < 0 (down); with ``vertical_axis`` "pitch"/"both" also
      ``torque.y = pitch_sign * output`` (``pitch_sign=-1``: nose down, FLU).
    * surge: measurement ``range_proxy / surge_setpoint``, setpoint 1, so the error is
      ``1 - range_proxy/surge_setpoint`` (positive when the diver looks too small, i.e. too
      far -> forward). If your proxy grows with distance instead, set ``surge_sign=-1``.

    Timing: ``update(now, estimate)`` is called at ``rate`` Hz with the node's clock
    ``now`` (s, sim time or header-stamp time; the same clock as ``estimate.stamp``) and
    the newest estimate the node holds (the same object again if nothing new came; None if
    it has none). The PIDs step once per NEW estimate (larger stamp) with ``dt`` from the
    stamps (the first step after (re)acquisition uses ``1/rate``; dt is capped at
    ``stale_timeout``; estimates less than ``MIN_DT`` after the last step wait for the
    next one); between estimates the command is held.

    Watchdog: the track is good when ``state == "tracking"`` (a "coasting" state counts
    as lost), its measurement is at most ``stale_timeout`` old (``now -
    estimate.measured_at()``) and it is not stamped more than that in the future. A
    tracking estimate with ``coasting`` set (one predicted between measurements) holds
    the command: the PIDs step only on measured positions. Otherwise every axis ramps
    linearly from its last output to zero, reaching it ``ramp_down_time`` after the
    onset (the stamp of the non-tracking estimate, ``measured_at + stale_timeout`` for a
    stale one, ``now`` for None),
    so zero is reached no later than ``stamp + stale_timeout + ramp_down_time`` and stays
    zero; the integrators are reset at the start of the ramp. A stale track is never
    extrapolated. Each axis also has its own watchdog: an axis whose measurement has been
    NaN/implausible for longer than ``stale_timeout`` ramps down the same way (e.g. surge
    without a range proxy). A clock that jumps backwards (a bag loop) resets everything
    and outputs zero for that call. Disabled: exact zeros, integrators reset; enabling
    starts from zero.

    ``Command.mode``: "disabled"; "active" (track good, at least one axis live);
    "ramping_down" (lost or stale, some output not yet zero); then "stale" or "lost"
    (all outputs exactly 0.0).
    """

    def __init__(self, cfg: ServoConfig | None = None) -> None:
        cfg = cfg if cfg is not None else default_config()
        cfg.check()
        self._cfg = cfg
        self._axes = {a: _Axis(cfg.axis_gains(a)) for a in AXES}
        self._enabled = bool(cfg.enabled_at_start)
        self._mode = "disabled" if not self._enabled else "stale"
        self.clock_resets = 0
        self.reset()

    # -- control surface --------------------------------------------------------------

    @property
    def config(self) -> ServoConfig:
        return self._cfg

    @property
    def enabled(self) -> bool:
        return self._enabled

    @property
    def mode(self) -> str:
        return self._mode

    def enable(self, on: bool) -> None:
        """Enable or disable. Any change resets the integrators; enabling starts at 0."""
        on = bool(on)
        if on != self._enabled:
            self.reset()
        self._enabled = on

    def set_config(self, cfg: ServoConfig) -> None:
        """Live config change without a bump (gains via ``PID.set_gains``). Raises
        ValueError (and keeps the old config) if ``cfg`` breaks a rule."""
        cfg.check()
        for a in AXES:
            cfg.axis_gains(a).validate()
        for a in AXES:
            self._axes[a].pid.set_gains(cfg.axis_gains(a))
        self._cfg = cfg

    def reset(self) -> None:
        """Zero outputs, integrators, ramps and the clock history."""
        for ax in self._axes.values():
            ax.reset()
        self._last_now: float | None = None
        self._last_stamp: float | None = None

    # -- step -------------------------------------------------------------------------

    def update(self, now: float, estimate: Estimate | None) -> Command:
        """One servo step at time ``now`` (s); see the class docstring."""
        cfg = self._cfg
        if not self._enabled:
            self.reset()
            self._mode = "disabled"
            return Command.zero("disabled")
        if not _finite(now) or (self._last_now is not None and now < self._last_now):
            # Clock jumped back (bag loop) or is garbage: start over from zero.
            self.reset()
            self.clock_resets += 1
            if _finite(now):
                self._last_now = now
            self._mode = "stale"
            return Command.zero("stale")
        self._last_now = now

        status, onset = self._classify(now, estimate)
        if status == "active":
            assert estimate is not None
            newer = self._last_stamp is None or estimate.stamp > self._last_stamp
            if newer and not getattr(estimate, "coasting", False):
                self._step_axes(estimate)  # never on a predicted (coasting) position
                self._last_stamp = estimate.stamp
            for ax in self._axes.values():
                live = ax.last_good is not None and now - ax.last_good <= cfg.stale_timeout
                ax_onset = now if ax.last_good is None else ax.last_good + cfg.stale_timeout
                ax.hold_or_ramp(now, live, ax_onset, cfg.ramp_down_time)
        else:
            for ax in self._axes.values():
                ax.hold_or_ramp(now, False, onset, cfg.ramp_down_time)

        any_live = any(ax.live for ax in self._axes.values())
        any_moving = any(ax.output != 0.0 for ax in self._axes.values())
        if status == "active" and any_live:
            mode = "active"
        elif any_moving:
            mode = "ramping_down"
        else:
            mode = "lost" if status == "lost" else "stale"
        self._mode = mode
        return self._command(mode)

    def _classify(self, now: float, est: Estimate | None) -> tuple[str, float]:
        """("active" | "stale" | "lost", onset time of the loss).

        The rule for what counts as lost lives here: any state but "tracking" (so
        "coasting", "lost", "searching" and garbage) is lost. A tracking estimate is
        stale when its measurement (``Estimate.measured_at``) is older than
        ``stale_timeout`` at ``now``, or when it is stamped more than that in the future.
        """
        if est is None:
            return "stale", now
        stamp = getattr(est, "stamp", math.nan)
        if not _finite(stamp):
            return "stale", now
        if getattr(est, "state", None) != "tracking":
            return "lost", stamp
        try:
            measured = est.measured_at()
        except (AttributeError, TypeError):
            measured = stamp
        age = now - measured
        if age > self._cfg.stale_timeout:
            return "stale", measured + self._cfg.stale_timeout
        if now - stamp < -self._cfg.stale_timeout:  # stamped in the future: wrong clock
            return "stale", now
        return "active", now

    def _step_axes(self, est: Estimate) -> None:
        cfg = self._cfg
        first_dt = 1.0 / cfg.rate
        max_dt = cfg.stale_timeout
        mx, rx = _image_coord(est.x, est.image_w, est.vx)
        my, ry = _image_coord(est.y, est.image_h, est.vy)
        self._axes["yaw"].step(est.stamp, 2.0 * cfg.setpoint_x - 1.0, mx, rx, first_dt, max_dt)
        self._axes["heave"].step(est.stamp, 2.0 * cfg.setpoint_y - 1.0, my, ry, first_dt,
                                 max_dt)
        ms = _range_ratio(est.range_proxy, cfg.surge_setpoint)
        self._axes["surge"].step(est.stamp, 1.0, ms, math.nan, first_dt, max_dt)

    def _command(self, mode: str) -> Command:
        cfg = self._cfg
        surge = cfg.surge_sign * self._axes["surge"].output
        v = self._axes["heave"].output
        heave = cfg.heave_sign * v if cfg.vertical_axis in ("heave", "both") else 0.0
        pitch = cfg.pitch_sign * v if cfg.vertical_axis in ("pitch", "both") else 0.0
        yaw = cfg.yaw_sign * self._axes["yaw"].output
        return Command(_clean(surge), _clean(heave), _clean(pitch), _clean(yaw), mode)

    # -- introspection ----------------------------------------------------------------

    def diagnostics(self) -> dict[str, Any]:
        """Per-axis state for a diagnostics message."""
        out: dict[str, Any] = {"mode": self._mode, "enabled": self._enabled,
                               "clock_resets": self.clock_resets}
        for name, ax in self._axes.items():
            out[name] = {"output": ax.output, "live": ax.live, "ramping": ax.ramping,
                         "integral": ax.pid.integral, "bad_samples": ax.pid.bad_samples,
                         **ax.pid.terms}
        return out

    def axis_pid(self, axis: str) -> PID:
        """The PID of ``axis`` (read it; do not step it from outside)."""
        return self._axes[axis].pid


class ServoLoop:
    """The servo as a node runs it: estimates and timer ticks in, commands out. ROS-free.

    Holds a :class:`ServoController`, the newest estimate and the input stream's
    :class:`diver_follow.stamps.StampTimeline`, the one clock model for the age of an
    estimate: ``now`` for the controller is the local clock mapped into the stamp
    timeline (never decreasing), so a late but in-order estimate is older, never a
    clock running backwards.

    * ``on_estimate(est, clock)``: ``clock`` is the local time (s, any time base) at
      arrival. A lone outlier stamp (more than ``MAX_STAMP_STEP`` s ahead, or older than
      the last by more than ``stale_timeout``) is dropped and counted and returns None; a
      stamp slightly older than the last is ignored (None). ``stamps.JUMP_CONFIRM``
      consecutive consistent outliers are a new timeline (a bag loop): the controller is
      reset and the estimate used. Otherwise returns the command.
    * ``on_tick(clock)``: the timer; None right after an estimate was answered (within
      half a servo period), else the command at ``now``. Before any estimate: zeros.

    ``counts()``: ``commands_zeroed_while_tracking`` (commands from an enabled servo
    holding a fresh "tracking" estimate whose mode is not "active": must stay 0),
    ``stamp_outliers``, ``stamp_jumps``, ``stamp_stale``.
    """

    def __init__(self, cfg: ServoConfig | None = None) -> None:
        from .stamps import StampTimeline

        self.ctl = ServoController(cfg)
        self.timeline = StampTimeline(MAX_STAMP_STEP, self.ctl.config.stale_timeout)
        self.estimate: Estimate | None = None
        self.zeroed_while_tracking = 0
        self._last_arrival: float | None = None

    def set_config(self, cfg: ServoConfig) -> None:
        self.ctl.set_config(cfg)
        self.timeline.guard.back_tolerance = cfg.stale_timeout

    def on_estimate(self, est: Estimate, clock: float) -> Command | None:
        verdict = self.timeline.accept(est.stamp, clock)
        if verdict in ("stale", "outlier"):
            return None
        if verdict == "jump":
            self.ctl.reset()
        self.estimate = est
        self._last_arrival = clock
        return self.command(clock)

    def on_tick(self, clock: float) -> Command | None:
        if (self._last_arrival is not None
                and clock - self._last_arrival < 0.5 / self.ctl.config.rate):
            return None
        return self.command(clock)

    def command(self, clock: float) -> Command:
        """The command at local time ``clock`` (what ``on_tick`` returns when due)."""
        now = self.timeline.now(clock)
        if not _finite(now):  # no estimate yet
            return Command.zero("stale" if self.ctl.enabled else "disabled")
        cmd = self.ctl.update(now, self.estimate)
        est = self.estimate
        if (self.ctl.enabled and est is not None and est.state == "tracking"
                and cmd.mode != "active"
                and now - est.measured_at() <= self.ctl.config.stale_timeout
                and now - est.stamp >= -self.ctl.config.stale_timeout):
            self.zeroed_while_tracking += 1
        return cmd

    def counts(self) -> dict[str, int]:
        return {"commands_zeroed_while_tracking": self.zeroed_while_tracking,
                **self.timeline.counts()}


def _image_coord(pos: float, size: float, vel: float) -> tuple[float, float]:
    """Pixel position/velocity -> (normalised coordinate in [-1, 1] on the image, rate)."""
    if not (_finite(pos, size) and size >= 1.0):
        return math.nan, math.nan
    half = 0.5 * size
    m = pos / half - 1.0
    if abs(m) > MAX_IMAGE_COORD:
        return math.nan, math.nan
    r = vel / half if _finite(vel) else math.nan
    if not (_finite(r) and abs(r) <= MAX_RATE):
        r = math.nan
    return m, r


def _range_ratio(proxy: float, setpoint: float) -> float:
    """range_proxy / setpoint, or NaN (no surge) for a proxy that is not finite, <= 0
    (the tracker never produces one) or beyond ``MAX_RANGE_RATIO``."""
    if not (_finite(proxy) and proxy > 0.0):
        return math.nan
    r = proxy / setpoint
    return r if 0.0 < r <= MAX_RANGE_RATIO else math.nan


def _clean(v: float) -> float:
    if not _finite(v):
        return 0.0
    return _clip(v, -1.0, 1.0) + 0.0  # + 0.0 turns -0.0 into 0.0
