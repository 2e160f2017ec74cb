"""One PID axis with ros-controls/control_toolbox semantics (``src/pid.cpp``, Jazzy). No rclpy.

* ``u_unsat = p + i + d``: ``p = kp * e`` (``e = setpoint - measurement``), ``i`` the stored
  integral term, ``d = -kd * rate``. The derivative acts on the measurement (a setpoint
  step does not kick); ``rate`` is the caller's measured rate if finite, else a finite
  difference through a first-order low-pass with time constant ``d_filter_tau`` (s).
* ``u_sat = clip(u_unsat, u_min, u_max)`` clipped to [-1, 1]; the slew limit
  ``rate_limit`` (command/s, 0 = off) and [-1, 1] again give the command. Never NaN.
* The integral term integrates ``ki * e`` (forward Euler, after the command is formed) and
  is clamped to ``[i_min, i_max]`` (command units).
* Anti-windup sees the clamp ``u_sat``, not the slew limit. ``back_calculation``:
  ``i += ki*e*dt + min(kt*dt, 1) * (u_sat - u_unsat)`` (``kt`` in 1/s; 0 = control_toolbox's
  default ``sqrt(ki/kd)`` or ``ki/kp``). ``conditional``: integrate unless clamped and the
  step would push further into the clamp. ``none``: always integrate (the clamp applies).
* ``|e| <= deadband``: P sees zero and the integrator is frozen; D still acts.
* ``dt == 0`` returns the last command and changes nothing; ``dt < 0`` or non-finite raises
  ValueError. A non-finite setpoint or measurement (or overflowing terms) changes no state,
  returns the last command and counts in ``bad_samples``.
* ``set_gains`` is bumpless: a ``kp``/``kd`` change moves into the integral term (when
  ``ki > 0``, within its clamp); a ``ki`` change does not move the output, except a change
  to ``ki == 0``: that clears the integral term (a bump of its size), since with no
  integral action nothing would ever unwind it and all-zero gains must give zero.

Why these choices (and how the defaults were tuned): docs/servo.md.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

__all__ = ["ANTIWINDUP_STRATEGIES", "PID", "PIDGains"]

ANTIWINDUP_STRATEGIES = ("back_calculation", "conditional", "none")


def _finite(*values: float) -> bool:
    try:
        return all(math.isfinite(v) for v in values)
    except TypeError:
        return False


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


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

    def validate(self, prefix: str = "") -> None:
        """Raise ValueError naming (as ``prefix + field``) the first rule the gains break."""
        def n(name: str) -> str:
            return prefix + name

        for name in ("kp", "ki", "kd", "kt", "deadband", "d_filter_tau", "rate_limit"):
            v = getattr(self, name)
            if not _finite(v) or v < 0.0:
                raise ValueError(f"{n(name)} must be finite and >= 0, got {v!r}")
        for name in ("i_min", "i_max", "u_min", "u_max"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or math.isnan(v):
                raise ValueError(f"{n(name)} must be a number, got {v!r}")
        if not self.i_min < self.i_max:
            raise ValueError(f"{n('i_min')} ({self.i_min:g}) must be < {n('i_max')} "
                             f"({self.i_max:g})")
        if not self.u_min < self.u_max:
            raise ValueError(f"{n('u_min')} ({self.u_min:g}) must be < {n('u_max')} "
                             f"({self.u_max:g})")
        if not self.i_min <= 0.0 <= self.i_max:
            raise ValueError(f"[{n('i_min')}, {n('i_max')}] = [{self.i_min:g}, "
                             f"{self.i_max:g}] must contain 0 (reset() sets the integral "
                             "term to 0)")
        if not self.u_min <= 0.0 <= self.u_max:
            raise ValueError(f"[{n('u_min')}, {n('u_max')}] = [{self.u_min:g}, "
                             f"{self.u_max:g}] must contain 0 (the watchdog commands 0)")
        if self.antiwindup not in ANTIWINDUP_STRATEGIES:
            raise ValueError(f"{n('antiwindup')} {self.antiwindup!r} is not one of "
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
        if new.ki == 0.0:  # no integral action: a stored term would be a bias for ever
            i = 0.0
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

        # Clamp; the anti-windup sees this saturation but not the slew limit after it
        # (docs/servo.md).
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


