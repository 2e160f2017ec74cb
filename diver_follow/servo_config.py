"""The servo's parameter table and its frozen config. No rclpy.

``SERVO_PARAMS`` is the servo node's core table; ``ServoConfig`` is built from it with
``params.build_config(ServoConfig, SERVO_PARAMS, values)`` or ``default_config()``.
How the default gains were tuned: docs/servo.md.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from .params import ParamSpec, build_config
from .pid import ANTIWINDUP_STRATEGIES, PIDGains, _finite

__all__ = ["AXES", "SERVO_PARAMS", "VERTICAL_AXES", "ServoConfig", "default_config"]

AXES = ("surge", "heave", "yaw")
VERTICAL_AXES = ("heave", "pitch", "both")

_AXIS_DEFAULTS: dict[str, dict[str, Any]] = {
    # yaw: horizontal image error (normalised by w/2) -> yaw torque.
    "yaw": dict(kp=1.2, ki=0.1, kd=0.5, i_min=-0.4, i_max=0.4, u_min=-1.0, u_max=1.0,
                antiwindup="conditional", kt=1.0, deadband=0.01, d_filter_tau=0.1,
                rate_limit=2.0),
    # heave: vertical image error (normalised by h/2) -> heave force and/or pitch torque.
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

