"""The stock scenes: ``SCENES`` by name and ``get_scene`` (all generated, not filmed).

The first set imitates the two kinds of footage in Sattar & Dudek's diver-tracking paper
(pool and open ocean, 768x576, about 10 fps, lossy compression): each keeps the nuisances
that made the real footage hard. A second set imitates what filmed dive clips show and the
first set lacks: a diver close to a hand-held camera that follows it (cut by the image
edges, a slow kick, camera bob in the kick band), freedivers on a line with long bifins or
a monofin, backlit finned swimmers, and negatives with a milling fish school over a reef,
dolphins, and a pool pan with a shake inside the kick band.
"""

from __future__ import annotations

from dataclasses import replace as dc_replace

from .camera import CameraPose
from .scene import (
    BoxObject,
    BubbleStream,
    CameraPath,
    DiveLine,
    DiverSpec,
    Dolphin,
    FishSchool,
    HullShadow,
    Kelp,
    SceneSpec,
    Waypoints,
    WaterSpec,
)

POOL = WaterSpec(kind="pool", caustics=0.55, particles=60, light_var=0.03, jpeg_quality=72)

OCEAN = WaterSpec(
    kind="ocean",
    beta=(0.15, 0.12, 0.42),
    veil=(0.46, 0.47, 0.15),
    veil_gradient=0.8,
    light=1.6,
    floor_depth=10.0,
    floor_colour=(0.45, 0.62, 0.66),
    caustics=0.0,
    god_rays=0.35,
    light_var=0.12,
    particles=650,
    particle_colour=(0.85, 0.95, 0.90),
    current=(0.08, 0.015, 0.03),
    noise=3.0,
    blur=1.0,
    vignette=0.35,
    jpeg_quality=65,
)

MURKY = WaterSpec(
    kind="ocean",
    beta=(0.21, 0.17, 0.50),
    veil=(0.40, 0.44, 0.15),
    veil_gradient=0.9,
    light=1.6,
    floor_depth=None,
    god_rays=0.25,
    light_var=0.15,
    particles=850,
    particle_colour=(0.80, 0.95, 0.90),
    current=(-0.05, 0.02, -0.04),
    noise=3.5,
    blur=1.2,
    vignette=0.4,
    jpeg_quality=62,
)

REEF = WaterSpec(
    kind="reef",
    beta=(0.10, 0.08, 0.30),
    veil=(0.56, 0.46, 0.20),
    veil_gradient=0.7,
    light=1.55,
    floor_depth=9.0,
    caustics=0.2,
    god_rays=0.2,
    light_var=0.08,
    particles=300,
    particle_colour=(0.85, 0.92, 0.90),
    current=(0.05, 0.01, 0.02),
    noise=2.5,
    blur=0.9,
    vignette=0.3,
    jpeg_quality=68,
)

BLUE = WaterSpec(
    kind="ocean",
    beta=(0.07, 0.06, 0.26),
    veil=(0.66, 0.46, 0.13),
    veil_gradient=0.6,
    light=1.6,
    floor_depth=None,
    god_rays=0.45,
    light_var=0.06,
    particles=350,
    particle_colour=(0.85, 0.92, 0.90),
    current=(0.02, 0.01, 0.01),
    noise=2.5,
    blur=0.8,
    vignette=0.35,
    jpeg_quality=68,
)

BACKLIT = WaterSpec(
    kind="ocean",
    beta=(0.07, 0.06, 0.20),
    veil=(0.50, 0.46, 0.16),
    veil_gradient=0.9,
    light=1.6,
    floor_depth=None,
    god_rays=0.5,
    light_var=0.06,
    particles=200,
    particle_colour=(0.85, 0.95, 0.95),
    current=(0.03, 0.01, 0.0),
    noise=3.0,
    blur=0.9,
    vignette=0.4,
    jpeg_quality=68,
    sun=0.5,
    object_light=0.2,
)

_YELLOW = (0.08, 0.80, 0.98)
_BLUE = (0.62, 0.30, 0.08)
_BLACK = (0.06, 0.06, 0.07)
_WHITE = (0.80, 0.82, 0.82)


def _scenes() -> dict[str, SceneSpec]:
    s: dict[str, SceneSpec] = {}
    s["pool_across"] = SceneSpec(
        name="pool_across",
        description="Pool: a diver swims left to right at about 5.5 m, the camera turns late "
        "to follow it.",
        water=POOL,
        camera=CameraPath(
            start=CameraPose(0.0, 2.0, 0.0, yaw=-0.25, pitch=0.13),
            shake=0.012,
            shake_pos=0.03,
            follow=1,
            follow_gain=0.55,
            follow_lag=1.5,
        ),
        divers=(
            DiverSpec(
                1, ((0.0, -4.4, 2.65, 4.7), (20.0, 4.4, 2.4, 5.6)), kick_hz=1.4, fins=_YELLOW
            ),
        ),
        hard="lane markers and tile grout sweep through the view as the camera turns; "
        "caustics flicker at about 0.5-1.5 Hz on the bottom; the diver enters from outside "
        "the frame; shake.",
    )
    s["pool_away"] = SceneSpec(
        name="pool_away",
        description="Pool: a diver swims straight away from a slowly following camera "
        "(3 m to 10 m), seen from behind and above.",
        water=POOL,
        camera=CameraPath(
            start=CameraPose(0.0, 2.0, 0.0, yaw=0.0, pitch=0.2),
            velocity=(0.0, 0.0, 0.2),
            shake=0.014,
            shake_pos=0.03,
            bob_amp=0.004,
            bob_hz=2.6,
        ),
        divers=(
            DiverSpec(
                1, ((0.0, 0.35, 2.55, 3.0), (20.0, 1.1, 2.85, 13.6)), kick_hz=1.1, fins=_BLACK
            ),
        ),
        hard="the fins kick toward the camera (motion along the line of sight, shape "
        "change rather than translation); the diver shrinks 4x; black fins; lane markers "
        "stream past under forward motion; caustics.",
    )
    s["ocean_diagonal"] = SceneSpec(
        name="ocean_diagonal",
        description="Open ocean: a diver swims diagonally up-right and away (4.5 m to "
        "11 m) over a sandy bottom.",
        water=OCEAN,
        camera=CameraPath(
            start=CameraPose(0.0, 6.0, 0.0, yaw=0.05, pitch=0.08),
            velocity=(0.03, 0.0, 0.05),
            yaw_rate=0.008,
            sway_amp=0.25,
            sway_hz=0.06,
            shake=0.016,
            shake_pos=0.04,
        ),
        divers=(
            DiverSpec(
                1,
                ((0.0, -2.2, 7.0, 4.0), (10.0, 0.6, 6.3, 7.2), (20.0, 3.4, 5.2, 10.2)),
                kick_hz=1.3,
                fins=_BLUE,
                bcd=(0.10, 0.10, 0.10),
            ),
        ),
        hard="haze takes 60-80% of the diver's contrast by the end; green cast; "
        "drifting particles; god rays and lighting changes; sand ripples; exhaled bubbles.",
    )
    s["ocean_toward"] = SceneSpec(
        name="ocean_toward",
        description="Murky open water: a diver emerges from the haze at 12 m and swims "
        "toward the camera to 2.5 m.",
        water=MURKY,
        camera=CameraPath(
            start=CameraPose(0.0, 6.0, 0.0, yaw=0.0, pitch=0.02),
            pan_amp=0.07,
            pan_hz=0.05,
            shake=0.016,
            shake_pos=0.04,
        ),
        divers=(
            DiverSpec(
                1,
                ((0.0, 0.9, 6.6, 12.5), (16.0, -0.2, 6.0, 3.6), (20.0, -0.35, 5.95, 2.5)),
                kick_hz=1.6,
                fins=_WHITE,
            ),
        ),
        hard="the diver starts at ~10% contrast and its kick is mostly along the line of "
        "sight; no bottom or landmarks; dense particles; strong lighting variation.",
    )
    s["two_divers"] = SceneSpec(
        name="two_divers",
        description="Pool: one diver swims away while a second crosses in front of her, "
        "right to left (as in the paper's Table I).",
        water=POOL,
        camera=CameraPath(
            start=CameraPose(0.0, 2.0, 0.0, yaw=0.0, pitch=0.14),
            sway_amp=0.2,
            sway_hz=0.07,
            shake=0.012,
            shake_pos=0.03,
        ),
        divers=(
            DiverSpec(
                1,
                ((0.0, -0.5, 2.7, 3.4), (20.0, -1.2, 3.0, 11.4)),
                kick_hz=1.2,
                fins=_BLUE,
                bcd=(0.10, 0.10, 0.10),
            ),
            DiverSpec(
                2,
                ((0.0, 4.8, 2.35, 4.3), (20.0, -4.6, 2.45, 4.0)),
                kick_hz=1.75,
                fins=_YELLOW,
            ),
        ),
        hard="two kick frequencies at once; the crossing diver occludes the far one; "
        "lane markers, caustics, shake.",
    )
    s["pool_pan_negative"] = SceneSpec(
        name="pool_pan_negative",
        description="Pool, no diver: the camera pans and sways over the lane markers "
        "while the robot's gait bobs it.",
        water=POOL,
        camera=CameraPath(
            start=CameraPose(0.0, 2.0, 0.0, yaw=0.0, pitch=0.3),
            velocity=(0.0, 0.0, 0.12),
            pan_amp=0.45,
            pan_hz=0.07,
            sway_amp=1.0,
            sway_hz=0.05,
            shake=0.018,
            shake_pos=0.04,
            bob_amp=0.006,
            bob_hz=2.3,
        ),
        hard="periodic lane markers and tile grout scroll through every window; grout "
        "at 0.25 m crossed at ~0.4 m/s gives 1-2 Hz; gait bob and broadband shake; "
        "caustics.",
        tags=("negative",),
    )
    s["rigid_object_negative"] = SceneSpec(
        name="rigid_object_negative",
        description="Pool, no diver: a dark box (a small ROV) crosses and rocks slowly; "
        "a hull shadow glides over the bottom.",
        water=POOL,
        camera=CameraPath(
            start=CameraPose(0.0, 2.0, 0.0, yaw=0.1, pitch=0.14),
            yaw_rate=-0.01,
            shake=0.014,
            shake_pos=0.03,
        ),
        objects=(
            BoxObject(((0.0, 4.5, 2.6, 5.2), (20.0, -5.5, 2.8, 4.6)), yaw=0.1, spin_rate=0.02),
            HullShadow(((2.0, -9.0, 0.0, 8.0), (16.0, 9.0, 0.0, 3.0)), heading=0.3),
        ),
        hard="sharp-edged object crossing every window at diver speed (broadband "
        "energy incl. 1-2 Hz); a large soft shadow; lane markers; shake.",
        tags=("negative",),
    )
    s["vegetation_fish_negative"] = SceneSpec(
        name="vegetation_fish_negative",
        description="Open ocean, no diver: swaying kelp, a school of fish, bubble bursts "
        "from divers out of view, particles.",
        water=OCEAN,
        camera=CameraPath(
            start=CameraPose(0.0, 6.0, 0.0, yaw=0.0, pitch=0.22),
            velocity=(0.05, 0.0, 0.08),
            sway_amp=0.3,
            sway_hz=0.08,
            shake=0.016,
            shake_pos=0.04,
        ),
        objects=(
            Kelp(count=14),
            FishSchool(((0.0, -5.0, 6.6, 5.5), (10.0, 0.5, 6.2, 6.5), (20.0, 5.5, 6.9, 5.0))),
            FishSchool(
                ((0.0, 4.0, 7.5, 8.0), (20.0, -3.0, 7.2, 9.0)),
                count=18,
                length=0.28,
                tail_hz=(2.5, 4.5),
                colour=(0.50, 0.52, 0.50),
            ),
            BubbleStream((1.5, 9.0, 6.0), period_s=3.7),
            BubbleStream((-2.5, 9.5, 8.0), period_s=4.6),
        ),
        hard="kelp sways at 0.1-0.25 Hz with tip flutter near 1 Hz; fish tails at 2.5-7 "
        "Hz alias at 10 fps into the 1-2 Hz band; bubbles wobble; haze, particles, light.",
        tags=("negative",),
    )
    s.update(_world_scenes(s))
    return s


_PALE = (0.74, 0.76, 0.74)
_ROCK = (0.05, 0.05, 0.06)


def _freediver(did: int, path: Waypoints, kick_hz: float, **kw) -> DiverSpec:
    """A freediver: no tank, no bubbles, a slim dark suit, long bifins, seen in profile."""
    base = dict(suit=(0.08, 0.09, 0.10), bcd=(0.08, 0.09, 0.10), fins=_PALE, scuba=False,
                bubbles=False, fin_length=2.1, fin_width=1.1, meander=0.05, back=(-1.0, 0.0, 0.0))
    base.update(kw)
    return DiverSpec(did, path, kick_hz=kick_hz, **base)


def _world_scenes(s: dict[str, SceneSpec]) -> dict[str, SceneSpec]:
    """The scenes that bring in what filmed dive clips show (all generated)."""
    w: dict[str, SceneSpec] = {}
    w["reef_close_follow"] = SceneSpec(
        name="reef_close_follow",
        description="Reef (GENERATED): a scuba diver 1.5-2.5 m from a hand-held camera that "
        "follows it with lag and wobble; fills 40-80 % of the width, cut by the edges; "
        "slow 0.4 Hz kick; camera bob at 1.3 Hz.",
        water=REEF,
        camera=CameraPath(
            start=CameraPose(0.0, 6.4, 0.0, yaw=0.0, pitch=0.35),
            path=((0.0, -2.5, 6.6, 0.8), (6.0, -1.3, 6.4, 1.5), (11.0, -0.1, 6.8, 1.2),
                  (16.0, 0.9, 6.4, 1.8), (20.0, 1.9, 6.6, 1.4)),
            shake=0.03,
            shake_pos=0.05,
            bob_amp=0.006,
            bob_hz=1.3,
            tremor=((0.03, 0.35), (0.02, 0.6), (0.003, 1.9)),
            follow=1,
            follow_gain=0.8,
            follow_lag=0.7,
            follow_pitch_gain=0.7,
            follow_lead=0.6,
        ),
        divers=(
            DiverSpec(
                1,
                ((0.0, -2.0, 7.4, 3.0), (5.0, -0.9, 7.0, 3.9), (10.0, 0.2, 7.7, 3.2),
                 (15.0, 1.2, 7.1, 4.1), (20.0, 2.4, 7.5, 3.4)),
                kick_hz=0.4,
                kick_amp=1.3,
                fins=_BLACK,
                suit=(0.10, 0.12, 0.12),
                bcd=(0.12, 0.12, 0.14),
                meander=0.08,
            ),
        ),
        objects=(
            FishSchool(((0.0, 1.5, 8.0, 6.5), (20.0, 3.0, 7.8, 7.5)), count=60, length=0.12,
                       spread=(1.5, 0.4, 1.0), tail_hz=(3.0, 6.0), colour=(0.72, 0.70, 0.62),
                       mill=0.3),
        ),
        hard="the diver is larger than the frame's detail scale and cut by its edges; the "
        "kick (0.4 Hz) is below the paper's band; the camera follows with lag, hand-held "
        "wobble and a 1.3 Hz bob inside the kick band; a textured reef and a fish school "
        "move behind the diver; exhaled bubbles; caustics.",
    )
    w["freedive_line_bifins"] = SceneSpec(
        name="freedive_line_bifins",
        description="Blue water (GENERATED): a freediver ascends a vertical line with long "
        "bifins at 1.0 Hz while a second descends beside it at 0.8 Hz; the camera tilts "
        "to follow.",
        water=BLUE,
        camera=CameraPath(
            start=CameraPose(0.0, 12.0, 0.0, yaw=0.0, pitch=0.0),
            path=((0.0, 0.3, 12.5, 0.0), (20.0, 0.3, 9.5, 0.3)),
            shake=0.014,
            shake_pos=0.04,
            follow=1,
            follow_gain=0.5,
            follow_lag=0.8,
            follow_pitch_gain=0.85,
        ),
        divers=(
            _freediver(1, ((0.0, 0.45, 18.5, 4.0), (20.0, 0.4, 6.5, 4.0)), 1.0),
            _freediver(2, ((0.0, -0.7, 4.0, 4.3), (20.0, -0.75, 12.0, 4.4)), 0.8,
                       fins=_BLACK, suit=(0.16, 0.20, 0.14), bcd=(0.16, 0.20, 0.14),
                       back=(1.0, 0.0, 0.0)),
        ),
        objects=(DiveLine(0.0, 4.15),),
        hard="vertical swimmers (the kick sweeps sideways across a vertical body); long "
        "fins; a featureless blue background with a thin bright line; the camera tilts "
        "through 100 degrees; two kick frequencies.",
    )
    w["freedive_monofin"] = SceneSpec(
        name="freedive_monofin",
        description="Blue water (GENERATED): a freediver with a monofin comes up a line "
        "from 26 m, dolphin-kicking at 0.4 Hz with the whole body, and passes about 2 m from "
        "the camera.",
        water=BLUE,
        camera=CameraPath(
            start=CameraPose(0.0, 12.0, 0.0, yaw=0.0, pitch=0.0),
            path=((0.0, 0.4, 15.0, 1.3), (20.0, 0.4, 10.0, 1.5)),
            shake=0.016,
            shake_pos=0.04,
            follow=1,
            follow_gain=0.6,
            follow_lag=0.9,
            follow_pitch_gain=0.85,
        ),
        divers=(
            _freediver(1, ((0.0, 0.5, 26.0, 3.4), (20.0, 0.45, 6.0, 3.3)), 0.4,
                       monofin=True, undulation=1.0, kick_amp=1.1, fin_length=2.4,
                       fin_width=1.3, fins=(0.35, 0.15, 0.05)),
        ),
        objects=(DiveLine(0.0, 3.6),),
        hard="a slow (0.4 Hz) in-phase dolphin kick: one long blade, the whole body "
        "undulating; the diver grows from ~40 px to most of the frame height; vertical "
        "motion; the camera tilts to follow; featureless blue.",
    )
    w["backlit_finned"] = SceneSpec(
        name="backlit_finned",
        description="Under a rock overhang (GENERATED): two finned swimmers pass overhead "
        "against the bright surface, dark silhouettes, kicking at 1.5 and 1.6 Hz.",
        water=BACKLIT,
        camera=CameraPath(
            start=CameraPose(0.0, 6.0, 0.0, yaw=0.05, pitch=-0.6),
            sway_amp=0.15,
            sway_hz=0.06,
            shake=0.014,
            shake_pos=0.03,
        ),
        divers=(
            _freediver(1, ((0.0, -4.5, 2.1, 5.5), (20.0, 5.5, 2.5, 6.2)), 1.5,
                       fin_length=1.5, fins=_BLACK, back=None, meander=0.1),
            _freediver(2, ((0.0, 6.0, 3.0, 8.5), (20.0, -5.0, 2.7, 7.8)), 1.6,
                       fin_length=1.5, fins=_BLACK, back=None, meander=0.1),
        ),
        objects=(
            BoxObject(((0.0, -2.4, 5.0, 2.6),), size=(2.0, 1.2, 6.0), colour=_ROCK,
                      top_colour=_ROCK, rock_amp=0.0),
            BoxObject(((0.0, 0.0, 2.9, 1.3),), size=(1.2, 8.0, 0.8), colour=_ROCK,
                      top_colour=_ROCK, rock_amp=0.0, yaw=0.12),
        ),
        hard="the swimmers are dark outlines with no surface detail against bright, "
        "flickering water (god rays, the surface glow); dark rock edges frame the view "
        "and shake with the camera.",
    )
    w["reef_fish_negative"] = SceneSpec(
        name="reef_fish_negative",
        description="Reef, no diver (GENERATED): a school of 140 small fish mills and "
        "drifts over the coral with tails at 3-6 Hz; a few larger fish beat at 1.2-2 Hz.",
        water=REEF,
        camera=CameraPath(
            start=CameraPose(0.0, 7.0, 0.0, yaw=0.0, pitch=0.42),
            velocity=(0.06, 0.0, 0.03),
            sway_amp=0.2,
            sway_hz=0.07,
            shake=0.02,
            shake_pos=0.04,
        ),
        objects=(
            FishSchool(((0.0, -0.8, 7.9, 3.6), (10.0, 0.6, 7.6, 4.0), (20.0, 1.6, 7.8, 3.8)),
                       count=140, length=0.11, spread=(1.3, 0.45, 0.9), tail_hz=(3.0, 6.0),
                       colour=(0.76, 0.72, 0.62), mill=0.35),
            FishSchool(((0.0, 1.8, 8.3, 4.6), (20.0, -0.5, 8.2, 4.2)), count=14,
                       length=0.32, spread=(0.9, 0.3, 0.7), tail_hz=(1.2, 2.0),
                       colour=(0.20, 0.62, 0.80), mill=-0.2),
        ),
        hard="hundreds of small periodic movers over a high-contrast textured bottom; "
        "aliased tails land in the kick band at 10 fps and the larger fish beat inside it; "
        "the school moves as one body; caustics.",
        tags=("negative",),
    )
    w["dolphins_negative"] = SceneSpec(
        name="dolphins_negative",
        description="Blue water, no diver (GENERATED): three dolphins cruise past with "
        "tail beats at 1.3, 1.9 and 2.6 Hz.",
        water=BLUE,
        camera=CameraPath(
            start=CameraPose(0.0, 5.0, 0.0, yaw=0.0, pitch=0.0),
            pan_amp=0.12,
            pan_hz=0.04,
            shake=0.016,
            shake_pos=0.04,
        ),
        objects=(
            Dolphin(((0.0, -6.0, 5.5, 9.0), (8.0, 3.0, 4.8, 7.5), (14.0, 4.5, 5.5, 12.0),
                     (20.0, -5.0, 6.0, 10.0)), tail_hz=1.3),
            Dolphin(((0.0, 5.0, 6.5, 12.0), (10.0, -4.0, 6.0, 10.0), (20.0, 2.0, 5.0, 6.0)),
                    length=2.1, tail_hz=1.9),
            Dolphin(((0.0, -2.0, 3.5, 15.0), (20.0, 3.0, 4.5, 7.0)), length=1.9,
                    tail_hz=2.6, tail_amp=0.08, colour=(0.42, 0.40, 0.37)),
        ),
        hard="large bodies with a periodic tail beat inside and above the kick band, "
        "swimming like a diver; featureless blue; god rays; a slow pan.",
        tags=("negative",),
    )
    pan = s["pool_pan_negative"]
    w["pool_pan_shake_negative"] = dc_replace(
        pan,
        name="pool_pan_shake_negative",
        description="Pool, no diver (GENERATED): the pan and sway of pool_pan_negative plus "
        "a 4 px camera shake at 1.3 and 2.1 Hz, inside the kick band.",
        camera=dc_replace(pan.camera, tremor=((0.0066, 1.3), (0.0066, 2.1))),
        hard="lane markers and grout jitter by 4 px at two frequencies inside the kick "
        "band on top of the pan, sway and gait bob: the whole frame moves like a kick.",
    )
    return w


SCENES: dict[str, SceneSpec] = _scenes()


def get_scene(name_or_spec: str | SceneSpec) -> SceneSpec:
    if isinstance(name_or_spec, SceneSpec):
        return name_or_spec
    try:
        return SCENES[name_or_spec]
    except KeyError:
        names = ", ".join(sorted(SCENES))
        raise ValueError(f"unknown scene {name_or_spec!r}; known scenes: {names}") from None
