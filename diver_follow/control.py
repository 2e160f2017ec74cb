"""The servo's public surface: the tracker estimate it reads and the servo core re-exported.

``Estimate`` (``types.Estimate``, the published track) is what the servo reads; the core lives in
``pid`` (one PID axis), ``servo_config`` (the parameter table and ``ServoConfig``),
``servo_controller`` (``ServoController``, ``Command``) and ``servo_loop`` (``ServoLoop``,
the controller on the stamp clock). Import from here or from those modules.
"""

from __future__ import annotations

from .pid import ANTIWINDUP_STRATEGIES, PID, PIDGains
from .servo_config import AXES, SERVO_PARAMS, VERTICAL_AXES, ServoConfig, default_config
from .servo_controller import MIN_DT, MODES, Command, ServoController
from .servo_loop import MAX_STAMP_STEP, ServoLoop
from .types import TRACK_STATES, Estimate

__all__ = [
    "ANTIWINDUP_STRATEGIES", "AXES", "Command", "Estimate", "MAX_STAMP_STEP", "MIN_DT",
    "MODES", "PID", "PIDGains", "SERVO_PARAMS", "ServoConfig", "ServoController",
    "ServoLoop", "TRACK_STATES", "VERTICAL_AXES", "default_config",
]

