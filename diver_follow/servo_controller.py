"""The servo controller: Estimate -> Command, per-axis PIDs, slew, watchdog. No rclpy.

``ServoController`` maps the tracker's estimate (``control.Estimate``: image position,
velocity, image size, range proxy, state, stamp) to three PIDs (yaw, heave, surge) and a
wrench ``Command`` (normalised thrust in [-1, 1]); its watchdog ramps every axis to zero on
a lost or stale track, and ``_classify`` holds the rule for what counts as lost.
Conventions are in the class docstring; tuning notes in docs/servo.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .pid import PID, PIDGains, _clip, _finite
from .servo_config import AXES, ServoConfig, default_config

__all__ = ["MIN_DT", "MODES", "Command", "ServoController"]

MODES = ("disabled", "active", "stale", "lost", "ramping_down", "stopped")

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
    (all outputs exactly 0.0). "stopped": the servo node's last command on its way
    down (all zero).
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

    def update(self, now: float, estimate: Any) -> Command:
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

    def _classify(self, now: float, est: Any) -> tuple[str, float]:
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

    def _step_axes(self, est: Any) -> None:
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
