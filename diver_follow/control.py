"""The servo's public surface: the tracker estimate it reads and the servo core re-exported.

``Estimate`` is what the servo needs of the tracker's newest estimate; the core lives in
``pid`` (one PID axis), ``servo_config`` (the parameter table and ``ServoConfig``),
``servo_controller`` (``ServoController``, ``Command``) and ``servo_loop`` (``ServoLoop``,
the controller on the stamp clock). Import from here or from those modules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .pid import ANTIWINDUP_STRATEGIES, PID, PIDGains, _finite
from .servo_config import AXES, SERVO_PARAMS, VERTICAL_AXES, ServoConfig, default_config
from .servo_controller import MIN_DT, MODES, Command, ServoController
from .servo_loop import MAX_STAMP_STEP, ServoLoop

__all__ = [
    "ANTIWINDUP_STRATEGIES", "AXES", "Command", "Estimate", "MAX_STAMP_STEP", "MIN_DT",
    "MODES", "PID", "PIDGains", "SERVO_PARAMS", "ServoConfig", "ServoController",
    "ServoLoop", "TRACK_STATES", "VERTICAL_AXES", "default_config",
]

TRACK_STATES = ("searching", "tracking", "coasting", "lost")


@dataclass(frozen=True)
class Estimate:
    """The tracker's newest estimate of the diver, as the servo needs it.

    ``stamp`` (s, the image's header stamp), ``state`` one of "searching" | "tracking" |
    "lost" (anything else counts as lost), ``x``/``y`` the image position (px, origin top
    left, y down), ``image_w``/``image_h`` (px), ``vx``/``vy`` the tracker's image velocity
    (px/s, NaN if unknown), ``range_proxy`` a quantity that GROWS as the diver gets closer
    (apparent size as a fraction of image height, or the tracker's amplitude; NaN if
    unknown, then surge stays at zero; a value <= 0 is not physical and commands no
    surge). ``coasting`` is true when no measurement corrected the track at ``stamp``
    (the position is a prediction) and ``time_since_update`` (s) is how long before
    ``stamp`` the last measurement was (NaN if unknown: taken as 0). No validation here:
    the servo copes with anything.
    """

    stamp: float
    state: str
    x: float
    y: float
    image_w: float
    image_h: float
    vx: float = math.nan
    vy: float = math.nan
    range_proxy: float = math.nan
    coasting: bool = False
    time_since_update: float = 0.0

    def measured_at(self) -> float:
        """Stamp (s) of the measurement this estimate rests on: ``stamp -
        time_since_update`` (``stamp`` when that is unknown or negative)."""
        tsu = self.time_since_update
        if _finite(tsu) and tsu > 0.0:
            return self.stamp - tsu
        return self.stamp

