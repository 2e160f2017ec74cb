"""Scene specifications for the synthetic dive footage (all of it is made up, not filmed).

A ``SceneSpec`` says what is in the water and how the camera moves; ``World`` (in
``render.py``) turns it into frames. Lengths are metres, times seconds, angles radians,
colours BGR floats in 0..1 (albedo for objects, radiance for water). World frame: X right,
Y depth (down), Z forward; see ``camera.py``.

The stock scenes built from these specs are in ``catalogue.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Union

import numpy as np

from .camera import CameraPose

BGR = tuple[float, float, float]
#: (t, x, y, z) waypoints; linear in between, extrapolated with the last segment's velocity
Waypoints = tuple[tuple[float, float, float, float], ...]


@dataclass(frozen=True)
class DiverSpec:
    """A scuba diver swimming along ``path`` with a flutter kick at ``kick_hz``.

    The legs kick in antiphase; ``kick_amp`` scales the sweep. ``bubbles`` releases an
    exhalation burst every ``breath_s`` seconds from the regulator (they rise outside
    the diver's truth box). ``facing`` is the heading used while the diver hovers.

    ``fin_length`` / ``fin_width`` scale the fin blades (freediving bifins are about 2x
    a scuba fin). ``monofin`` joins the legs into one blade kicking in phase (a dolphin
    kick). ``undulation`` (0..1.5) adds a whole-body wave at the kick frequency: the
    torso pitches and the hips heave, as in a dolphin kick. ``scuba`` False leaves out
    the tank (a freediver). ``back`` is the world direction the diver's back faces,
    kept perpendicular to the heading (None: toward the surface, the swimmer's usual
    trim); set it for divers moving vertically, e.g. ``(1, 0, 0)`` for a profile view
    from a camera looking along +Z.
    """

    id: int
    path: Waypoints
    kick_hz: float = 1.4
    kick_amp: float = 1.0
    suit: BGR = (0.07, 0.07, 0.08)
    bcd: BGR = (0.30, 0.12, 0.05)
    tank: BGR = (0.62, 0.64, 0.66)
    fins: BGR = (0.05, 0.72, 0.92)
    scale: float = 1.0
    bubbles: bool = True
    breath_s: float = 4.0
    meander: float = 0.12
    facing: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fin_length: float = 1.0
    fin_width: float = 1.0
    monofin: bool = False
    undulation: float = 0.0
    scuba: bool = True
    back: Optional[tuple[float, float, float]] = None


@dataclass(frozen=True)
class WaterSpec:
    """The environment: water optics, the bottom, light, particles, camera degradations.

    ``beta`` is the per-channel attenuation (1/m) and ``veil`` the radiance of the water
    looking horizontally; ``floor_depth`` None means open water with no visible bottom.
    ``noise`` is the sensor noise sigma in grey levels, ``blur`` the optical blur sigma
    in pixels, ``jpeg_quality`` the lossy round trip applied to every frame (None: off).

    ``kind`` "pool" draws lane markers and tiles, "ocean" sand and rock, "reef" a
    high-contrast coral texture (per pixel, hill-shaded). ``sun`` (0..2) adds the bright
    glow of the surface around the zenith seen when looking up; ``object_light`` scales
    the light that reaches divers, fish and objects (below 1 with a bright ``sun``:
    backlit, dark silhouettes against the water).
    """

    kind: str = "pool"
    beta: BGR = (0.06, 0.075, 0.32)
    veil: BGR = (0.62, 0.50, 0.18)
    veil_gradient: float = 0.55
    light: float = 1.45
    floor_depth: Optional[float] = 4.5
    floor_colour: BGR = (0.70, 0.68, 0.62)
    lane_colour: BGR = (0.22, 0.10, 0.06)
    lane_spacing: float = 2.5
    lane_width: float = 0.25
    lane_offset: float = 0.6
    tile: float = 0.25
    grout: float = 0.18
    caustics: float = 0.0
    god_rays: float = 0.0
    light_var: float = 0.03
    particles: int = 0
    particle_colour: BGR = (0.95, 0.95, 0.9)
    current: tuple[float, float, float] = (0.04, 0.01, 0.0)
    noise: float = 2.0
    blur: float = 0.7
    vignette: float = 0.25
    jpeg_quality: Optional[int] = 72
    sun: float = 0.0
    object_light: float = 1.0


@dataclass(frozen=True)
class CameraPath:
    """Scripted camera motion (the open-loop footage; a simulator replaces it).

    ``velocity`` is world m/s; ``pan_*`` a yaw oscillation, ``sway_*`` a sideways one
    (m); ``shake`` / ``shake_pos`` the amplitude of smooth random jitter made of
    sinusoids between 0.3 and 3 Hz (rad / m); ``bob_*`` a periodic pitch oscillation
    like a legged robot's gait. ``follow`` turns the camera toward that diver id with
    ``follow_gain`` (0..1) and a ``follow_lag`` in seconds, like an imperfect follower.

    ``path`` (t, x, y, z) waypoints, when given, replace ``start``'s position and
    ``velocity`` (a camera carried after a diver). ``follow_pitch_gain`` (0..1) also
    tilts the camera toward the followed diver (same lag); ``follow_lead`` (m) aims at a
    point that far ahead of the diver's hips along its heading (an operator framing the
    head and torso). ``tremor`` holds (amplitude rad, Hz) sinusoids added to both yaw
    and pitch after the follow, so it survives it (a hand-held camera's wobble, a
    thruster's shake: 0.0066 rad is 4 px at 768 px wide); their phases come from the seed.
    """

    start: CameraPose = CameraPose()
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rate: float = 0.0
    pan_amp: float = 0.0
    pan_hz: float = 0.0
    sway_amp: float = 0.0
    sway_hz: float = 0.0
    shake: float = 0.0
    shake_pos: float = 0.0
    bob_amp: float = 0.0
    bob_hz: float = 0.0
    follow: Optional[int] = None
    follow_gain: float = 0.0
    follow_lag: float = 1.0
    path: Optional[Waypoints] = None
    follow_pitch_gain: float = 0.0
    follow_lead: float = 0.0
    tremor: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class BoxObject:
    """A rigid dark box (crate / small ROV) moving along ``path`` and rocking slowly."""

    path: Waypoints
    size: tuple[float, float, float] = (1.0, 0.55, 0.5)
    colour: BGR = (0.10, 0.10, 0.11)
    top_colour: BGR = (0.22, 0.22, 0.24)
    rock_amp: float = 0.08
    rock_hz: float = 0.35
    yaw: float = 0.0
    spin_rate: float = 0.0


@dataclass(frozen=True)
class HullShadow:
    """The soft shadow of a boat hull or raft gliding over the bottom.

    ``path`` holds (t, x, 0, z) points on the floor.
    """

    path: Waypoints
    length: float = 6.0
    width: float = 2.2
    darkness: float = 0.45
    heading: float = 0.4


@dataclass(frozen=True)
class Kelp:
    """Fronds anchored on the bottom that sway with the surge (slow) and flutter (tips)."""

    count: int = 12
    x_range: tuple[float, float] = (-5.0, 5.0)
    z_range: tuple[float, float] = (4.0, 10.0)
    height: tuple[float, float] = (1.8, 3.6)
    sway_hz: tuple[float, float] = (0.10, 0.25)
    sway_amp: float = 0.35
    flutter_hz: tuple[float, float] = (0.7, 1.4)
    flutter_amp: float = 0.06
    colour: BGR = (0.08, 0.26, 0.30)
    width: float = 0.06


@dataclass(frozen=True)
class FishSchool:
    """A school of small silvery fish following ``path``; tails beat at ``tail_hz``.

    Small fish beat their tails at several Hz, which a 10 fps camera aliases. ``mill``
    (rad/s) turns the school about a vertical axis through its centre, every fish
    swimming along the circle (a milling school); 0 keeps the shape fixed.
    """

    path: Waypoints
    count: int = 40
    spread: tuple[float, float, float] = (1.4, 0.5, 0.9)
    length: float = 0.2
    tail_hz: tuple[float, float] = (4.0, 7.0)
    colour: BGR = (0.70, 0.72, 0.68)
    mill: float = 0.0


@dataclass(frozen=True)
class BubbleStream:
    """Bursts of rising bubbles from ``origin`` (a diver out of view, a vent)."""

    origin: tuple[float, float, float]
    period_s: float = 4.0
    count: int = 14
    rise: tuple[float, float] = (0.25, 0.55)
    radius: tuple[float, float] = (0.004, 0.012)


@dataclass(frozen=True)
class Dolphin:
    """A dolphin swimming along ``path``: a long grey body whose rear half and flukes
    beat up and down at ``tail_hz`` (a travelling wave, amplitude growing to the tail)."""

    path: Waypoints
    length: float = 2.3
    tail_hz: float = 1.8
    tail_amp: float = 0.09
    colour: BGR = (0.46, 0.44, 0.40)


@dataclass(frozen=True)
class DiveLine:
    """A vertical rope from ``top`` to ``bottom`` depth (m) at (``x``, ``z``), swaying
    slowly in the current, as used by freedivers."""

    x: float
    z: float
    top: float = 0.3
    bottom: float = 40.0
    radius: float = 0.006
    colour: BGR = (0.85, 0.86, 0.82)
    sway: float = 0.06


SceneObject = Union[BoxObject, HullShadow, Kelp, FishSchool, BubbleStream, Dolphin, DiveLine]


@dataclass(frozen=True)
class SceneSpec:
    name: str
    description: str
    water: WaterSpec
    camera: CameraPath
    divers: tuple[DiverSpec, ...] = ()
    objects: tuple[SceneObject, ...] = ()
    duration: float = 20.0
    hard: str = ""
    tags: tuple[str, ...] = field(default_factory=tuple)

    @property
    def negative(self) -> bool:
        return not self.divers


def path_position(path: Waypoints, t: float) -> np.ndarray:
    """Position on a waypoint path at time ``t`` (linear, extrapolated at both ends)."""
    if not path:
        raise ValueError("empty path")
    if len(path) == 1:
        return np.array(path[0][1:], dtype=np.float64)
    ts = [p[0] for p in path]
    if t <= ts[0]:
        i = 0
    elif t >= ts[-1]:
        i = len(path) - 2
    else:
        i = max(0, min(len(path) - 2, int(np.searchsorted(ts, t, side="right")) - 1))
    t0, t1 = ts[i], ts[i + 1]
    p0 = np.array(path[i][1:], dtype=np.float64)
    p1 = np.array(path[i + 1][1:], dtype=np.float64)
    a = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
    return p0 + a * (p1 - p0)
