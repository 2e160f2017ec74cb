"""The servo's parameter table and the frozen config generated from it. No rclpy.

``PID_PARAMS`` is one PID axis's table (control_toolbox PidROS names); ``SERVO_PARAMS``
applies it per axis with a prefix (``yaw.kp``, ``heave.i_max``, ``surge.rate_limit``) and
adds the servo's own keys. ``ServoConfig`` is generated from ``SERVO_PARAMS``: one
``PIDGains`` field per axis (``cfg.yaw.kp``) and one field per other key. Build it with
``params.build_config(ServoConfig, SERVO_PARAMS, values)`` or ``default_config()``.
How the default gains were tuned: docs/servo.md.
"""

from __future__ import annotations

from typing import Any

from .params import ParamSpec, build_config, config_class, prefixed
from .pid import ANTIWINDUP_STRATEGIES, PIDGains, _finite

__all__ = ["AXES", "PID_PARAMS", "SERVO_PARAMS", "VERTICAL_AXES", "ServoConfig",
           "default_config"]

AXES = ("surge", "heave", "yaw")
VERTICAL_AXES = ("heave", "pitch", "both")

# One PID axis; the defaults are the yaw axis's (heave and surge override some below).
PID_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("kp", 1.2, "proportional gain", "command per unit error", 0.0, 20.0),
    ParamSpec("ki", 0.1, "integral gain", "1/s", 0.0, 20.0),
    ParamSpec("kd", 0.5, "derivative gain, on the measurement", "s", 0.0, 10.0),
    ParamSpec("i_min", -0.4, "lower clamp of the integral term", "command", -1.0, 1.0),
    ParamSpec("i_max", 0.4, "upper clamp of the integral term", "command", -1.0, 1.0),
    ParamSpec("u_min", -1.0, "lower output clamp", "command", -1.0, 1.0),
    ParamSpec("u_max", 1.0, "upper output clamp", "command", -1.0, 1.0),
    ParamSpec("antiwindup", "conditional", "anti-windup strategy",
              choices=ANTIWINDUP_STRATEGIES),
    ParamSpec("kt", 1.0, "back-calculation tracking gain (0 = control_toolbox default)",
              "1/s", 0.0, 100.0),
    ParamSpec("deadband", 0.01, "error deadband: P is zero and the integrator frozen inside",
              "error units", 0.0, 1.0),
    ParamSpec("d_filter_tau", 0.1, "time constant of the derivative low-pass (0 = none)",
              "s", 0.0, 10.0),
    ParamSpec("rate_limit", 2.0, "output slew limit (0 = none)", "command/s", 0.0, 100.0),
)

# yaw: horizontal image error (normalised by w/2) -> torque.z; heave: vertical image error
# (normalised by h/2) -> force.z and/or torque.y; surge: 1 - range_proxy/surge_setpoint ->
# force.x.
AXIS_DEFAULTS: dict[str, dict[str, Any]] = {
    "yaw": {},
    "heave": dict(kp=3.0, ki=0.2, kd=1.5, i_min=-0.5, i_max=0.5),
    "surge": dict(kp=0.6, ki=0.05, kd=0.0, i_min=-0.2, i_max=0.2, u_min=-0.3, u_max=0.5,
                  deadband=0.05, d_filter_tau=0.3, rate_limit=0.5),
}

SERVO_PARAMS: tuple[ParamSpec, ...] = tuple(
    prefixed("yaw", PID_PARAMS, "yaw (horizontal image error)", **AXIS_DEFAULTS["yaw"])
    + prefixed("heave", PID_PARAMS, "heave (vertical image error)", **AXIS_DEFAULTS["heave"])
    + prefixed("surge", PID_PARAMS, "surge (range error)", **AXIS_DEFAULTS["surge"]) + [
        ParamSpec("setpoint_x", 0.5, "where the diver should sit horizontally in the image",
                  "fraction of image width", 0.0, 1.0),
        ParamSpec("setpoint_y", 0.5, "where the diver should sit vertically in the image",
                  "fraction of image height", 0.0, 1.0),
        ParamSpec("surge_setpoint", 0.3, "desired range proxy (it grows as the diver nears)",
                  "range_proxy units", 1e-3, 1e3),
        ParamSpec("stale_timeout", 0.5, "a track measured longer ago than this is stale: "
                  "commands ramp to zero", "s", 0.01, 10.0),
        ParamSpec("ramp_down_time", 1.0, "time to ramp the commands linearly to zero when "
                  "stale or lost", "s", 0.0, 10.0),
        ParamSpec("rate", 20.0, "servo update rate", "Hz", 1.0, 200.0, read_only=True),
        ParamSpec("enabled_at_start", False, "start with the servo enabled", read_only=True),
        ParamSpec("vertical_axis", "heave", "which wrench axis the vertical image error "
                  "drives", choices=VERTICAL_AXES, read_only=True),
        ParamSpec("surge_sign", 1, "sign from surge PID output to force.x", "", -1, 1,
                  read_only=True),
        ParamSpec("heave_sign", 1, "sign from vertical PID output to force.z", "", -1, 1,
                  read_only=True),
        ParamSpec("pitch_sign", -1, "sign from vertical PID output to torque.y", "", -1, 1,
                  read_only=True),
        ParamSpec("yaw_sign", 1, "sign from yaw PID output to torque.z", "", -1, 1,
                  read_only=True),
    ])


def _axis_gains(self, axis: str) -> PIDGains:
    """The gains of ``axis`` (one of ``AXES``)."""
    if axis not in AXES:
        raise ValueError(f"unknown axis {axis!r}")
    return getattr(self, axis)


def _check(self) -> None:
    """Cross-field rules; raises ValueError naming the key and the reason."""
    for axis in AXES:
        self.axis_gains(axis).validate(prefix=f"{axis}.")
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


ServoConfig = config_class(
    "ServoConfig", SERVO_PARAMS, __name__,
    "Immutable servo configuration generated from ``SERVO_PARAMS``: ``yaw``, ``heave``, "
    "``surge`` are ``PIDGains``; the other fields are the servo's own keys.",
    namespace={"axis_gains": _axis_gains, "check": _check},
    groups={axis: PIDGains for axis in AXES})


def default_config(**overrides: Any) -> ServoConfig:
    """The table's defaults with ``overrides`` applied and validated. Nested keys are given
    as a mapping per axis (``yaw={"kp": 0.8}``) or dotted (``**{"yaw.kp": 0.8}``)."""
    return build_config(ServoConfig, SERVO_PARAMS, overrides)
