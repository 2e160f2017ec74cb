"""Directional Fourier detector: where in the image is something kicking at 1-2 Hz?

Pure numpy/OpenCV (no ROS). ``DirectionalDetector.process(luminance, stamp)`` takes one
grey frame at a time and, once the first temporal window is full, returns a
``SpectraResult`` for every frame.

The paper's method (Sattar & Dudek, Sec. III-A/B)
-------------------------------------------------
Luminance only. The frame is reduced to a working resolution and sampled with a Gaussian
window (separable, no box-filter ringing) at subwindow centres that move along
directional trajectories in XYT: left-right, right-left, top-bottom, bottom-top, the four
diagonals, the same eight directions out from the centre, and toward/away (the subwindow
stays put). The 17 velocities form a cone in XYT. Each trajectory gives a temporal
intensity vector over a window of fixed DURATION (paper: 15 frames at 10 fps), weighted
exponentially so recent samples count more; its amplitude spectrum, DC and mirror half
removed, is searched for the flipper kick. Candidates are chosen by (a) kick-band energy
against the higher bands (``scoring="ratio"``) or (b) the Bhattacharyya coefficient to a
reference amplitude spectrum (``scoring="bhattacharyya"``). ``layout="paper"`` places the
17 trajectories once, as in Fig. 4.

Our extensions (``scoring="combined"``, ``layout="grid"``, the defaults)
-----------------------------------------------------------------------
A bare band ratio does not separate a kicking diver from a rigid object passing, a global
flicker or lane markers under a moving camera (DESIGN.md, "Known hard parts"), so:

* Localisation: the 17 operator shapes are tiled over a grid of anchors (newest subwindow
  positions), ``anchors_x`` x ``anchors_y``; K = anchors x directions operators.
* Time from stamps: samples keep their own stamps and are resampled (linear) onto a
  uniform grid at the measured rate, so dropped frames and jitter give true Hz. When the
  window cannot resolve the band (Nyquist below it, too few bins in it) the result has no
  candidates and ``status`` says why.
* Spectral PEAK: the in-band peak amplitude must stand out against the out-of-band
  neighbour bins (prominence); a passing edge or blob has a falling 1/f-like spectrum.
* Comparison with the rest of the frame: the peak is divided by the median peak of the
  same direction over all anchors (and of all operators); frames are gain-normalised to
  their mean, so a global flicker raises everything alike and never stands out.
* Ego-motion: the global image shift per frame is measured on the reduced image
  (egomotion.py: phase correlation by default, a diver-robust Lucas-Kanade consensus
  with ``ego_method: lk``) and the trajectories are sampled in scene-fixed
  coordinates, so lane markers scrolling under a pan or shake do not oscillate. For the
  few candidates that pass, a "novelty" test compares the spectrum with the one
  predicted from the newest frame alone (static texture swept by a moving trajectory)
  and rejects look-alikes.
* Reference match, ratio and amplitude floor are gates as well; candidates are local
  maxima over neighbouring anchors (non-max suppression), best first, so two divers give
  two candidates.

The dense kick map (``scoring="map"``, the default)
---------------------------------------------------
On the generated dive footage the operators' gates almost never passed on the diver: the
legs and fins are 3-4 working px wide, the Gaussian subwindow (sigma ~4 px) and the anchor
spacing (16 px) wash them out, and partial-window prominence fails next to the camera's
low-frequency sway. The map mode therefore treats every pixel of the working image halved
(``map_scale``; 96x72 for 768x576) as a stationary operator on the ego-aligned frames
(same weighting, resampling and DFT matrix as the operators) and keeps per pixel the
energy in the kick bins (band + second harmonic), below the band, and in total. Pooled
over ``map_pool``, the score is

    frac * sqrt(contrast) * fade,   frac = E_kick / E_all,
    contrast = E_kick / median_frame(E_kick),   fade = clip(2 (L - E_low/E_all) / L, 0, 1)

with L = ``map_max_low`` (a rigid object rocking or passing, or parallax of near edges
under shake, has a falling 1/f-like spectrum: most energy in the lowest bins). The map is
smoothed over ``map_tau_s`` in scene-fixed coordinates; local maxima above
``map_threshold`` (or ``map_hold`` x it next to a previous detection: hysteresis) are the
candidates. A target moving across the view is seen by the stationary pixels only as its
outline passing, so the strongest local maxima of the map without the fade
(``map_seeds``) are probed each frame with the D direction shapes, and the best probe's
kick contrast is written into the map before the smoothing (``_seed_boost``). Each
candidate is probed the same way for its direction (``_map_candidates``,
``_match_direction``); the probes replace the nearest anchor's operators in the result,
``centre`` is the kick-energy centroid around the peak and ``score`` the map value.

Speed: each frame is reduced, blurred, gain-normalised and written once into a ring buffer
that holds every pixel's four bilinear taps side by side (16 bytes), so all K x N samples of
the window are one ``np.take`` of 16-byte rows; bilinear weights + resampling + weighting +
demeaning + DFT are one (4N x 2F) matrix per direction, applied as one batched matrix
product. What depends only on the stamps' pattern relative to the newest frame (the frames
used, those matrices, the trajectory offsets) is cached while it repeats within the stamps'
float resolution (a steady frame rate), the sample indices while the ego offsets repeat, and
each kick-map frame's whole-pixel-shifted copy while its offset to the newest frame stays;
``_drop_caches`` forgets them all (the result does not change beyond float rounding). Large
per-frame temporaries live in scratch arrays kept between frames (no page faults).
"""

from __future__ import annotations

import collections
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from diver_follow.egomotion import EXCLUDE_RADIUS as EGO_EXCLUDE_RADIUS
from diver_follow.egomotion import METHODS as EGO_METHODS
from diver_follow.egomotion import EgoMotion
from diver_follow.hold import KickHold
from diver_follow.params import ParamSpec

STATUS_OK = "ok"
STATUS_NO_CANDIDATE = "no operator passed the detection threshold"

SCORINGS = ("map", "combined", "ratio", "bhattacharyya")
LAYOUTS = ("grid", "paper")

DETECTOR_PARAMS = [
    ParamSpec("work_width", 192, "width of the working image each frame is reduced to "
              "(cv2.INTER_AREA); the height follows the source aspect ratio (768x576 -> "
              "192x144, an exact factor 4)", "px", 32, 1024),
    ParamSpec("subwindow", 0.08, "subwindow size as a fraction of each working-image "
              "dimension (paper: one fourth, 40x30 on 160x120); the Gaussian sigma is a "
              "quarter of the subwindow", "fraction", 0.02, 0.5),
    ParamSpec("layout", "grid", "operator placement: grid = the directional operators tiled "
              "over anchors_x x anchors_y anchor positions (newest subwindow centres); "
              "paper = the trajectories of the paper's Fig. 4 once over the image",
              choices=LAYOUTS),
    ParamSpec("anchors_x", 12, "anchor columns of the grid layout", "", 1, 32),
    ParamSpec("anchors_y", 9, "anchor rows of the grid layout", "", 1, 32),
    ParamSpec("num_angles", 8, "directions of image motion per speed ring (8: right, "
              "down-right, down, down-left, left, up-left, up, up-right); directions = "
              "1 + num_angles x rings", "", 1, 32),
    ParamSpec("trajectory_lengths", [0.1, 0.05], "grid layout: distance a subwindow travels "
              "over one window, one value per speed ring, as a fraction of the working "
              "width (paper layout: edge to edge, and centre to edge)", "fraction", 0.0, 1.0),
    ParamSpec("window_s", 2.0, "temporal window (its duration is kept at any frame rate; "
              "bin spacing = 1/window_s; the paper's 1.5 s puts 1 Hz between bins)", "s",
              0.5, 10.0),
    ParamSpec("analysis_rate_hz", 10.0, "the uniform analysis grid runs at the frame rate "
              "divided by the largest integer that keeps it at or above this (frames are box-"
              "averaged over that many first); 30 fps -> 10 Hz, 15 fps -> 15 Hz", "Hz", 4.0,
              1000.0),
    ParamSpec("decay_s", 2.0, "time constant of the exponential weighting (recent samples "
              "weigh more)", "s", 0.05, 100.0),
    ParamSpec("band_lo_hz", 1.0, "low edge of the kick band", "Hz", 0.05, 20.0),
    ParamSpec("band_hi_hz", 2.0, "high edge of the kick band", "Hz", 0.1, 30.0),
    ParamSpec("harmonic", True, "also look for the kick's second harmonic (2x the band): "
              "legs kicking in antiphase cancel the fundamental in a window covering both; "
              "kick_hz is then half the peak's frequency"),
    ParamSpec("min_band_bins", 2, "fewest FFT bins the kick band must hold to be resolved",
              "bins", 1, 50),
    ParamSpec("scoring", "map", "candidate selection: ratio = paper mode (a), kick-band "
              "vs higher-band energy; bhattacharyya = paper mode (b), similarity to the "
              "reference spectrum; combined = peak prominence, frame contrast, reference "
              "match, ego-motion and novelty gates on the operators; map = peaks of the "
              "smoothed dense kick map, reported through the nearest anchor's operators "
              "(ours, the default)", choices=SCORINGS),
    ParamSpec("ratio_threshold", 2.0, "kick-band energy / higher-band energy needed (the "
              "score of ratio mode; a gate in combined mode)", "", 0.0, 1e6),
    ParamSpec("similarity_threshold", 0.8, "Bhattacharyya coefficient to the reference "
              "needed (the score of bhattacharyya mode; a gate in combined mode)", "", 0.0,
              1.0),
    ParamSpec("similarity_max_hz", 5.0, "spectra are compared with the reference up to this "
              "frequency (the same bins at any frame rate)", "Hz", 0.5, 100.0),
    ParamSpec("min_amplitude", 0.6, "in-band peak amplitude needed, in percent of the "
              "frame's mean luminance (all modes); also the noise floor of the contrast",
              "%", 0.0, 100.0),
    ParamSpec("min_prominence", 1.6, "combined: in-band peak / largest out-of-band "
              "neighbour bin needed", "", 0.0, 1000.0),
    ParamSpec("min_contrast", 3.0, "combined: the detection threshold on the score = in-band "
              "peak / (median peak over the frame + min_amplitude)", "", 0.0, 1e6),
    ParamSpec("local_ring", 2, "combined: the peak is also compared with the median over the "
              "ring of anchors at this grid distance (0 = off): an extended flicker such as "
              "caustics on the floor is as strong around as at any anchor", "anchors", 0, 8),
    ParamSpec("min_novelty", 0.5, "combined: fraction of the peak not explained by static "
              "texture swept by the trajectory (newest frame alone)", "", 0.0, 1.0),
    ParamSpec("min_persistence_s", 1.0, "combined, grid: an operator is a candidate only once "
              "its 3x3 anchor neighbourhood has passed every gate for this long (a kick lasts; "
              "an object sweeping by is a transient)", "s", 0.0, 10.0),
    ParamSpec("nms_radius", 1, "non-max suppression radius over neighbouring anchors",
              "anchors", 0, 32),
    ParamSpec("max_candidates", 8, "most candidates reported per frame", "", 1, 10000),
    ParamSpec("map_scale", 2, "map: the dense kick map runs on the working image reduced "
              "by this factor (pyrDown steps: 1 = working resolution, 2 = half)", "", 1, 4),
    ParamSpec("map_pool", 1.5, "map: sigma of the spatial pooling of the per-pixel band "
              "energies, in map pixels", "px", 0.3, 10.0),
    ParamSpec("map_tau_s", 0.3, "map: time constant of the exponential smoothing of the "
              "score map (in scene-fixed coordinates: a kick lasts, a transient does not)",
              "s", 0.0, 10.0),
    ParamSpec("map_threshold", 7.0, "map: the detection threshold on the smoothed score",
              "", 0.0, 1e6),
    ParamSpec("map_max_low", 0.45, "map: largest share of the pooled energy below the kick "
              "band; the score fades out from half this share to all of it (a rigid object "
              "passing or rocking, and parallax of near edges under shake, have a falling "
              "1/f-like spectrum; a kick does not)", "", 0.0, 1.0),
    ParamSpec("map_hold", 0.15, "map: hysteresis; a peak within one anchor spacing of a "
              "previous frame's detection needs only this fraction of map_threshold (a "
              "diver once found is held through weaker kicks)", "", 0.0, 1.0),
    ParamSpec("map_centroid_radius", 9.0, "map: a detection's centre is the centroid of the "
              "pooled kick-band energy within this radius (map pixels) of the map peak (0 = "
              "the peak): the peak sits on the sweeping fins at the diver's end, the legs and "
              "the body kicking with them pull the centre toward the diver", "px", 0.0, 50.0),
    ParamSpec("map_seeds", 4, "map: the strongest local maxima of the map without the "
              "low-band fade (a target moving across the stationary pixels) are probed with "
              "the direction shapes each frame; the best probe's kick contrast (in-band peak "
              "over the operators' median, x prominence, x the same low-band fade on the "
              "probe's own spectrum) is written into the map before smoothing, so a diver "
              "swimming along any direction is found where the stationary map sees only his "
              "passing outline (0 = off: the stationary map alone)", "", 0, 32),
    ParamSpec("hold_max_s", 4.0, "map: hold a confirmed kick detection between kicks by "
              "following its region with optical flow (hold.py) for at most this long after "
              "the last kick inside it (0 = off)", "s", 0.0, 60.0),
    ParamSpec("hold_confirm", 3, "map: kick detections near one another within 1 s that "
              "start a hold", "", 1, 100),
    ParamSpec("ego_motion", True, "compensate the camera's own motion (global image shift "
              "measured on the reduced image, see ego_method)"),
    ParamSpec("ego_method", "pc", "how the camera's shift is measured (egomotion.py): pc = "
              "phase correlation of the whole frame, which follows the most textured mover "
              "(the diver, a near particle, a passing object); lk = Lucas-Kanade on the "
              "best-textured point of each of 8x6 cells, the shift most of them agree on, "
              "the previous frame's detections left out, no shift when too few agree (haze): "
              "half the error against the true camera motion and not pulled by the diver, "
              "but not the default, because the map then detects a rigid textured object "
              "crossing the view, which pc hides by following it", choices=EGO_METHODS),
    ParamSpec("ego_min_response", 0.05, "phase-correlation peak response below which a "
              "frame's shift is taken as zero", "", 0.0, 1.0),
    ParamSpec("ego_max_shift", 1.0, "largest compensated image shift over one window, as a "
              "fraction of the working width (larger shifts saturate)", "fraction", 0.0, 1.0),
]

# Fields whose change alters geometry, buffers or the meaning of buffered frames: reset.
_RESET_FIELDS = ("scoring", "map_scale", "analysis_rate_hz", "work_width", "subwindow",
                 "layout", "anchors_x", "anchors_y", "num_angles", "trajectory_lengths",
                 "window_s", "ego_motion", "ego_method", "ego_max_shift")


@dataclass(frozen=True)
class DetectorConfig:
    """Immutable detector settings; fields are exactly the ``DETECTOR_PARAMS`` names."""

    work_width: int = 192
    subwindow: float = 0.08
    layout: str = "grid"
    anchors_x: int = 12
    anchors_y: int = 9
    num_angles: int = 8
    trajectory_lengths: tuple = (0.1, 0.05)
    window_s: float = 2.0
    analysis_rate_hz: float = 10.0
    decay_s: float = 2.0
    band_lo_hz: float = 1.0
    band_hi_hz: float = 2.0
    harmonic: bool = True
    min_band_bins: int = 2
    scoring: str = "map"
    ratio_threshold: float = 2.0
    similarity_threshold: float = 0.8
    similarity_max_hz: float = 5.0
    min_amplitude: float = 0.6
    min_prominence: float = 1.6
    min_contrast: float = 3.0
    local_ring: int = 2
    min_novelty: float = 0.5
    min_persistence_s: float = 1.0
    nms_radius: int = 1
    max_candidates: int = 8
    map_scale: int = 2
    map_pool: float = 1.5
    map_tau_s: float = 0.3
    map_threshold: float = 7.0
    map_max_low: float = 0.45
    map_hold: float = 0.15
    map_centroid_radius: float = 9.0
    map_seeds: int = 4
    hold_max_s: float = 4.0
    hold_confirm: int = 3
    ego_motion: bool = True
    ego_method: str = "pc"
    ego_min_response: float = 0.05
    ego_max_shift: float = 1.0

    def check(self) -> None:
        """Cross-field rules; raises ValueError with the reason."""
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout: {self.layout!r} is not one of {', '.join(LAYOUTS)}")
        if self.scoring not in SCORINGS:
            raise ValueError(f"scoring: {self.scoring!r} is not one of {', '.join(SCORINGS)}")
        if self.ego_method not in EGO_METHODS:
            raise ValueError(f"ego_method: {self.ego_method!r} is not one of "
                             f"{', '.join(EGO_METHODS)}")
        if not self.band_lo_hz < self.band_hi_hz:
            raise ValueError(f"band_lo_hz ({self.band_lo_hz:g}) must be below band_hi_hz "
                             f"({self.band_hi_hz:g})")
        if not self.band_hi_hz < self.similarity_max_hz:
            raise ValueError(f"similarity_max_hz ({self.similarity_max_hz:g}) must be above "
                             f"band_hi_hz ({self.band_hi_hz:g})")
        # Bins are 1/window_s apart: the band must be wide enough for min_band_bins of them.
        width = self.band_hi_hz - self.band_lo_hz
        need = (self.min_band_bins - 1) / width if self.min_band_bins > 1 else 0.0
        if self.window_s < need - 1e-9:
            raise ValueError(f"window_s ({self.window_s:g} s) gives {1 / self.window_s:.2f} Hz "
                             f"bins: fewer than min_band_bins={self.min_band_bins} in the "
                             f"{self.band_lo_hz:g}-{self.band_hi_hz:g} Hz band; use window_s "
                             f">= {need:.2f} s")
        if self.window_s * self.band_lo_hz < 1.0 - 1e-9:
            raise ValueError(f"window_s ({self.window_s:g} s) must hold at least one period of "
                             f"band_lo_hz ({self.band_lo_hz:g} Hz)")
        if self.layout == "grid" and self.anchors_x * self.anchors_y * self.num_directions > 20000:
            raise ValueError("anchors_x x anchors_y x directions exceeds 20000 operators")
        if any(not (0.0 <= v <= 1.0) for v in self.trajectory_lengths):
            raise ValueError("trajectory_lengths: each value must be in [0, 1]")

    @property
    def num_directions(self) -> int:
        rings = 2 if self.layout == "paper" else len(self.trajectory_lengths)
        return 1 + self.num_angles * rings


# --------------------------------------------------------------------------- results


@dataclass(eq=False)
class SpectraResult:
    """One frame's detector output (K operators, F frequency bins, C candidates)."""

    stamp: float            # seconds, newest frame
    image_size: tuple       # (width, height) of the source image
    freqs: np.ndarray       # (F,) float32 Hz, bin frequencies, DC removed, up to Nyquist
    start: np.ndarray       # (K,2) float32 source px: oldest sample position in the window
    end: np.ndarray         # (K,2) float32 newest sample position
    centre: np.ndarray      # (K,2) float32 newest subwindow centre (map-mode candidates:
    #                         the kick-map peak they stand for)
    direction: np.ndarray   # (K,) int32 index of the direction (0..D-1)
    velocity: np.ndarray    # (K,2) float32 unit image-motion vector ((0,0) toward/away)
    amplitude: np.ndarray   # (K,F) float32 amplitude spectra (% of mean luminance)
    band_energy: np.ndarray  # (K,) float32 energy in the kick band
    ratio: np.ndarray       # (K,) float32 kick-band energy / higher-band energy
    similarity: np.ndarray  # (K,) float32 Bhattacharyya coefficient to the reference
    kick_hz: np.ndarray     # (K,) float32 frequency of the in-band peak
    score: np.ndarray       # (K,) float32 final detection score (higher = more diver-like)
    candidates: np.ndarray  # (C,) int32 indices into K, best first, passing the threshold
    frame_rate: float       # measured from stamps
    status: str             # "ok" or the reason there are no detections
    maps: dict | None = None  # only with DirectionalDetector.keep_maps (map mode): cue name
    #                         -> 2-D float32 array over the whole source image on a regular
    #                         grid, pixel (i, j) = source ((j+0.5) W/map_w, (i+0.5) H/map_h);
    #                         "score" = the final map the candidates are thresholded on;
    #                         NaN = a place not scored in this frame


@dataclass(frozen=True)
class Direction:
    """One directional operator shape (the same for every anchor).

    ``start``/``end`` are in fractions of the image (x / width, y / height): for the paper
    layout the absolute Fig. 4 positions, for the grid layout relative to the anchor (the
    end, at (0, 0)) over one window.
    """

    index: int
    name: str
    velocity: tuple          # unit image-motion vector, (0, 0) for toward/away
    start: tuple
    end: tuple


@dataclass(frozen=True)
class Reference:
    """A reference amplitude spectrum (Hz, amplitude) plus free-form metadata."""

    freqs: np.ndarray
    amplitude: np.ndarray
    meta: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- geometry

_ANGLE_NAMES8 = ("right", "down-right", "down", "down-left", "left", "up-left", "up",
                 "up-right")
_PAPER_CROSS8 = ("left-to-right", "top-left-to-bottom-right", "top-to-bottom",
                 "top-right-to-bottom-left", "right-to-left", "bottom-right-to-top-left",
                 "bottom-to-top", "bottom-left-to-top-right")
_MAP_BORDER = 2  # kick-map pixels at each image border that never detect
_NO_SHIFT = np.iinfo(np.int64).min  # "no shifted copy kept" (see DirectionalDetector._alloc)
# directions whose probe merit is at least this fraction of the best are told apart by
# _match_direction (0.3 measured best of 0.15-0.7 on the moving-patch tests, before the
# border and map-coordinate fixes)
_MATCH_FRACTION = 0.3
# Probe anchors around a map peak or seed, in map px: a plus of five two map px apart (the
# peak of the smoothed stationary map lags a moving target: its pixels saw the target
# longest where it has been). Measured on the moving-patch tests (17 directions x 4 scene
# seeds, 1088 settled frames): the same finds as a 3x3 grid (1032) with the right
# direction more often (968 against 954), at 5/9 of its cost; for the seeds, one position
# alone lost half of direction 7's frames.
_PROBE_GRID = (np.array([0.0, -2.0, 2.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, -2.0, 2.0]))
_S_MAX = 1.25  # trajectories are followed back to 1.25 windows (bracketing frames)


def _angle_name(j: int, n: int) -> str:
    return _ANGLE_NAMES8[j] if n == 8 else f"angle-{360.0 * j / n:g}deg"


def _box_unit(theta: float) -> tuple[float, float]:
    """Direction theta in normalised image coords, scaled to touch the unit box."""
    c, s = math.cos(theta), math.sin(theta)
    m = max(abs(c), abs(s))
    return c / m, s / m


@dataclass(frozen=True)
class _Geometry:
    """Operators on the working image (all positions in working px)."""

    src_size: tuple          # (W, H) source
    work_size: tuple         # (w, h) working
    sigma: tuple             # Gaussian sigma (x, y), working px
    ksize: tuple
    anchors: np.ndarray      # (A, 2) int anchor positions (grid) or (1, 2) zeros (paper)
    grid_shape: tuple        # (ny, nx) of the anchors
    end_off: np.ndarray      # (D, 2) int newest position relative to the anchor
    disp: np.ndarray         # (D, 2) float start->end displacement over one window
    unit: np.ndarray         # (D, 2) float unit velocity
    names: tuple
    ego_lim: int             # largest compensated shift over a window, working px

    @property
    def num_dirs(self) -> int:
        return len(self.names)

    @property
    def num_ops(self) -> int:
        return len(self.anchors) * self.num_dirs


def _directions_spec(cfg: DetectorConfig, w: float, h: float):
    """(names, end offset from anchor, displacement) of the D directions, working px."""
    n = cfg.num_angles
    names, ends, disps = [], [], []
    if cfg.layout == "paper":
        sw, sh = cfg.subwindow * w, cfg.subwindow * h
        cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
        hx, hy = max(w / 2.0 - sw / 2.0, 0.0), max(h / 2.0 - sh / 2.0, 0.0)
        for ring in (0, 1):
            for j in range(n):
                ux, uy = _box_unit(2 * math.pi * j / n)
                if ring == 0:  # edge to edge through the centre
                    start = (cx - ux * hx, cy - uy * hy)
                    end = (cx + ux * hx, cy + uy * hy)
                    names.append(_PAPER_CROSS8[j] if n == 8 else f"cross-{_angle_name(j, n)}")
                else:  # from the centre out to the edge
                    start = (cx, cy)
                    end = (cx + ux * hx, cy + uy * hy)
                    names.append(f"{_angle_name(j, n)}-from-centre")
                ends.append(end)
                disps.append((end[0] - start[0], end[1] - start[1]))
        names.append("toward-away")
        ends.append((cx, cy))
        disps.append((0.0, 0.0))
    else:
        for length in cfg.trajectory_lengths:
            for j in range(n):
                th = 2 * math.pi * j / n
                d = length * w
                names.append(f"{_angle_name(j, n)}@{length:g}")
                ends.append((0.0, 0.0))
                disps.append((d * math.cos(th), d * math.sin(th)))
        names.append("toward-away")
        ends.append((0.0, 0.0))
        disps.append((0.0, 0.0))
    disp = np.array(disps, np.float64).reshape(-1, 2)
    disp[np.abs(disp) < 1e-9] = 0.0
    return tuple(names), np.array(ends, np.float64).reshape(-1, 2), disp


def _build_geometry(cfg: DetectorConfig, width: int, height: int) -> _Geometry:
    ww = int(cfg.work_width)
    wh = max(8, int(round(ww * height / float(width))))
    names, ends, disp = _directions_spec(cfg, ww, wh)
    if cfg.layout == "paper":
        anchors = np.zeros((1, 2), np.int64)
        grid = (1, 1)
        end_off = np.rint(ends).astype(np.int64)
    else:
        xs = np.floor((np.arange(cfg.anchors_x) + 0.5) * ww / cfg.anchors_x).astype(np.int64)
        ys = np.floor((np.arange(cfg.anchors_y) + 0.5) * wh / cfg.anchors_y).astype(np.int64)
        gy, gx = np.meshgrid(ys, xs, indexing="ij")
        anchors = np.stack([gx.ravel(), gy.ravel()], axis=1)
        grid = (cfg.anchors_y, cfg.anchors_x)
        end_off = np.zeros_like(np.rint(ends).astype(np.int64))
    norm = np.hypot(disp[:, 0], disp[:, 1])
    unit = np.where(norm[:, None] > 0, disp / np.maximum(norm, 1e-12)[:, None], 0.0)
    ego_lim = int(math.ceil(cfg.ego_max_shift * ww)) if cfg.ego_motion else 0
    sx, sy = cfg.subwindow * ww / 4.0, cfg.subwindow * wh / 4.0
    sx, sy = max(sx, 0.3), max(sy, 0.3)
    ksize = (2 * int(math.ceil(3 * sx)) + 1, 2 * int(math.ceil(3 * sy)) + 1)
    return _Geometry(src_size=(int(width), int(height)), work_size=(ww, wh), sigma=(sx, sy),
                     ksize=ksize, anchors=anchors, grid_shape=grid, end_off=end_off,
                     disp=disp, unit=unit, names=names, ego_lim=ego_lim)


def direction_set(cfg: DetectorConfig, width: int = 768, height: int = 576) -> list[Direction]:
    """The D operator shapes of ``cfg`` (see ``Direction``), for an image of that size."""
    g = _build_geometry(cfg, width, height)
    ww, wh = g.work_size
    out = []
    for d, name in enumerate(g.names):
        ex, ey = g.end_off[d]
        dx, dy = g.disp[d]
        out.append(Direction(index=d, name=name,
                             velocity=(float(g.unit[d, 0]), float(g.unit[d, 1])),
                             start=(float((ex - dx) / ww), float((ey - dy) / wh)),
                             end=(float(ex / ww), float(ey / wh))))
    return out


# --------------------------------------------------------------------------- spectra maths


def bhattacharyya(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Bhattacharyya coefficient of amplitude spectra ``p`` (..., F) and ``q`` (F,).

    Both are treated as distributions (normalised to unit sum, negatives clipped to 0):
    sum_i sqrt(p_i q_i) / sqrt(sum p * sum q); 1 = same shape, 0 = disjoint support or an
    all-zero spectrum.
    """
    p = np.maximum(np.asarray(p, np.float32), 0.0)
    q = np.maximum(np.asarray(q, np.float64), 0.0)
    qs = float(q.sum())
    if qs <= 0:
        return np.zeros(p.shape[:-1], np.float32)
    num = np.sqrt(p) @ np.sqrt(q / qs).astype(np.float32)
    ps = p.sum(axis=-1)
    bc = num / np.sqrt(np.maximum(ps, 1e-30))
    return np.clip(np.where(ps > 0, bc, 0.0), 0.0, 1.0).astype(np.float32)


def _bhattacharyya_t(pt: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``bhattacharyya`` of the columns of ``pt`` (F, K, amplitudes: >= 0) with ``q``
    (F,), as (K,) float32."""
    q = np.maximum(np.asarray(q, np.float64), 0.0)
    qs = float(q.sum())
    if qs <= 0:
        return np.zeros(pt.shape[1], np.float32)
    p = pt if pt.dtype == np.float32 else pt.astype(np.float32)      # amplitudes: >= 0
    num = np.sqrt(q / qs).astype(np.float32) @ np.sqrt(p)
    ps = p.sum(axis=0)
    bc = num / np.sqrt(np.maximum(ps, np.float32(1e-30)))          # >= 0
    return np.minimum(np.where(ps > 0, bc, np.float32(0.0)), np.float32(1.0))


def _dft_matrix(m: int, dt: float, decay_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(M x 2F) weighting + demeaning + real DFT on the uniform grid, and the bin freqs."""
    nb = m // 2
    age = (m - 1 - np.arange(m)) * dt
    w = np.exp(-age / decay_s)
    w = w / w.sum()
    # z = w * (y - w.y): demean with the same weights (no DC leakage into low bins).
    c = np.diag(w) - np.outer(w, w)                      # (M, M), z = c @ y
    k = np.arange(1, nb + 1)
    ang = 2.0 * np.pi * np.outer(np.arange(m), k) / m     # (M, F)
    scale = np.where(2 * k == m, 1.0, 2.0)               # one-sided amplitude
    dft = np.concatenate([np.cos(ang) * scale, -np.sin(ang) * scale], axis=1)
    return c.T @ dft, k / (m * dt)


def _interp_matrix(t_frames: np.ndarray, t_grid: np.ndarray) -> np.ndarray:
    """(M x N) linear interpolation from samples at ``t_frames`` onto ``t_grid``."""
    n = len(t_frames)
    m = len(t_grid)
    r = np.zeros((m, n))
    if n == 1:
        r[:, 0] = 1.0
        return r
    i = np.clip(np.searchsorted(t_frames, t_grid, side="right") - 1, 0, n - 2)
    span = t_frames[i + 1] - t_frames[i]
    a = np.clip((t_grid - t_frames[i]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    a = np.where(a < 1e-6, 0.0, np.where(a > 1 - 1e-6, 1.0, a))   # grid on a frame: 1 tap
    rows = np.arange(m)
    r[rows, i] = 1.0 - a
    r[rows, i + 1] += a
    return r


def _synthetic_kick_spectra(cfg: DetectorConfig, m: int, dt: float) -> np.ndarray:
    """Mean amplitude spectrum of pure kicks across the band, on the uniform grid (F,)."""
    spec, _ = _dft_matrix(m, dt, cfg.decay_s)
    t = np.arange(m) * dt
    fk = np.linspace(cfg.band_lo_hz, cfg.band_hi_hz, 9)
    if cfg.harmonic:  # antiphase legs: the second harmonic alone
        fk = np.concatenate([fk, 2 * fk[2 * fk < 0.5 / dt]])
    ph = np.linspace(0.0, 2 * np.pi, 6, endpoint=False)
    sig = np.sin(2 * np.pi * fk[:, None, None] * t[None, None, :] + ph[None, :, None])
    x = sig.reshape(-1, m) @ spec
    nb = spec.shape[1] // 2
    return np.hypot(x[:, :nb], x[:, nb:]).mean(axis=0)


# --------------------------------------------------------------------------- detector


def _shift_sub(src: np.ndarray, fx: float, fy: float, dst: np.ndarray,
               delta: float = 0.0) -> None:
    """dst(x, y) = src(x + fx, y + fy) + delta for 0 <= fx, fy < 1: bilinear, replicated
    border. A 2x2 correlation (cv2.filter2D) rather than cv2.warpAffine: OpenCV 4.x's
    warpAffine quantises the bilinear weights to 1/32 px (errors up to ~1 % of the signal),
    5.x does not; filter2D is exact float in both (and faster)."""
    k = np.array([[(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy)],
                  [(1.0 - fx) * fy, fx * fy]], np.float32)
    cv2.filter2D(src, -1, k, dst=dst, anchor=(0, 0), delta=delta,
                 borderType=cv2.BORDER_REPLICATE)


def _shift_int(src: np.ndarray, dx: int, dy: int, dst: np.ndarray | None = None) -> np.ndarray:
    """dst[y, x] = src[clip(y + dy, 0, h - 1), clip(x + dx, 0, w - 1)]: a whole-pixel shift
    with replicated border (exact copies, cv2.copyMakeBorder of the part that stays)."""
    h, w = src.shape
    x0, x1 = min(max(dx, 0), w - 1), max(min(w + dx, w), 1)
    y0, y1 = min(max(dy, 0), h - 1), max(min(h + dy, h), 1)
    left, top = min(max(-dx, 0), w - 1), min(max(-dy, 0), h - 1)
    right, bottom = w - left - (x1 - x0), h - top - (y1 - y0)
    out = cv2.copyMakeBorder(src[y0:y1, x0:x1], top, bottom, left, right,
                             cv2.BORDER_REPLICATE, dst=dst)
    if dst is not None and out is not dst:     # (OpenCV writes into a matching dst)
        dst[...] = out
    return out


def _low_fade(low, limit: float):
    """The low-band fade of the map mode: 1 up to half of ``limit`` (``map_max_low``) of
    the energy below the kick band, falling linearly to 0 at ``limit``."""
    lim = max(limit, 1e-6)
    return np.clip(2.0 * (lim - low) / lim, 0.0, 1.0)


def _median(v: np.ndarray) -> float:
    """``float(np.median(v))`` of a 1-D float array (the same partition and mean), without
    np.median's per-call overhead."""
    n = v.size
    h = n // 2
    part = np.partition(v, h)          # part[:h] <= part[h] <= part[h + 1:]; NaNs at the end
    if np.isnan(part[h:].max()):
        return float("nan")
    if n % 2:
        return float(part[h:h + 1].mean())
    return float(np.array([part[:h].max(), part[h]]).mean())


def _as_slice(ix: np.ndarray):
    """A run of consecutive indices as a slice (a view when indexing), else the indices."""
    ix = np.asarray(ix)
    if len(ix) and int(ix[-1]) - int(ix[0]) + 1 == len(ix) and np.all(np.diff(ix) == 1):
        return slice(int(ix[0]), int(ix[-1]) + 1)
    return ix


# Frames are gain-normalised to a mean of 100; the operators' ring buffer stores them minus
# this level. The spectra do not change (the weighted demeaning removes any constant), but
# the float32 products no longer carry the large common level: smaller rounding errors.
_LEVEL = 100.0


@dataclass(eq=False)
class _Timing:
    """Per-timing tables of ``DirectionalDetector._timing_tables``."""

    m: int
    dt: float
    rel: np.ndarray          # (n,) newest stamp - window stamps (the cache key)
    used: np.ndarray         # indices into the window's frames that the grid uses
    lmat: np.ndarray         # (N, 2F) float32 resampling + weighting + demeaning + DFT
    r: np.ndarray            # (D, N, 2) int trajectory offsets (floor)
    frac: np.ndarray         # (D, N, 2) float32 sub-pixel parts
    wmat: np.ndarray         # (D, 4N, 2F) float32 bilinear taps x lmat
    rel0: np.ndarray         # (D, A, N) flat anchor + trajectory offsets (no ego, unclipped)
    margin: float            # smallest distance of a moving sample position from a whole px
    s_margin: float          # smallest distance (s) of a moving sample's s from its clip bounds


class DirectionalDetector:
    """Sliding-window directional Fourier detector (see the module docstring)."""

    def __init__(self, cfg: DetectorConfig | None = None, reference=None):
        self.cfg = cfg if cfg is not None else DetectorConfig()
        self.cfg.check()
        self._reference: Reference | None = None
        self._ref_cache: tuple | None = None
        self.set_reference(reference)
        self._geo: _Geometry | None = None
        self.timing: dict[str, float] = {}
        self.keep_maps = False   # True: map-mode results carry SpectraResult.maps
        self.reset()

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget all frames (bootstrap again); keeps config, reference and geometry."""
        self._count = 0
        self._head = -1
        self._stamps = None
        self._egoi = None
        self._buf = None
        self._ws = {}           # scratch arrays (see _work)
        self._tcache = None     # per-timing tables (see _timing_tables)
        self._dcache = None     # per ego-offset sample indices (see _sample_indices)
        self._mcache = None     # kick-map view mask per ego-offset extent
        self._egom = EgoMotion(self.cfg.ego_method, self.cfg.ego_min_response)
        self._hold = KickHold(self.cfg.hold_max_s, self.cfg.hold_confirm)
        self._hold_dir = 0
        self._ego_exclude: list = []
        self._ego = np.zeros(2)
        self._last_stamp = None
        self._bootstrapped = False
        self._m = None
        self._q = 1
        self._persist = None
        self._map_centres = {}
        self._probes = {}
        self._seeds: list = []   # this frame's directional seeds: (map x, map y, evidence)
        self._probe_tab = None
        self._map_metrics = {}
        self._map_prev = []
        self._recent = collections.deque(maxlen=8)
        self.last_status = "bootstrapping"
        self.last_metrics: dict[str, np.ndarray] = {}
        if self._geo is not None:
            self._alloc(self._initial_capacity())

    def set_config(self, cfg: DetectorConfig) -> None:
        """Swap the config; a change of geometry or window resets, thresholds do not."""
        cfg.check()
        old, self.cfg = self.cfg, cfg
        if any(getattr(old, f) != getattr(cfg, f) for f in _RESET_FIELDS):
            self._geo = None
            self.reset()
        self._ref_cache = None
        self._mask_cache = None
        self._tcache = self._dcache = self._mcache = None   # decay_s, bands: not reset fields

    def set_reference(self, reference) -> None:
        """Reference spectrum: a ``Reference``, a (freqs, amplitude) pair, or None (a
        synthetic kick spectrum across the band, computed for the current window)."""
        if reference is None:
            self._reference = None
        elif isinstance(reference, Reference):
            self._reference = _checked_reference(reference.freqs, reference.amplitude,
                                                 reference.meta)
        else:
            freqs, amp = reference
            self._reference = _checked_reference(freqs, amp, {})
        self._ref_cache = None

    @property
    def reference(self) -> Reference | None:
        return self._reference

    def directions(self) -> list[Direction]:
        """The D direction shapes (names, unit velocities, start/end as image fractions)."""
        size = self._geo.src_size if self._geo is not None else (768, 576)
        return direction_set(self.cfg, *size)

    def operators(self) -> dict[str, np.ndarray] | None:
        """Current per-operator geometry in source px (None before the first frame):
        ``start``/``end`` over a full window, ``direction``, ``velocity``, ``anchor``."""
        g = self._geo
        if g is None:
            return None
        end_w = (g.anchors[:, None, :] + g.end_off[None]).reshape(-1, 2).astype(np.float64)
        start_w = end_w - np.tile(g.disp, (len(g.anchors), 1))
        return {"start": self._to_src(start_w), "end": self._to_src(end_w),
                "direction": np.tile(np.arange(g.num_dirs, dtype=np.int32), len(g.anchors)),
                "velocity": np.tile(g.unit, (len(g.anchors), 1)).astype(np.float32),
                "anchor": np.repeat(np.arange(len(g.anchors), dtype=np.int32), g.num_dirs)}

    # ------------------------------------------------------------------ buffers
    def _initial_capacity(self) -> int:
        return int(math.ceil(self.cfg.window_s * 1.2 * 15.0)) + 4

    def _alloc(self, cap: int) -> None:
        g = self._geo
        ww, wh = g.work_size
        self._cap = cap
        ones = np.ones((wh, ww), np.float32)
        norm = cv2.GaussianBlur(ones, g.ksize, g.sigma[0], sigmaY=g.sigma[1],
                                borderType=cv2.BORDER_CONSTANT)
        self._inv_norm = (1.0 / np.maximum(norm, 1e-6)).astype(np.float32)
        hw = ww * wh
        # The ring buffer of sampled frames, stored as the four bilinear taps of every pixel
        # (flat offsets 0, 1, ww, ww + 1 within its frame): one 16-byte gather per sample.
        # Channel 0 is the frame itself minus _LEVEL (``_buf``).
        self._quad = np.zeros((cap, hw, 4), np.float32)
        self._qc = self._quad.view(np.complex128).reshape(-1)
        self._buf = self._quad[:, :, 0].reshape(cap, wh, ww)
        self._store = np.zeros(hw + ww + 1, np.float32)   # the newest frame, zero tail
        s = self._store
        self._store_taps = [s[o:o + hw].reshape(wh, ww) for o in (0, 1, ww, ww + 1)]
        self._anchor_flat = (g.anchors[:, 1] * ww + g.anchors[:, 0]).astype(np.int32)
        self._stamps = np.zeros(cap)
        self._egoi = np.zeros((cap, 2), np.int64)
        mw, mh = ww, wh
        for _ in range(self.cfg.map_scale - 1):
            mw, mh = (mw + 1) // 2, (mh + 1) // 2
        self._msize = (mw, mh)
        self._mbuf = np.zeros((cap, mh, mw), np.float32)
        self._megoi = np.zeros((cap, 2), np.int64)
        # each map frame shifted by its whole-pixel ego offset relative to the newest frame,
        # kept with that offset: reused while the offset stays (the newest frame's whole-pixel
        # offset unchanged)
        self._mshift = np.zeros((cap, mh, mw), np.float32)
        self._mshift_de = np.full((cap, 2), _NO_SHIFT, np.int64)
        self._map_ema = None
        self._map_egoi = None
        self._count = 0
        self._head = -1

    def _grow(self) -> None:
        order = self._order()
        quad, stamps, egoi = self._quad[order], self._stamps[order], self._egoi[order]
        mbuf, megoi = self._mbuf[order], self._megoi[order]
        ema, ema_egoi = self._map_ema, self._map_egoi
        n = len(order)
        self._alloc(self._cap * 2)
        self._quad[:n], self._stamps[:n], self._egoi[:n] = quad, stamps, egoi
        self._mbuf[:n], self._megoi[:n] = mbuf, megoi
        self._map_ema, self._map_egoi = ema, ema_egoi
        self._count, self._head = n, n - 1

    def _drop_caches(self) -> None:
        """Forget every table cached between frames (the next frame recomputes them from
        scratch; its result must not change beyond float rounding)."""
        self._tcache = self._dcache = self._mcache = None
        self._mask_cache = self._ref_cache = self._kb_cache = self._gcache = None
        if self._buf is not None:
            self._mshift_de[:] = _NO_SHIFT

    def _work(self, name: str, shape: tuple, dtype=np.float32) -> np.ndarray:
        """A scratch array kept between frames (large per-frame temporaries would otherwise
        be fresh memory every frame: page faults). Never part of a result."""
        a = self._ws.get(name)
        if a is None or a.shape != shape or a.dtype != dtype:
            a = self._ws[name] = np.empty(shape, dtype)
        return a

    def _order(self) -> np.ndarray:
        """Slots oldest -> newest."""
        n = self._count
        return (self._head - n + 1 + np.arange(n)) % self._cap

    # ------------------------------------------------------------------ per frame
    def process(self, luminance: np.ndarray, stamp: float) -> SpectraResult | None:
        """Add one frame (HxW uint8/float luminance, stamp in s). None while bootstrapping
        (and for a frame repeating the previous stamp), else this frame's result."""
        tic = time.perf_counter
        t0 = tic()
        img = np.asarray(luminance)
        if img.ndim == 3 and img.shape[2] == 1:
            img = img[:, :, 0]
        if img.ndim != 2 or img.shape[0] < 8 or img.shape[1] < 8:
            raise ValueError(f"luminance must be an HxW image (at least 8x8), got shape "
                             f"{img.shape}")
        if img.dtype != np.uint8 and img.dtype != np.float32:
            img = img.astype(np.float32)
        stamp = float(stamp)
        if not math.isfinite(stamp):
            raise ValueError(f"stamp must be finite, got {stamp!r}")
        cfg = self.cfg
        h, w = img.shape
        if self._geo is None or self._geo.src_size != (w, h):
            self._geo = _build_geometry(cfg, w, h)
            self.reset()
        elif self._last_stamp is not None:
            if stamp < self._last_stamp:          # bag loop / clock jump back
                self.reset()
            elif stamp == self._last_stamp:       # duplicate frame
                return None
            elif stamp - self._last_stamp > cfg.window_s:  # nothing left to interpolate
                self.reset()
        g = self._geo
        ww, wh = g.work_size
        t1 = tic()

        # Reduce once; measure the camera's shift against the previous reduced frame.
        red = cv2.resize(img, (ww, wh), interpolation=cv2.INTER_AREA)
        if red.dtype != np.float32:
            red = red.astype(np.float32)
        if cfg.ego_motion:
            # on the half-size reduced image (cheap; shift x2); with ego_method lk the
            # previous frame's detections are left out (egomotion.py)
            self._egom.min_response = cfg.ego_min_response
            d = self._egom.update(cv2.pyrDown(red), self._ego_exclude)
            if d is not None:
                self._ego += (2.0 * d[0], 2.0 * d[1])
        mean = float(red.mean())
        red = red * np.float32(100.0 / mean if mean > 1e-6 else 1.0)
        # Normalised convolution: the Gaussian mean over the part of the window inside the
        # image (a replicated border would let the edge column dominate near the edges).
        blur = cv2.GaussianBlur(red, g.ksize, g.sigma[0], sigmaY=g.sigma[1],
                                borderType=cv2.BORDER_CONSTANT)
        blur *= self._inv_norm
        q = self._q
        self._recent.append(blur)
        if q > 1 and len(self._recent) >= 2:  # box anti-alias filter before decimation
            blur = sum(list(self._recent)[-q:]) * np.float32(1.0 / min(q, len(self._recent)))
        # Store shifted by the fractional ego offset (scene-aligned sub-pixel grid).
        if self._count == self._cap:
            order = self._order()
            # keep the oldest frame while the second oldest is still inside the window
            if stamp - self._stamps[order[1]] < cfg.window_s * 1.2:
                self._grow()
        slot = (self._head + 1) % self._cap
        fl = np.floor(self._ego)
        fx, fy = self._ego - fl
        _shift_sub(blur, fx, fy, self._store_taps[0], -_LEVEL)
        qv = self._quad[slot].reshape(wh, ww, 4)
        out = cv2.merge(self._store_taps, dst=qv)
        if out is not qv:                          # (OpenCV writes into a matching dst)
            qv[...] = out
        if cfg.scoring == "map":
            small = red
            for _ in range(cfg.map_scale - 1):
                small = cv2.pyrDown(small)
            em = self._ego / float(2 ** (cfg.map_scale - 1))
            flm = np.floor(em)
            fmx, fmy = em - flm
            _shift_sub(small, fmx, fmy, self._mbuf[slot])
            self._megoi[slot] = flm.astype(np.int64)
            self._mshift_de[slot] = _NO_SHIFT
        self._head = slot
        self._count = min(self._count + 1, self._cap)
        self._stamps[slot] = stamp
        self._egoi[slot] = fl.astype(np.int64)
        self._frame_dt = stamp - self._last_stamp if self._last_stamp is not None else 0.0
        self._last_stamp = stamp
        t2 = tic()

        res = self._analyse(stamp, (fx, fy), tic)
        if res is not None and cfg.hold_max_s > 0 and cfg.scoring == "map":
            self._apply_hold(img, stamp, res)
        # (x, y, r) in half-size px: whatever kicks there must not count as the camera
        self._ego_exclude = [] if (res is None or not cfg.ego_motion
                                   or cfg.ego_method == "pc") else [
            (x * 0.5 * ww / w, y * 0.5 * wh / h, EGO_EXCLUDE_RADIUS * 0.5 * ww)
            for x, y in res.centre[res.candidates]]
        t3 = tic()
        self.timing = {"convert": t1 - t0, "reduce": t2 - t1, **self._stage, "total": t3 - t0}
        return res

    def _kick_box(self, k: int, res: SpectraResult) -> tuple[float, float, float, float, float]:
        """(x, y, w, h, score) in source px of candidate ``k``: its centre and the bounding
        box of the smoothed map's blob above half its peak (map mode), else a subwindow."""
        w, h = res.image_size
        x, y = (float(v) for v in res.centre[k])
        smap = self._map_ema
        bw = bh = 0.25 * min(w, h)
        if self.cfg.scoring == "map" and smap is not None:
            mh, mw = smap.shape
            mx = min(mw - 1, max(0, int(round(x * mw / w - 0.5))))
            my = min(mh - 1, max(0, int(round(y * mh / h - 0.5))))
            peak = float(smap[my, mx])
            if peak > 0:
                mask = (smap >= 0.5 * peak).astype(np.uint8)
                _, lab, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
                if lab[my, mx] > 0:
                    _, _, cw, ch, _ = stats[lab[my, mx]]
                    bw, bh = 1.5 * cw * w / mw, 1.5 * ch * h / mh
        lo, hi = 0.08 * min(w, h), 0.6 * max(w, h)
        return (x, y, min(hi, max(lo, bw)), min(hi, max(lo, bh)), float(res.score[k]))

    def _apply_hold(self, img: np.ndarray, stamp: float, res: SpectraResult) -> None:
        """Add the held region (``KickHold``) to ``res`` as a candidate when it has no kick
        inside it: on the nearest free anchor's operator in the direction of the last
        kick, last in rank (map mode)."""
        hold, cfg = self._hold, self.cfg
        hold.max_s, hold.confirm = cfg.hold_max_s, cfg.hold_confirm
        kicks = [self._kick_box(int(k), res) for k in res.candidates]
        if len(res.candidates):
            self._hold_dir = int(res.direction[res.candidates[0]])
        st = hold.step(img, stamp, kicks)
        if st is None:
            return
        g = self._geo
        w, h = res.image_size
        sx, sy = g.work_size[0] / w, g.work_size[1] / h
        used = set(int(k) // g.num_dirs for k in res.candidates)
        dist = np.hypot(g.anchors[:, 0] - st.cx * sx, g.anchors[:, 1] - st.cy * sy)
        dist[list(used)] = np.inf
        a = int(np.argmin(dist))
        if not np.isfinite(dist[a]):
            return
        k = a * g.num_dirs + min(self._hold_dir, g.num_dirs - 1)
        age = max(0.0, stamp - st.kick_stamp)
        res.centre[k] = (st.cx, st.cy)
        res.score[k] = np.float32(st.kick_score * max(0.1, 1.0 - age / cfg.hold_max_s))
        res.candidates = np.append(res.candidates, np.int32(k)).astype(np.int32)
        if res.status == STATUS_NO_CANDIDATE:
            res.status = STATUS_OK

    def _timing_grid(self, t: np.ndarray):
        """(rate, M, grid dt, q) from the buffered stamps: the uniform grid runs at the
        measured rate divided by q, the largest integer keeping it >= analysis_rate_hz;
        M (grid samples per window) with hysteresis."""
        iv = sorted((t[1:] - t[:-1])[-63:].tolist())              # the last <= 64 stamps
        h = len(iv) // 2
        dt = iv[h] if len(iv) % 2 else (iv[h - 1] + iv[h]) / 2.0     # their median
        rate = 1.0 / dt
        q = max(1, int(rate / self.cfg.analysis_rate_hz + 0.05))
        if q != self._q:
            self._q, self._m = q, None
        mf = self.cfg.window_s * rate / q
        if self._m is None or abs(mf - self._m) > 0.75:
            self._m = max(2, int(round(mf)))
        return rate, self._m, dt * q, q

    def _analyse(self, stamp: float, frac: tuple, tic) -> SpectraResult | None:
        cfg, g = self.cfg, self._geo
        self._stage = {}
        order = self._order()
        t_all = self._stamps[order]
        if len(t_all) < 2:
            return None
        rate, m, dt, q = self._timing_grid(t_all)
        span = (m - 1) * dt
        if not self._bootstrapped:
            if stamp - t_all[0] < span - 0.5 * dt / q:
                return None
            self._bootstrapped = True
        ta = tic()
        g0 = stamp - span
        i0 = max(0, int(np.searchsorted(t_all, g0 + 1e-9 * dt, side="right")) - 1)
        t_win = t_all[i0:]
        tm = self._timing_tables(t_win, stamp, m, dt)
        sl = order[i0:][tm.used]
        n = len(sl)
        gap = float(np.max(np.diff(t_win))) if len(t_win) > 1 else 0.0
        freqs = np.arange(1, m // 2 + 1) / (m * dt)
        lmat = tm.lmat                                                    # (N, 2F)
        nb = len(freqs)

        # Sample positions: anchor + per-direction trajectory offset + per-frame ego offset,
        # clipped to the image (= replicated border); all K x N bilinear samples are one
        # gather of 4-tap rows, and bilinear weights + resampling + weighting + DFT one
        # (4N x 2F) matrix per direction.
        de = np.minimum(np.maximum(self._egoi[sl] - self._egoi[self._head], -g.ego_lim),
                        g.ego_lim)
        idx, valid = self._sample_indices(tm, de, sl)                    # (D, A, N), (K,)
        nd, na = g.num_dirs, len(g.anchors)
        self._last_r, self._last_frac = tm.r, tm.frac
        taps = np.take(self._qc, idx, out=self._work("taps", idx.shape, np.complex128),
                       mode="clip")                  # (all in range: clip = no buffering)
        taps = taps.view(np.float32).reshape(nd, na, 4 * n)
        tb = tic()
        xd = np.matmul(taps, tm.wmat, out=self._work("xd", (nd, na, 2 * nb)))   # (D, A, 2F)
        # bins x operators (k = anchor * D + direction): the per-bin steps of the scoring
        # run along contiguous rows
        xt = self._work("xt", (2 * nb, na, nd))
        np.copyto(xt, xd.transpose(2, 1, 0))
        xt = xt.reshape(2 * nb, -1)                                      # (2F, K)
        a2t = np.multiply(xt[:nb], xt[:nb], out=self._work("a2t", (nb, nd * na)))
        im2 = np.multiply(xt[nb:], xt[nb:], out=self._work("im2", (nb, nd * na)))
        a2t += im2                                                       # (F, K) energies
        ampt = np.sqrt(a2t, out=self._work("ampt", a2t.shape))
        amp = np.ascontiguousarray(ampt.T)                               # (K, F)
        tc = tic()

        status = self._resolvable(rate, m, dt, freqs)
        if status == STATUS_OK:
            max_gap = max(3.0 * dt / q, 0.35 * cfg.window_s)
            if gap > max_gap:
                status = f"frame gap of {gap:.2f} s in the window (limit {max_gap:.2f} s)"
        self._map_in = (sl, lmat) if cfg.scoring == "map" else None
        if cfg.scoring == "map":      # map-mode probes sample like the operators
            tw = t_win[tm.used]
            s_win = np.minimum(np.maximum((stamp - tw) / cfg.window_s, 0.0), _S_MAX)
            self._probe_in = (sl, lmat, s_win, de)
        self._probes = {}
        self._spec_t = (ampt, a2t)
        sc = self._score(amp, xt.T, freqs, dt, m, status == STATUS_OK, idx, lmat, sl, valid)
        if status == STATUS_OK and len(sc["candidates"]) == 0:
            status = STATUS_NO_CANDIDATE
        self.last_status = status

        # Geometry in source px (newest-image coordinates).
        gt = self._geo_tables()
        end_w = gt["end"] + np.asarray(frac)
        for a, pr in self._probes.items():                  # map-mode probes
            end_w[a * g.num_dirs:(a + 1) * g.num_dirs] = np.asarray(pr["pos"]) + frac
        start_w = end_w - gt["disp"] * min(max(span / cfg.window_s, 0.0), 1.0)
        end_s = self._to_src(end_w)
        centre_s = end_s.copy()
        for k_op, (mx, my) in self._map_centres.items():   # map detections: the map peak
            centre_s[k_op] = self._map_to_src(mx, my)
        td = tic()
        self._stage = {"gather": tb - ta, "fft": tc - tb, "score": td - tc}
        return SpectraResult(
            stamp=stamp, image_size=g.src_size, freqs=freqs.astype(np.float32),
            start=self._to_src(start_w), end=end_s, centre=centre_s,
            direction=gt["direction"].copy(), velocity=gt["velocity"].copy(),
            amplitude=amp,
            band_energy=sc["band_energy"], ratio=sc["ratio"], similarity=sc["similarity"],
            kick_hz=sc["kick_hz"], score=sc["score"], candidates=sc["candidates"],
            frame_rate=float(rate), status=status,
            maps=({**self._maps, "score": np.where(self._maps_off, np.nan,
                                                   self.last_metrics["map"])}
                  if self.keep_maps and cfg.scoring == "map" else None))

    def _geo_tables(self) -> dict:
        """Per-geometry result tables (K x 2 end positions, displacements, direction and
        velocity of every operator)."""
        g = self._geo
        c = getattr(self, "_gcache", None)
        if c is not None and c["geo"] is g:
            return c
        k = g.num_ops
        ny, nx = g.grid_shape
        ax, ay = g.anchors[:nx, 0], g.anchors[::nx, 1]
        assert np.array_equal(g.anchors, np.stack(
            [np.tile(ax, ny), np.repeat(ay, nx)], axis=1)), "anchors must form a grid"
        c = {"geo": g, "anchor_x": ax, "anchor_y": ay, "rows": np.arange(k),
             "end": (g.anchors[:, None, :] + g.end_off[None]).reshape(k, 2).astype(np.float64),
             "disp": np.tile(g.disp, (len(g.anchors), 1)),
             "direction": np.tile(np.arange(g.num_dirs, dtype=np.int32), len(g.anchors)),
             "velocity": np.tile(g.unit, (len(g.anchors), 1)).astype(np.float32)}
        self._gcache = c
        return c

    def _timing_tables(self, t_win: np.ndarray, stamp: float, m: int, dt: float):
        """What depends only on the window's stamps relative to the newest one and on the
        grid (M, dt): the frames the grid uses, the (N x 2F) resampling + weighting + DFT
        matrix, the trajectory offsets and their bilinear weights folded into it. Cached
        while the pattern repeats (a steady frame rate), compared within the stamps' own
        float resolution (1 ns, or a few ulps of the stamp if coarser)."""
        cfg, g = self.cfg, self._geo
        rel = stamp - t_win
        tol = 1e-9 + 4.0 * math.ulp(abs(stamp))
        c = self._tcache
        hit = (c is not None and c.m == m and len(c.rel) == len(rel) and abs(c.dt - dt) <= tol
               and float(np.max(np.abs(c.rel - rel))) <= tol)
        if hit:
            # positions move by at most |disp| * 2 tol / window_s: no floor can change when
            # the cached ones are farther than that from whole pixels
            if c.margin > float(np.abs(g.disp).max(initial=0.0)) * 2.0 * tol / cfg.window_s \
                    and c.s_margin > 2.0 * tol:
                return c
            used = c.used
        else:
            grid = stamp - (m - 1 - np.arange(m)) * dt
            interp = _interp_matrix(t_win, grid)
            used = np.flatnonzero(np.abs(interp).sum(axis=0) > 1e-12)  # frames the grid uses
        tw = t_win[used]
        # The sample positions, always from this frame's stamps: a trajectory offset within
        # rounding of a whole pixel must take the same floor as without the cache (the
        # clipped positions of off-image operators depend on it).
        s_raw = (stamp - tw) / cfg.window_s
        s = np.minimum(np.maximum(s_raw, 0.0), _S_MAX)
        pos = g.end_off[:, None, :] - g.disp[:, None, :] * s[None, :, None]   # (D, N, 2)
        r = np.floor(pos).astype(np.int64)
        if hit and np.array_equal(r, c.r):
            return c
        if hit:
            grid = stamp - (m - 1 - np.arange(m)) * dt
            interp = _interp_matrix(t_win, grid)
        interp = interp[:, used]
        n = len(tw)
        frac_dn = (pos - r).astype(np.float32)        # the same for every anchor: bilinear
        spec, _ = _dft_matrix(m, dt, cfg.decay_s)
        l64 = interp.T @ spec                                            # (N, 2F)
        fx = frac_dn[..., 0].astype(np.float64)
        fy = frac_dn[..., 1].astype(np.float64)
        w4 = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=-1)
        nd = g.num_dirs
        wmat = (w4[:, :, :, None] * l64[None, :, None, :]).reshape(nd, 4 * n, -1)
        ww = g.work_size[0]
        off = r[..., 1] * ww + r[..., 0]                                 # (D, N)
        rel0 = (self._anchor_flat.astype(np.intp)[None, :, None] + off[:, None, :])
        self._dcache = None
        # how far the positions that move with the stamps (not the newest frame's: s = 0
        # exactly; not along a zero displacement) are from whole pixels, and the moving s
        # from the clip bounds (seconds)
        moving = (s_raw != 0.0)[None, :, None] & (g.disp != 0.0)[:, None, :]
        margin = float(np.abs(pos - np.rint(pos))[moving].min(initial=1.0))
        sm = s_raw[s_raw != 0.0]
        s_margin = float(np.minimum(np.abs(sm), np.abs(sm - _S_MAX)).min(initial=1.0)) \
            * cfg.window_s
        self._tcache = _Timing(m=m, dt=dt, rel=rel, used=used, lmat=l64.astype(np.float32),
                               r=r, frac=frac_dn, wmat=wmat.astype(np.float32),
                               rel0=rel0.astype(np.intp), margin=margin, s_margin=s_margin)
        return self._tcache

    def _sample_indices(self, tm, de: np.ndarray, slots: np.ndarray):
        """Flat buffer indices (D, A, N) of every operator sample and the in-view flags
        (K,), for the per-frame ego offsets ``de`` (N, 2) and ring slots (N,). Indices are
        kept inside each sample's frame: a position off the image reads a wrong pixel of
        that frame, which only operators that ``_in_view`` rejects do. While the offsets
        repeat (a still camera) the previous indices only move with the slots."""
        g = self._geo
        ww, wh = g.work_size
        hw = ww * wh
        base = slots * hw                                                # (N,)
        key = de.tobytes()
        idx = self._work("idx", tm.rel0.shape, tm.rel0.dtype)
        c = self._dcache
        if c is not None and c[0] is tm and c[1] == key:
            idx += (base - c[2])[None, None, :]
        else:
            idx = np.add(tm.rel0, (de[:, 1] * ww + de[:, 0] + base)[None, None, :], out=idx)
            np.maximum(idx, base[None, None, :], out=idx)
            np.minimum(idx, (base + (hw - ww - 2))[None, None, :], out=idx)
            c = (tm, key, None, self._in_view(tm.r, de))
        self._dcache = (tm, key, base, c[3])
        return idx, c[3]

    def _in_view(self, r: np.ndarray, de: np.ndarray) -> np.ndarray:
        """(K,) True where every sample of the operator saw its scene point inside the
        frame: samples of content out of view (e.g. at the leading edge under a pan) are
        clipped to the border and must not make a detection."""
        g = self._geo
        ww, wh = g.work_size
        xs = r[..., 0] + de[None, :, 0]
        ys = r[..., 1] + de[None, :, 1]
        gt = self._geo_tables()
        # per anchor column and row (the anchors are a grid: k = (row * nx + col) * D + d)
        ax, ay = gt["anchor_x"][:, None], gt["anchor_y"][:, None]
        okx = (ax + xs.min(axis=1)[None] >= 0) & (ax + xs.max(axis=1)[None] <= ww - 2)
        oky = (ay + ys.min(axis=1)[None] >= 0) & (ay + ys.max(axis=1)[None] <= wh - 2)
        return (oky[:, None, :] & okx[None, :, :]).reshape(-1)

    def _indices(self, r: np.ndarray, de: np.ndarray, slots: np.ndarray) -> np.ndarray:
        """Flat buffer indices (A, D, N) for trajectory offsets ``r`` (D, N, 2), per-frame
        ego offsets ``de`` (N, 2) and ring slots (N,). Indices are kept inside each
        sample's frame; a position off the image reads a wrong pixel of that frame, which
        only operators that ``_in_view`` rejects do."""
        g = self._geo
        ww, wh = g.work_size
        hw = ww * wh
        base = slots.astype(np.int64) * hw                               # (N,)
        off = ((r[..., 1] + de[None, :, 1]) * ww + (r[..., 0] + de[None, :, 0])
               + base[None, :]).astype(np.int32)                          # (D, N)
        flat = self._anchor_flat[:, None, None] + off[None]               # (A, D, N)
        # keep the 2x2 bilinear taps inside the frame
        np.clip(flat, base.astype(np.int32), (base + hw - ww - 2).astype(np.int32), out=flat)
        return flat

    def _to_src(self, p_work: np.ndarray) -> np.ndarray:
        g = self._geo
        sx = g.src_size[0] / g.work_size[0]
        sy = g.src_size[1] / g.work_size[1]
        return ((p_work + 0.5) * np.array([sx, sy]) - 0.5).astype(np.float32)

    def _resolvable(self, rate: float, m: int, dt: float, freqs: np.ndarray) -> str:
        cfg = self.cfg
        nyq = 0.5 / dt  # of the analysis grid (the frame rate's, or >= analysis_rate_hz / 2)
        if nyq < cfg.band_hi_hz:
            return (f"unresolvable: Nyquist {nyq:.2f} Hz (at {rate:.1f} fps) is below the kick "
                    f"band top {cfg.band_hi_hz:g} Hz; need >= {2 * cfg.band_hi_hz:g} fps")
        if m < 4:
            return (f"unresolvable: only {m} frames in the {cfg.window_s:g} s window at "
                    f"{rate:.1f} fps")
        nband = self._masks_for(freqs)["nband"]
        if nband < cfg.min_band_bins:
            return (f"unresolvable: {m} frames at {rate:.1f} fps give {1 / (m * dt):.2f} Hz "
                    f"bins, {nband} in the {cfg.band_lo_hz:g}-{cfg.band_hi_hz:g} Hz band "
                    f"(need {cfg.min_band_bins}); lengthen window_s")
        return STATUS_OK

    def _band_masks(self, freqs: np.ndarray, harmonic: int = 1):
        """(band, near) masks for the kick band times ``harmonic``: the bins within a
        quarter bin of [h*lo, h*hi], and the out-of-band neighbours used for prominence
        (every bin below, and above up to half a band width)."""
        cfg = self.cfg
        df = freqs[0] if len(freqs) else 1.0
        tol = 0.25 * df
        lo, hi = harmonic * cfg.band_lo_hz, harmonic * cfg.band_hi_hz
        band = (freqs >= lo - tol) & (freqs <= hi + tol)
        above = freqs > hi + tol
        near = (~band) & (freqs <= hi + 0.5 * (hi - lo) + tol)
        if harmonic == 1:
            near |= freqs < lo - tol
        else:  # below the harmonic band: its nearest bins only (the fundamental is there)
            near |= (freqs < lo - tol) & (freqs >= lo - 0.5 * (hi - lo) - tol)
        if not (near & above).any() and above.any():      # coarse bins: nearest above
            near[np.argmax(above)] = True
        return band, near

    def _masks_for(self, freqs: np.ndarray) -> dict:
        """Band/neighbour/high bin indices for these bins (cached per bin layout)."""
        key = (len(freqs), round(float(freqs[0]), 9) if len(freqs) else 0.0)
        cache = getattr(self, "_mask_cache", None)
        if cache is not None and cache[0] == key:
            return cache[1]
        bands = []
        top = np.zeros(len(freqs), bool)
        for h, band, near in self._kick_bands(freqs):
            top |= band
            if band.any():
                bands.append((h, np.flatnonzero(band), np.flatnonzero(near)))
        above = (np.flatnonzero(freqs > freqs[top].max() + 1e-9) if top.any()
                 else np.zeros(0, np.int64))
        # the same as slices where the bins are a run (views instead of gathers)
        out = {"bands": bands, "above": above,
               "bands_s": [(h, _as_slice(b), _as_slice(n), len(n)) for h, b, n in bands],
               "above_s": _as_slice(above),
               "nband": int(self._band_masks(freqs, 1)[0].sum()),
               "sim": _as_slice(np.flatnonzero(freqs <= self.cfg.similarity_max_hz + 1e-9)),
               # descending ranks per band length (the first bin holding a band's peak)
               "rank": {len(b): np.arange(len(b), 0, -1, dtype=np.int16 if len(b) < 30000
                                          else np.int32)[:, None] for _, b, _ in bands},
               "edge": any(int(b.min()) == 0 or int(b.max()) == len(freqs) - 1
                           for _, b, _ in bands)}
        self._mask_cache = (key, out)
        return out

    def _kick_bands(self, freqs: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """[(harmonic, band, near)]: the fundamental band, plus the second harmonic's when
        ``harmonic`` is on and it is resolved below Nyquist."""
        out = [(1, *self._band_masks(freqs, 1))]
        if self.cfg.harmonic:
            band2, near2 = self._band_masks(freqs, 2)
            if band2.sum() >= self.cfg.min_band_bins and near2.any():
                out.append((2, band2, near2))
        return out

    def _reference_on(self, freqs: np.ndarray, m: int, dt: float) -> np.ndarray:
        key = (len(freqs), round(float(freqs[0]), 6) if len(freqs) else 0.0, self.cfg)
        if self._ref_cache is not None and self._ref_cache[0] == key:
            return self._ref_cache[1]
        if self._reference is None:
            ref = _synthetic_kick_spectra(self.cfg, m, dt)
        else:
            rf, ra = self._reference.freqs, self._reference.amplitude
            ref = np.interp(freqs, rf, ra, left=float(ra[0]), right=0.0)
        self._ref_cache = (key, ref)
        return ref

    def _metrics(self, amp: np.ndarray, freqs: np.ndarray, m: int, dt: float,
                 spec_t: tuple | None = None) -> dict:
        """Per-operator spectral metrics of amplitude spectra ``amp`` (K, F): the in-band
        peak (of the band or its second harmonic, whichever stands out more), its
        prominence over the out-of-band neighbours, its bin, the harmonic, the band energy,
        the refined kick frequency, the band/high-band energy ratio and the Bhattacharyya
        similarity to the reference. ``spec_t`` = (amplitudes, energies) as (F, K) if at
        hand (the per-bin steps run along their contiguous rows)."""
        k, nb = amp.shape
        eps = np.float32(1e-6)
        masks = self._masks_for(freqs)
        if spec_t is None:
            ampt = np.ascontiguousarray(amp.T)
            spec_t = (ampt, ampt * ampt)
        ampt, a2t = spec_t                             # (F, K): amplitudes, energies
        band_e = np.zeros(k, np.float32)
        rank = masks["rank"]
        peak = prom = pk = hsel = None
        for h, bi, near, n_near in masks["bands_s"]:
            # in-band peak and its bin (the first of equal ones: the largest descending rank
            # among the bins holding the peak)
            sub = ampt[bi]
            nr = len(sub)
            p_h = sub.max(axis=0)
            first = np.subtract(nr, (np.equal(sub, p_h) * rank[nr]).max(axis=0),
                                dtype=np.int64)
            np.minimum(first, nr - 1, out=first)                    # (all-NaN: the last)
            j_h = first + bi.start if isinstance(bi, slice) else bi[first]
            band_e += a2t[bi].sum(axis=0)
            n_h = ampt[near].max(axis=0) if n_near else np.zeros(k, np.float32)
            prom_h = p_h / (n_h + eps)
            if peak is None:
                peak, prom, pk, hsel = p_h, prom_h, j_h, np.ones(k, np.float32)
                continue
            # the band whose peak stands out more (the fundamental wins ties)
            take = prom_h * p_h > prom * peak
            peak = np.where(take, p_h, peak)
            prom = np.where(take, prom_h, prom)
            pk = np.where(take, j_h, pk)
            hsel = np.where(take, np.float32(h), hsel)
        if peak is None:
            peak, prom = np.zeros(k, np.float32), np.zeros(k, np.float32)
            pk, hsel = np.zeros(k, np.int64), np.ones(k, np.float32)
        # parabolic refinement of the peak frequency from its two neighbour bins
        # (at the first and last bin the neighbour read is clipped and the offset unused)
        rows = self._geo_tables()["rows"]
        at = pk * k + (rows if len(rows) == k else np.arange(k))
        flat_amp = ampt.reshape(-1)
        am = np.take(flat_amp, at - k, mode="clip")
        ap = np.take(flat_amp, at + k, mode="clip")
        den = am - 2 * peak + ap
        off = np.zeros(k, np.float32)
        np.divide(0.5 * (am - ap), den, out=off, where=np.abs(den) > 1e-12)
        off = np.minimum(np.maximum(off, -0.5), 0.5)
        if masks["edge"]:                  # a peak at the first or last bin: no refinement
            off = np.where((pk > 0) & (pk < nb - 1), off, 0.0)
        kick = np.where(peak > 0, (freqs[pk] + off * freqs[0]) / hsel, 0.0)
        high_e = (a2t[masks["above_s"]].sum(axis=0) if len(masks["above"])
                  else np.zeros(k, np.float32))
        ratio = np.minimum(band_e / (high_e + eps), np.float32(1e6))
        ref = self._reference_on(freqs, m, dt)
        sim = _bhattacharyya_t(ampt[masks["sim"]], ref[masks["sim"]])
        return {"peak": peak, "prom": prom, "pk": pk, "band_e": band_e, "kick": kick,
                "ratio": ratio, "sim": sim}

    def _score(self, amp, x, freqs, dt, m, resolvable, idx, lmat, slots, valid) -> dict:
        cfg, g = self.cfg, self._geo
        k = amp.shape[0]
        eps = np.float32(1e-6)
        masks = self._masks_for(freqs)
        mt = self._metrics(amp, freqs, m, dt, self._spec_t)
        peak, prom, pk, band_e = mt["peak"], mt["prom"], mt["pk"], mt["band_e"]
        kick, ratio, sim = mt["kick"], mt["ratio"], mt["sim"]
        ok_amp = (peak >= cfg.min_amplitude) & valid
        na = len(g.anchors)
        self._map_centres = {}
        contrast = np.zeros(k)
        novelty = np.full(k, np.nan)
        if cfg.scoring == "ratio":
            score = ratio
            passing = ok_amp & (ratio >= cfg.ratio_threshold)
        elif cfg.scoring == "bhattacharyya":
            score = sim
            passing = ok_amp & (sim >= cfg.similarity_threshold)
        elif cfg.scoring == "map":
            score = self._op_score(peak, prom)
            smap = self._kick_map(masks, resolvable, (freqs, m, dt), peak, valid)
            cands = self._map_candidates(smap, resolvable, (freqs, m, dt))
            nd = g.num_dirs
            for a, pr in self._probes.items():   # the probes replace their anchor's rows
                rows = slice(a * nd, (a + 1) * nd)
                amp[rows] = pr["amp"]
                for name, arr in (("band_e", band_e), ("ratio", ratio), ("sim", sim),
                                  ("kick", kick), ("peak", peak), ("prom", prom)):
                    arr[rows] = pr[name]
                score[rows] = pr["op_score"]
                score[pr["k"]] = pr["map_score"]
            self.last_metrics = {"peak": peak, "prominence": prom, "similarity": sim,
                                 "ratio": ratio, "contrast": contrast, "novelty": novelty,
                                 "valid": valid, "score": score, "map": smap,
                                 **self._map_metrics}
            return {"band_energy": band_e.astype(np.float32),
                    "ratio": ratio.astype(np.float32), "similarity": sim.astype(np.float32),
                    "kick_hz": kick.astype(np.float32), "score": score, "candidates": cands}
        else:
            # reference levels from the operators that saw the scene (in view)
            pv = np.where(valid, peak, 0.0).astype(np.float32)
            glob = float(np.partition(pv, k // 2)[k // 2])
            if na >= 5:
                per = pv.reshape(na, -1)
                per_dir = np.partition(per, na // 2, axis=0)[na // 2]
                base = np.maximum(np.tile(per_dir, na), glob)
                if cfg.local_ring > 0:
                    ring_d, ring_any = self._ring_median(pv)
                    base = np.maximum(base, np.maximum(ring_d, 0.5 * ring_any))
            else:
                base = glob
            contrast = peak / (base + max(cfg.min_amplitude, eps))
            soft = (np.minimum(1.0, prom / max(cfg.min_prominence, eps))
                    * np.minimum(1.0, sim / max(cfg.similarity_threshold, eps))
                    * np.minimum(1.0, ratio / max(cfg.ratio_threshold, eps)))
            score = contrast * soft ** 2
            passing = (ok_amp & (prom >= cfg.min_prominence)
                       & (sim >= cfg.similarity_threshold) & (ratio >= cfg.ratio_threshold)
                       & (contrast >= cfg.min_contrast))
            if cfg.min_novelty > 0 and passing.any():
                passing, novelty = self._novelty_gate(passing, score, x, pk, idx, lmat, slots)
        score = np.asarray(score, np.float32)
        self.last_metrics = {"peak": peak, "prominence": prom, "similarity": sim,
                             "ratio": ratio, "contrast": contrast, "novelty": novelty,
                             "valid": valid, "score": score, "passing": passing}
        if not resolvable:
            passing = np.zeros(k, bool)
        passing = self._persistence_gate(passing, self._frame_dt)
        cands = self._select(score, passing)
        return {"band_energy": band_e.astype(np.float32), "ratio": ratio.astype(np.float32),
                "similarity": sim.astype(np.float32), "kick_hz": kick.astype(np.float32),
                "score": score, "candidates": cands}

    # ------------------------------------------------------------------ kick map
    def _kick_map(self, masks: dict, resolvable: bool, timing: tuple | None = None,
                  op_peak: np.ndarray | None = None,
                  op_valid: np.ndarray | None = None) -> np.ndarray:
        """The smoothed dense kick score map (map px, newest-image coordinates).

        Every map pixel is a stationary operator on the lightly blurred, ego-aligned frames:
        its spectrum (the same weighting and DFT as the operators) gives the energy in the
        kick bins (the band and its second harmonic) and the total. Both are pooled over a
        small neighbourhood; the score is the pooled fraction of energy in the kick bins
        times the square root of the pooled kick energy against the frame's median (a local
        spatial background). The map is smoothed over ``map_tau_s`` in scene-fixed
        coordinates (shifted with the camera's measured motion)."""
        cfg = self.cfg
        sl, lmat = self._map_in
        mw, mh = self._msize
        head = self._head
        lim = max(1, int(math.ceil(self._geo.ego_lim / 2 ** (cfg.map_scale - 1))))
        de = np.minimum(np.maximum(self._megoi[sl] - self._megoi[head], -lim), lim)  # (N, 2)
        # the frames, each shifted by its whole-pixel ego offset (replicated border)
        for i in np.flatnonzero((self._mshift_de[sl] != de).any(axis=1)):
            s, dx, dy = int(sl[i]), int(de[i, 0]), int(de[i, 1])
            if dx or dy:
                _shift_int(self._mbuf[s], dx, dy, self._mshift[s])
            else:
                self._mshift[s] = self._mbuf[s]
            self._mshift_de[s] = de[i]
        rows = self._mshift.reshape(self._cap, mh * mw)
        s0 = int(sl[0])
        if int(sl[-1]) - s0 == len(sl) - 1:                  # consecutive slots: a view
            stack = rows[s0:s0 + len(sl)]
        else:                                                                 # (N, P)
            stack = np.take(rows, sl, axis=0, out=self._work("stack", (len(sl), mh * mw)),
                            mode="clip")
        xf = self._work("xf", (lmat.shape[1], mh * mw))
        out = cv2.gemm(lmat, stack, 1.0, None, 0.0, dst=xf, flags=cv2.GEMM_1_T)  # (2F, P)
        if out is not xf:                          # (OpenCV writes into a matching dst)
            xf[...] = out
        nb = lmat.shape[1] // 2
        np.multiply(xf, xf, out=xf)
        a2 = xf[:nb]
        a2 += xf[nb:]                                                         # (F, P)
        kb = self._kick_bins(masks, nb)
        # per-pixel energies (kick bins, below the band, all), pooled (pooling is linear):
        # the three planes one above the other, each with its reflected border rows, in one
        # blur (the same sums as blurring each plane with BORDER_REFLECT)
        sig = cfg.map_pool
        ks = 2 * int(math.ceil(3 * sig)) + 1
        r = ks // 2 if ks // 2 <= mh else 0          # (0: each plane blurred on its own)
        hp = mh + 2 * r
        tall = self._work("pool", (3 * hp, mw))
        planes = [tall[i * hp + r:i * hp + r + mh] for i in range(3)]
        k0 = kb["first"]
        np.sum(a2[kb["kick"]], axis=0, out=planes[0].reshape(-1))
        if k0:
            np.sum(a2[:k0], axis=0, out=planes[1].reshape(-1))
        else:
            planes[1][...] = 0.0
        np.sum(a2, axis=0, out=planes[2].reshape(-1))
        if r:
            for i in range(3):
                top = i * hp
                tall[top:top + r] = tall[top + r:top + 2 * r][::-1]
                tall[top + r + mh:top + hp] = tall[top + mh:top + mh + r][::-1]
            pooled = cv2.GaussianBlur(tall, (ks, ks), sig, borderType=cv2.BORDER_REFLECT)
            eb, el, ea = (pooled[i * hp + r:i * hp + r + mh] for i in range(3))
        else:
            eb, el, ea = (cv2.GaussianBlur(e, (ks, ks), sig, borderType=cv2.BORDER_REFLECT)
                          for e in planes)
        ok, off, ok_any = self._map_view(de)
        floor = np.float32(cfg.min_amplitude ** 2)
        bg = _median(eb[ok]) if ok_any else _median(eb.reshape(-1))
        ea_f = ea + floor
        frac = eb / ea_f
        contrast = eb / (bg + floor)
        raw = frac * np.sqrt(contrast)
        if k0 and cfg.map_max_low < 1.0:
            low = el / ea_f
            raw *= _low_fade(low, cfg.map_max_low)
        raw[off] = 0.0
        self._seeds = []
        if cfg.map_seeds > 0 and resolvable and timing is not None and op_peak is not None:
            unfaded = frac * np.sqrt(contrast)
            unfaded[off] = 0.0
            self._seed_boost(raw, unfaded, timing, op_peak, op_valid)
            raw[off] = 0.0
        self._map_metrics = {"map_band": eb, "map_low": el, "map_all": ea, "map_raw": raw}
        if self.keep_maps:       # the cues as they enter raw; NaN where not scored
            fade = (_low_fade(el / ea_f, cfg.map_max_low) if k0 and cfg.map_max_low < 1.0
                    else np.ones_like(frac))
            self._maps = {k: np.where(off, np.nan, v).astype(np.float32) for k, v in (
                ("kick_fraction", frac), ("contrast", contrast), ("fade", fade))}
            self._maps_off = off
        # smoothing in scene-fixed coordinates
        ema = self._map_ema
        egoi = self._megoi[head].copy()
        dtf = self._frame_dt
        if ema is None or not resolvable or cfg.map_tau_s <= 0 or dtf <= 0:
            out = raw
        else:
            # old(p + egoi_old - egoi_new)
            d = np.minimum(np.maximum(self._map_egoi - egoi, -lim), lim)
            prev = _shift_int(ema, -int(d[0]), -int(d[1])) if d.any() else ema
            a = np.float32(1.0 - math.exp(-dtf / cfg.map_tau_s))
            out = prev + a * (raw - prev)
        if self._map_egoi is not None:
            dx, dy = (int(v) for v in (self._map_egoi - egoi))
            self._map_prev = [(px - dx, py - dy) for px, py in self._map_prev]
        self._map_ema, self._map_egoi = out, egoi
        return out

    def _seed_boost(self, raw: np.ndarray, unfaded: np.ndarray, timing: tuple,
                    op_peak: np.ndarray, op_valid: np.ndarray | None) -> None:
        """Directional evidence for the map (``map_seeds``), written into ``raw`` in place.

        A kicking target that moves across the view is seen by the stationary map pixels
        only as its outline passing: a step, whose energy lies mostly below the band, so
        the low-band fade removes it (and at speed little energy is left in the band at
        all). The strongest local maxima of the map without the fade are where something
        passes; each is probed with the D direction shapes on ``_PROBE_GRID``. A probe
        that follows a kicking target sees its kick through the whole window; one that
        follows a rigid object sees a steady signal, and the others see a step. The best
        probe's evidence is

            contrast_p * min(1, prom / min_prominence) * fade(low share of its spectrum),
            contrast_p = in-band peak / (median in-band peak of the operators + min_amplitude)

        (the combined mode's contrast, on the probe), and ``raw`` is raised to it over a
        Gaussian blob (sigma = ``map_pool`` + 1 map px) at the seed, before the smoothing in
        scene-fixed coordinates: a seed must keep its evidence over ``map_tau_s`` to become
        a peak above ``map_threshold``. Measured (the best seed on the patch of the
        moving-patch tests, 16 moving directions, 15 frames each): median 8.8, 10th
        percentile 6.6, least 3.7; at most 6.4 for a rigid textured object crossing the view
        and at most 4.2 for the other ``NEGATIVES`` of test/test_spectra.py. The margin to a
        rigid object at the default threshold 7 is thin: the smoothing is what holds it."""
        cfg = self.cfg
        mh, mw = unfaded.shape
        dil = cv2.dilate(unfaded, np.ones((5, 5), np.uint8))
        peaks = np.flatnonzero((unfaded >= dil) & (unfaded > 0.5))
        if len(peaks) == 0:
            return
        vals = unfaded.reshape(-1)[peaks]
        peaks = peaks[np.argsort(-vals, kind="stable")[:cfg.map_seeds]]
        pv = op_peak if op_valid is None else op_peak[op_valid]
        if len(pv) == 0:
            return
        base = float(np.partition(pv, len(pv) // 2)[len(pv) // 2]) + max(cfg.min_amplitude,
                                                                          1e-6)
        f = 2 ** (cfg.map_scale - 1)
        my, mx = np.divmod(peaks, mw)
        wx, wy = self._map_to_work(mx.astype(np.float64), my.astype(np.float64))
        grid = _PROBE_GRID
        npg = len(grid[0])
        pr = self._probe((wx[:, None] + grid[0] * f).ravel(),
                         (wy[:, None] + grid[1] * f).ravel(), timing)
        nd = self._geo.num_dirs
        merit = pr["merit"].reshape(len(peaks), npg * nd)
        best = np.argmax(merit, axis=1) + np.arange(len(peaks)) * npg * nd
        low = pr["low"][best]
        ev = self._op_score(pr["peak"][best], pr["prom"][best]) / base
        if cfg.map_max_low < 1.0:
            ev = ev * _low_fade(low, cfg.map_max_low)
        sig = cfg.map_pool + 1.0
        r = int(math.ceil(2.5 * sig))
        g1 = np.exp(-0.5 * (np.arange(-r, r + 1) / sig) ** 2)
        blob = np.outer(g1, g1).astype(np.float32)
        for x0, y0, v in zip(mx, my, ev):
            self._seeds.append((int(x0), int(y0), float(v)))
            if not v > 0.0:
                continue
            ya, yb = max(0, y0 - r), min(mh, y0 + r + 1)
            xa, xb = max(0, x0 - r), min(mw, x0 + r + 1)
            tile = raw[ya:yb, xa:xb]
            part = blob[ya - y0 + r:yb - y0 + r, xa - x0 + r:xb - x0 + r]
            np.maximum(tile, np.float32(v) * part, out=tile)

    def _kick_bins(self, masks: dict, nb: int) -> dict:
        """The kick bins (band and harmonic: a slice when contiguous) and the first of them
        (the bins below it are the low ones), cached per band layout."""
        c = getattr(self, "_kb_cache", None)
        if c is not None and c[0] is masks and c[1] == nb:
            return c[2]
        kick = np.unique(np.concatenate([b for _, b, _ in masks["bands"]]))
        if len(kick) and kick[-1] - kick[0] + 1 == len(kick):
            kick = slice(int(kick[0]), int(kick[-1]) + 1)
        first = int(kick.start if isinstance(kick, slice) else kick.min())
        out = {"kick": kick, "first": first}
        self._kb_cache = (masks, nb, out)
        return out

    def _map_view(self, de: np.ndarray):
        """(ok, ~ok, ok.any()): ok = the map pixels that saw their scene point inside the
        frame for the whole window (and are not at the image border), for the ego offsets
        ``de`` (N, 2); cached per offset extent."""
        mw, mh = self._msize
        key = (int(de[:, 0].min()), int(de[:, 0].max()), int(de[:, 1].min()),
               int(de[:, 1].max()), mw, mh)
        c = self._mcache
        if c is not None and c[0] == key:
            return c[1]
        ok = np.ones((mh, mw), bool)
        ok[:, :max(0, -key[0])] = False
        ok[:, mw - max(0, key[1]):] = False
        ok[:max(0, -key[2]), :] = False
        ok[mh - max(0, key[3]):, :] = False
        bm = _MAP_BORDER            # the image border: replicated pixels, entering content
        ok[:bm, :] = False
        ok[mh - bm:, :] = False
        ok[:, :bm] = False
        ok[:, mw - bm:] = False
        self._mcache = (key, (ok, ~ok, bool(ok.any())))
        return self._mcache[1]

    def _map_to_work(self, mx, my):
        """Working-image position of map pixel (mx, my): each pyrDown step centres output
        pixel i on input pixel 2i, so the map pixel sits at f * (mx, my)."""
        f = 2 ** (self.cfg.map_scale - 1)
        return mx * f, my * f

    def _map_to_src(self, mx: float, my: float) -> tuple[float, float]:
        wx, wy = self._map_to_work(float(mx), float(my))
        p = self._to_src(np.array([[wx, wy]], np.float64))[0]
        return float(p[0]), float(p[1])

    def _probe(self, wx, wy, timing: tuple) -> dict:
        """The D direction shapes re-anchored with their newest sample at working-buffer
        position (wx, wy) (a map peak): spectra and metrics (each (D, ...)). The grid's
        anchors are 16 px apart, so the operators of the nearest anchor rarely lie on the
        path of a small moving target; probes at the peak do, and the direction whose
        path the target followed sees its kick through the whole window."""
        g = self._geo
        ww, wh = g.work_size
        sl, lmat, s, de = self._probe_in
        pt = self._probe_tab
        if pt is None or pt["key"] is not self._probe_in:   # this frame's tables, once
            pt = self._probe_tab = {
                "key": self._probe_in, "frac": None,
                "off": de[None, :, :] - g.disp[:, None, :] * s[None, :, None],   # (D, N, 2)
                "base": sl.astype(np.int64) * (ww * wh)}
        wx, wy = np.broadcast_arrays(np.asarray(wx, float).ravel(),
                                     np.asarray(wy, float).ravel())
        ax, ay = np.floor(wx), np.floor(wy)
        fr = (float(wx[0] - ax[0]), float(wy[0] - ay[0]))
        nd, n = pt["off"].shape[:2]
        if np.all(np.abs(wx - ax - fr[0]) < 1e-9) and np.all(np.abs(wy - ay - fr[1]) < 1e-9):
            # All anchors share one sub-pixel fraction (map peaks and the probe grid do):
            # every sample's bilinear weights depend on (direction, frame) only, and fold
            # with the DFT into one (4N x 2F) matrix per direction, as in _analyse. A sample
            # beyond the image edge reads the edge's taps (replicated border).
            if pt["frac"] != fr:
                rel = pt["off"] + np.array(fr)                               # (D, N, 2)
                io = np.floor(rel)
                fx, fy = (rel - io).transpose(2, 0, 1)
                gx, gy = 1.0 - fx, 1.0 - fy
                wts = np.stack([gx * gy, fx * gy, gx * fy, fx * fy], -1)     # (D, N, 4)
                wmat = (wts[..., None] * lmat[None, :, None, :]).reshape(nd, 4 * n, -1)
                pt.update(frac=fr, iox=io[..., 0].astype(np.int64),
                          ioy=io[..., 1].astype(np.int64),
                          wmat=np.ascontiguousarray(wmat, np.float32))
            q = len(wx)
            rx = ax.astype(np.int64)[:, None, None] + pt["iox"][None]          # (Q, D, N)
            ry = ay.astype(np.int64)[:, None, None] + pt["ioy"][None]
            # samples off the image: their taps are made the edge pixel's, so that any
            # folded weights give the edge value (replicated border, as the generic path)
            out_x = (rx < 0, rx > ww - 2)
            out_y = (ry < 0, ry > wh - 2)
            np.clip(rx, 0, ww - 2, out=rx)
            np.clip(ry, 0, wh - 2, out=ry)
            ry *= ww
            ry += rx
            ry += pt["base"]
            t4 = np.take(self._qc, ry).view(np.float32).reshape(q, nd, n, 4)
            for mask, src, dst in ((out_x[0], (0, 2), (1, 3)), (out_x[1], (1, 3), (0, 2)),
                                   (out_y[0], (0, 1), (2, 3)), (out_y[1], (2, 3), (0, 1))):
                if mask.any():
                    for a, b in zip(src, dst):
                        t4[..., b][mask] = t4[..., a][mask]
            taps = t4.reshape(q, nd, 4 * n)
            x = np.matmul(taps.transpose(1, 0, 2), pt["wmat"])               # (D, Q, 2F)
            x = x.transpose(1, 0, 2).reshape(q * nd, -1)
        else:
            pos = (np.stack([wx, wy], -1)[:, None, None, :] + pt["off"][None]).reshape(-1, n, 2)
            np.minimum(np.maximum(pos, 0.0, out=pos), np.array([ww - 1.0, wh - 1.0]), out=pos)
            r = np.minimum(np.floor(pos).astype(np.int64), np.array([ww - 2, wh - 2]))
            fx, fy = (pos - r).astype(np.float32).transpose(2, 0, 1)
            idx = pt["base"][None, :] + r[..., 1] * ww + r[..., 0]
            v = np.take(self._qc, idx).view(np.float32).reshape(idx.shape + (4,))   # 4 taps
            gx, gy = 1 - fx, 1 - fy
            sig = ((v[..., 0] * gx + v[..., 1] * fx) * gy
                   + (v[..., 2] * gx + v[..., 3] * fx) * fy)
            x = sig @ lmat
        nb = lmat.shape[1] // 2
        x = x.T                                                               # (2F, K)
        e = x[:nb] * x[:nb]
        e += x[nb:] * x[nb:]                                                  # (F, K)
        ampt = np.sqrt(e)
        # the in-band peak and its prominence as _metrics defines them (band or harmonic,
        # whichever stands out more), without the rest of _metrics (see _probe_full)
        eps = np.float32(1e-6)
        masks = self._masks_for(timing[0])
        peak = prom = None
        for _, bi, near, n_near in masks["bands_s"]:
            p_h = ampt[bi].max(axis=0)
            prom_h = p_h / ((ampt[near].max(axis=0) if n_near else 0.0) + eps)
            if peak is None:
                peak, prom = p_h, prom_h
                continue
            take = prom_h * p_h > prom * peak
            peak, prom = np.where(take, p_h, peak), np.where(take, prom_h, prom)
        k = e.shape[1]
        if peak is None:
            peak, prom = np.zeros(k, np.float32), np.zeros(k, np.float32)
        # the share below the kick bins, as the map's fade counts it
        nlow = self._kick_bins(masks, nb)["first"]
        floor = np.float32(self.cfg.min_amplitude ** 2)
        low = (e[:nlow].sum(axis=0) / (e.sum(axis=0) + floor)).astype(np.float32)
        out = {"ampt": ampt, "peak": peak, "prom": prom, "low": low}
        out["merit"] = self._probe_merit(out)
        return out

    def _probe_full(self, pr: dict, rows: slice, timing: tuple) -> dict:
        """All of _metrics (and the amplitude spectra, the operator score) for the probes
        ``rows`` of a ``_probe`` result: the D probes that stand in for an anchor."""
        amp = np.ascontiguousarray(pr["ampt"][:, rows].T)
        out = self._metrics(amp, *timing)
        out["amp"] = amp
        out["low"], out["merit"] = pr["low"][rows], pr["merit"][rows]
        out["op_score"] = self._op_score(out["peak"], out["prom"])
        return out

    def _op_score(self, peak: np.ndarray, prom: np.ndarray) -> np.ndarray:
        """An operator's (or probe's) map-mode score: in-band peak x min(1, prominence /
        ``min_prominence``)."""
        eps = np.float32(1e-6)
        return np.asarray(peak * np.minimum(1.0, prom / max(self.cfg.min_prominence, eps)),
                          np.float32)

    @staticmethod
    def _probe_merit(pr: dict) -> np.ndarray:
        """How well a probe follows a kicking target: in-band peak x prominence x (1 - the
        share of its energy below the band)^2. A probe that drifts over the target's outline
        or texture sees a step (energy below the band). Measured on the moving-patch tests
        (before the border and map-coordinate fixes), the right direction in 249 of 272
        frames with this merit and ``_match_direction``, 223 with peak x prominence alone;
        now 247."""
        return pr["peak"] * pr["prom"] * (1.0 - pr["low"]) ** 2

    def _map_candidates(self, smap: np.ndarray,
                        resolvable: bool, timing: tuple) -> np.ndarray:
        """Local maxima of the smoothed map above ``map_threshold``, best first. Each is
        probed with the D direction shapes anchored on ``_PROBE_GRID`` around the peak
        (``_probe``, ``_PROBE_GRID``); the candidate is the probe (position, direction)
        with the largest in-band peak x prominence, and the D probes at its position
        replace the operators of the nearest anchor not already used (so the message stays
        self-describing: every point carries its own geometry). The candidate's ``centre``
        is the kick-energy centroid around the peak (``_map_centroid``) and its score the
        map value."""
        cfg, g = self.cfg, self._geo
        self._map_centres = {}
        self._probes = {}
        if not resolvable:
            self._map_prev = []
            return np.zeros(0, np.int32)
        mw, mh = self._msize
        f = 2 ** (cfg.map_scale - 1)
        ny, nx = g.grid_shape
        rad = max(1, int(round(0.5 * max(mw / nx, mh / ny) * max(cfg.nms_radius, 1))))
        dil = cv2.dilate(smap, np.ones((2 * rad + 1, 2 * rad + 1), np.uint8))
        thr = np.full(smap.shape, np.float32(cfg.map_threshold))
        prev = self._map_prev
        if prev and cfg.map_hold < 1.0:
            yy, xx = np.mgrid[0:mh, 0:mw]
            for px, py in prev:
                near = (xx - px) ** 2 + (yy - py) ** 2 <= (2 * rad) ** 2
                thr[near] = np.float32(cfg.map_threshold * cfg.map_hold)
        peaks = np.flatnonzero((smap >= dil) & (smap >= thr))
        self._map_prev = []
        if len(peaks) == 0:
            return np.zeros(0, np.int32)
        peaks = peaks[np.argsort(-smap.reshape(-1)[peaks], kind="stable")]
        nd = g.num_dirs
        used = np.zeros(len(g.anchors), bool)
        chosen = []                      # (mx, my, wx, wy, anchor), best first
        for pidx in peaks[:cfg.max_candidates]:
            my, mx = divmod(int(pidx), mw)
            wx, wy = self._map_to_work(float(mx), float(my))
            dist = np.where(used, np.inf, np.hypot(g.anchors[:, 0] - wx, g.anchors[:, 1] - wy))
            a = int(np.argmin(dist))
            if not np.isfinite(dist[a]):
                break
            used[a] = True
            chosen.append((mx, my, wx, wy, a))
        # every peak's probe grid in one call (one gather, one product)
        npg = len(_PROBE_GRID[0])
        ox = np.concatenate([wx + _PROBE_GRID[0] * f for _, _, wx, _, _ in chosen])
        oy = np.concatenate([wy + _PROBE_GRID[1] * f for _, _, _, wy, _ in chosen])
        allp = self._probe(ox, oy, timing)
        merit = allp["merit"].reshape(len(chosen), npg * nd)
        out: list[int] = []
        for i, (mx, my, _, _, a) in enumerate(chosen):
            q, d = divmod(int(np.argmax(merit[i])), nd)
            rows = slice((i * npg + q) * nd, (i * npg + q + 1) * nd)
            pr = self._probe_full(allp, rows, timing)
            near = np.flatnonzero(pr["merit"] >= _MATCH_FRACTION * pr["merit"][d])
            if len(near) > 1:     # several probes see the kick: which motion carries it
                d = self._match_direction(mx, my, near, float(pr["kick"][d]))
            k = a * nd + d
            pr.update(k=k, map_score=float(smap[my, mx]),
                      pos=(float(ox[i * npg + q]), float(oy[i * npg + q])))
            self._probes[a] = pr
            self._map_centres[k] = self._map_centroid(mx, my)
            self._map_prev.append((mx, my))
            out.append(k)
        return np.array(out, np.int32)

    def _match_direction(self, mx: int, my: int, dirs: np.ndarray, kick_hz: float) -> int:
        """Of the directions ``dirs`` (whose probes see the kick about equally well: inside
        a target larger than the trajectory, several do), the one whose motion best carries
        the target: the newest ego-aligned map frame around the peak (mx, my) is compared
        with the frame about a whole number of kick periods older (the kick's phase then
        matches), displaced along each direction; the smallest squared difference weighted by
        the pooled kick-band energy wins."""
        cfg, g = self.cfg, self._geo
        sl = self._map_in[0]
        t = self._stamps[sl]
        ages = float(self._stamps[self._head]) - t
        amax = float(ages.max())
        if amax <= 0:
            return int(dirs[0])
        if kick_hz > 0 and 1.0 / kick_hz <= amax:
            per = 1.0 / kick_hz
            target = per * math.floor(amax / per)
        else:
            target = amax
        j = int(np.argmin(np.abs(ages - target)))
        age = float(ages[j])
        new, old = self._mshift[self._head], self._mshift[int(sl[j])]
        band = self._map_metrics["map_band"]
        mh, mw = band.shape
        r = max(2, int(round(16 / 2 ** (cfg.map_scale - 1))))   # 16 working px at any scale
        y0, y1 = max(0, my - r), min(mh, my + r + 1)
        x0, x1 = max(0, mx - r), min(mw, mx + r + 1)
        a = new[y0:y1, x0:x1]
        w = band[y0:y1, x0:x1]
        f = 2 ** (cfg.map_scale - 1)
        size = (x1 - x0, y1 - y0)
        cx, cy = 0.5 * (x0 + x1 - 1), 0.5 * (y0 + y1 - 1)
        best, best_e = int(dirs[0]), np.inf
        for d in dirs:
            sx, sy = g.disp[int(d)] * (age / cfg.window_s) / f
            b = cv2.getRectSubPix(old, size, (float(cx - sx), float(cy - sy)))
            e = float((w * (a - b) ** 2).sum())
            if e < best_e:
                best, best_e = int(d), e
        return best

    def _map_centroid(self, mx: int, my: int) -> tuple[float, float]:
        """The centre reported for the map peak (mx, my): the centroid of the pooled
        kick-band energy within ``map_centroid_radius`` map px of the peak (0 = the peak).
        The peak sits where the fins sweep, at the diver's end; the energy of the legs and
        of the body moving with the kick pulls the centroid toward the diver's middle."""
        r = float(self.cfg.map_centroid_radius)
        band = self._map_metrics.get("map_band")
        if r <= 0.0 or band is None:
            return float(mx), float(my)
        mh, mw = band.shape
        ir = int(math.ceil(r))
        y0, y1 = max(0, my - ir), min(mh, my + ir + 1)
        x0, x1 = max(0, mx - ir), min(mw, mx + ir + 1)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        w = np.where((xx - mx) ** 2 + (yy - my) ** 2 <= r * r,
                     band[y0:y1, x0:x1].astype(np.float64), 0.0)
        tot = float(w.sum())
        if not tot > 0.0:
            return float(mx), float(my)
        return float((w * xx).sum() / tot), float((w * yy).sum() / tot)

    def _persistence_gate(self, passing: np.ndarray, frame_dt: float) -> np.ndarray:
        """Keep operators whose anchor neighbourhood (3x3 anchors) has had a passing
        operator for ``min_persistence_s``: a kick lasts, a passing edge or a textured
        object sweeping by is a transient."""
        g, cfg = self._geo, self.cfg
        if cfg.min_persistence_s <= 0 or cfg.layout == "paper" or len(g.anchors) == 1:
            return passing
        ny, nx = g.grid_shape
        now = passing.reshape(ny, nx, -1).any(axis=2)
        pad = np.pad(now, 1)
        near = np.zeros_like(now)
        for oy in (0, 1, 2):
            for ox in (0, 1, 2):
                near |= pad[oy:oy + ny, ox:ox + nx]
        last = self._persist if self._persist is not None else np.zeros((ny, nx))
        # leaky: evidence accumulates while present and drains twice as fast when absent
        self._persist = np.where(near, last + frame_dt, np.maximum(last - 2 * frame_dt, 0.0))
        ok = self._persist.reshape(-1) >= cfg.min_persistence_s - 1e-9
        return passing & np.repeat(ok, g.num_dirs)

    def _ring_median(self, peak: np.ndarray) -> np.ndarray:
        """Medians over the anchors on the square ring at grid distance ``local_ring``: of
        the same direction's in-band peak, and of each ring anchor's best direction (both
        (K,)). What the surroundings do (caustics, a textured floor swept by a moving
        trajectory) rather than the whole frame."""
        g = self._geo
        ny, nx = g.grid_shape
        grid = peak.reshape(ny, nx, -1)
        r = min(self.cfg.local_ring, max(ny, nx) - 1)
        pad = np.pad(grid, ((r, r), (r, r), (0, 0)), mode="symmetric")  # mirrored at edges
        ring = [pad[r + oy:r + oy + ny, r + ox:r + ox + nx]
                for oy in range(-r, r + 1) for ox in range(-r, r + 1)
                if max(abs(oy), abs(ox)) == r]
        stack = np.stack(ring)                                   # (R, ny, nx, D)
        mid = len(ring) // 2
        same = np.partition(stack, mid, axis=0)[mid].reshape(-1)
        anyd = np.partition(stack.max(axis=3), mid, axis=0)[mid].reshape(-1)
        return same, np.repeat(anyd, grid.shape[2])

    def _novelty_gate(self, passing, score, x, pk, idx, lmat, slots) -> np.ndarray:
        """Drop operators whose peak is explained by static texture along the trajectory.

        The 'static' signal samples the NEWEST frame at each sample's scene position: what
        the trajectory would see if nothing but the trajectory moved."""
        cfg = self.cfg
        cand = np.flatnonzero(passing)
        if len(cand) > 64:
            cand = cand[np.argsort(-score[cand])[:64]]
            keep = np.zeros_like(passing)
            keep[cand] = True
            passing = keep
        n = idx.shape[-1]
        zero = np.zeros((n, 2), np.int64)
        newest = np.full(n, self._head)
        static_idx = self._indices(self._last_r, zero, newest).reshape(-1, n)[cand]
        fr = self._last_frac[cand % self._geo.num_dirs]                    # (C, N, 2)
        fx, fy = fr[..., 0], fr[..., 1]
        v = np.take(self._qc, static_idx).view(np.float32).reshape(static_idx.shape + (4,))
        stat = ((v[..., 0] * (1 - fx) + v[..., 1] * fx) * (1 - fy)
                + (v[..., 2] * (1 - fx) + v[..., 3] * fx) * fy)
        xs = stat @ lmat
        nb = lmat.shape[1] // 2
        rows = np.arange(len(cand))
        p = pk[cand]
        xo = x[cand]
        re = xo[rows, p] - xs[rows, p]
        im = xo[rows, nb + p] - xs[rows, nb + p]
        full = np.hypot(xo[rows, p], xo[rows, nb + p])
        nov = np.hypot(re, im) / np.maximum(full, 1e-9)
        passing = passing.copy()
        passing[cand[nov < cfg.min_novelty]] = False
        novelty = np.full(len(passing), np.nan)
        novelty[cand] = nov
        return passing, novelty

    def _select(self, score: np.ndarray, passing: np.ndarray) -> np.ndarray:
        """Candidates best first: passing operators that are local maxima over anchors."""
        cfg, g = self.cfg, self._geo
        if not passing.any():
            return np.zeros(0, np.int32)
        na, nd = len(g.anchors), g.num_dirs
        masked = np.where(passing, score, -np.inf).reshape(na, nd)
        if cfg.layout == "paper" or na == 1:
            order = np.flatnonzero(passing)
            order = order[np.argsort(-score[order], kind="stable")]
            return order[:cfg.max_candidates].astype(np.int32)
        best_d = np.argmax(masked, axis=1)
        best = masked[np.arange(na), best_d]
        ny, nx = g.grid_shape
        grid = best.reshape(ny, nx)
        rad = cfg.nms_radius
        padded = np.pad(grid, rad, constant_values=-np.inf)
        neigh = np.full_like(grid, -np.inf)
        for oy in range(-rad, rad + 1):
            for ox in range(-rad, rad + 1):
                if oy == 0 and ox == 0:
                    continue
                neigh = np.maximum(neigh, padded[rad + oy:rad + oy + ny, rad + ox:rad + ox + nx])
        is_max = np.isfinite(grid) & (grid >= neigh)
        anchors = np.flatnonzero(is_max.ravel())
        anchors = anchors[np.argsort(-best[anchors], kind="stable")]
        chosen: list[int] = []
        for a in anchors:  # ties between equal neighbours: keep the first
            ay, ax = divmod(int(a), nx)
            if all(max(abs(ay - cy), abs(ax - cx)) > rad
                   for cy, cx in (divmod(c, nx) for c in chosen)):
                chosen.append(int(a))
            if len(chosen) >= cfg.max_candidates:
                break
        return np.array([a * nd + best_d[a] for a in chosen], np.int32)


# --------------------------------------------------------------------------- reference I/O


def _checked_reference(freqs, amplitude, meta) -> Reference:
    f = np.asarray(freqs, np.float64).ravel()
    a = np.asarray(amplitude, np.float64).ravel()
    if f.size < 2 or f.size != a.size:
        raise ValueError(f"reference: need >= 2 (freq, amplitude) pairs of equal length, got "
                         f"{f.size} and {a.size}")
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(a))):
        raise ValueError("reference: values must be finite")
    if np.any(np.diff(f) <= 0):
        raise ValueError("reference: freqs_hz must be strictly increasing")
    if np.any(a < 0) or a.sum() <= 0:
        raise ValueError("reference: amplitudes must be >= 0 and not all zero")
    return Reference(freqs=f, amplitude=a, meta=dict(meta or {}))


def save_reference(path, freqs, amplitude, meta: dict | None = None,
                   comment: str | None = None) -> None:
    """Write a reference spectrum YAML: ``freqs_hz``, ``amplitude``, ``meta``; ``comment``
    lines go at the top as YAML comments."""
    import yaml

    ref = _checked_reference(freqs, amplitude, meta)
    doc = {"freqs_hz": [round(float(v), 6) for v in ref.freqs],
           "amplitude": [round(float(v), 6) for v in ref.amplitude],
           "meta": _plain(ref.meta)}
    head = "# diver_follow reference amplitude spectrum (DC removed), for the Bhattacharyya " \
           "score.\n# freqs_hz: bin frequencies (Hz); amplitude: mean amplitude per bin.\n"
    if comment:
        head += "".join(f"# {line}\n" for line in comment.splitlines())
    text = head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=99)
    Path(path).write_text(text)


def _plain(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, np.generic):
        return v.item()
    return v


def load_reference(path) -> Reference:
    """Read a reference spectrum YAML written by ``save_reference`` (ValueError if bad)."""
    import yaml

    try:
        doc = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"reference {path}: not valid YAML ({exc})") from exc
    if not isinstance(doc, dict) or "freqs_hz" not in doc or "amplitude" not in doc:
        raise ValueError(f"reference {path}: needs keys freqs_hz and amplitude")
    try:
        return _checked_reference(doc["freqs_hz"], doc["amplitude"], doc.get("meta") or {})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"reference {path}: {exc}") from exc


def default_reference_path() -> Path:
    """config/reference_spectrum.yaml in the source tree (installed: share/diver_follow)."""
    return Path(__file__).resolve().parent.parent / "config" / "reference_spectrum.yaml"


def build_reference(frames: Sequence[np.ndarray], stamps: Sequence[float], roi,
                    cfg: DetectorConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mean amplitude spectrum of the stationary (toward/away) operator over an ROI.

    ``roi`` = (x, y, w, h) in source px. Operators whose newest centre lies in the ROI are
    averaged (the nearest one if none does), over every frame after the bootstrap.
    Returns (freqs, amplitude) on the bins of the first result.
    """
    cfg = cfg if cfg is not None else DetectorConfig()
    x0, y0, rw, rh = (float(v) for v in roi)
    if rw <= 0 or rh <= 0:
        raise ValueError(f"roi: width and height must be positive, got {roi!r}")
    det = DirectionalDetector(cfg)
    still = det.cfg.num_directions - 1
    freqs_out, acc, count = None, None, 0
    for img, t in zip(frames, stamps):
        r = det.process(img, t)
        if r is None or r.status.startswith("unresolvable"):
            continue
        ops = np.flatnonzero(r.direction == still)
        c = r.centre[ops]
        inside = ops[(c[:, 0] >= x0) & (c[:, 0] <= x0 + rw) & (c[:, 1] >= y0)
                     & (c[:, 1] <= y0 + rh)]
        if len(inside) == 0:
            d = np.hypot(c[:, 0] - (x0 + rw / 2), c[:, 1] - (y0 + rh / 2))
            inside = ops[[int(np.argmin(d))]]
        spec = r.amplitude[inside].astype(np.float64).mean(axis=0)
        if freqs_out is None:
            freqs_out = r.freqs.astype(np.float64)
            acc = np.zeros_like(freqs_out)
        acc += np.interp(freqs_out, r.freqs, spec, right=0.0)
        count += 1
    if count == 0:
        raise ValueError("build_reference: no result (too few frames for one window, or the "
                         "frame rate cannot resolve the band)")
    return freqs_out, acc / count


__all__ = [
    "DETECTOR_PARAMS", "DetectorConfig", "DirectionalDetector", "Direction", "Reference",
    "SpectraResult", "STATUS_OK", "STATUS_NO_CANDIDATE", "bhattacharyya", "build_reference",
    "default_reference_path", "direction_set", "load_reference", "save_reference",
]
