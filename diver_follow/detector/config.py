"""The detector's parameter table and the config dataclass generated from it.

``DETECTOR_PARAMS`` is the one declaration: ``DetectorConfig`` takes its fields, types and
defaults from it (``params.config_class``); the YAML and the ROS descriptors come from it
too. Why each default is what it is: docs/detector.md.
"""

from __future__ import annotations

from diver_follow.detector.egomotion import METHODS as EGO_METHODS
from diver_follow.params import ParamSpec, config_class

STATUS_OK = "ok"
STATUS_NO_CANDIDATE = "no operator passed the detection threshold"

SCORINGS = ("map", "ratio", "bhattacharyya")
LAYOUTS = ("grid", "paper")

DETECTOR_PARAMS = [
    ParamSpec("work_width", 192, "width each frame is reduced to (INTER_AREA); the height "
              "keeps the source aspect ratio", "px", 32, 1024),
    ParamSpec("subwindow", 0.08, "operator subwindow size as a fraction of each working-image "
              "dimension; the Gaussian sigma is a quarter of it", "fraction", 0.02, 0.5),
    ParamSpec("layout", "grid", "operator placement: grid = the direction shapes tiled over "
              "anchors_x x anchors_y anchors; paper = the paper's Fig. 4 trajectories once",
              choices=LAYOUTS),
    ParamSpec("anchors_x", 12, "anchor columns of the grid layout", "", 1, 32),
    ParamSpec("anchors_y", 9, "anchor rows of the grid layout", "", 1, 32),
    ParamSpec("num_angles", 8, "directions of image motion per speed ring; directions = 1 + "
              "num_angles x rings", "", 1, 32),
    ParamSpec("trajectory_lengths", [0.1, 0.05], "grid layout: distance a subwindow travels "
              "over one window, per speed ring, as a fraction of the working width",
              "fraction", 0.0, 1.0),
    ParamSpec("window_s", 2.0, "temporal window; the frequency bins are 1/window_s apart",
              "s", 0.5, 10.0),
    ParamSpec("analysis_rate_hz", 10.0, "lowest rate of the uniform analysis grid: the frame "
              "rate divided by the largest integer keeping it at or above this", "Hz", 4.0,
              1000.0),
    ParamSpec("decay_s", 2.0, "time constant of the exponential weighting of the window "
              "(recent samples weigh more)", "s", 0.05, 100.0),
    ParamSpec("band_lo_hz", 1.0, "low edge of the kick band", "Hz", 0.05, 20.0),
    ParamSpec("band_hi_hz", 2.0, "high edge of the kick band", "Hz", 0.1, 30.0),
    ParamSpec("harmonic", True, "also look for the kick at twice the band (legs in "
              "antiphase); kick_hz is then half the peak's frequency"),
    ParamSpec("min_band_bins", 2, "fewest frequency bins the kick band must hold to be "
              "resolved", "bins", 1, 50),
    ParamSpec("scoring", "map", "mode: map = peaks of the dense kick map (default); ratio, "
              "bhattacharyya = the paper's modes (a) and (b) on the operators",
              choices=SCORINGS),
    ParamSpec("ratio_threshold", 2.0, "ratio mode: kick-band / higher-band energy needed",
              "", 0.0, 1e6),
    ParamSpec("similarity_threshold", 0.8, "bhattacharyya mode: Bhattacharyya coefficient to "
              "the reference needed", "", 0.0, 1.0),
    ParamSpec("similarity_max_hz", 5.0, "spectra are compared with the reference up to this "
              "frequency", "Hz", 0.5, 100.0),
    ParamSpec("min_amplitude", 0.6, "paper modes: in-band peak amplitude needed; all modes: "
              "the noise floor of the contrasts", "% of mean luminance", 0.0, 100.0),
    ParamSpec("min_prominence", 1.6, "map mode: an operator's or probe's score is its in-band "
              "peak x min(1, prominence / this)", "", 0.0, 1000.0),
    ParamSpec("min_persistence_s", 1.0, "paper modes on the grid layout: an operator is a "
              "candidate once its 3x3 anchor neighbourhood has passed this long", "s", 0.0,
              10.0),
    ParamSpec("nms_radius", 1, "non-max suppression radius over neighbouring anchors",
              "anchors", 0, 32),
    ParamSpec("max_candidates", 8, "most candidates reported per frame", "", 1, 10000),
    ParamSpec("map_scale", 2, "map: the kick map runs on the working image reduced by this "
              "factor (pyrDown steps: 1 = working resolution, 2 = half)", "", 1, 4),
    ParamSpec("map_pool", 1.5, "map: sigma of the spatial pooling of the per-pixel energies",
              "map px", 0.3, 10.0),
    ParamSpec("map_tau_s", 0.3, "map: time constant of the score map's smoothing in "
              "scene-fixed coordinates (0 = none)", "s", 0.0, 10.0),
    ParamSpec("map_threshold", 7.0, "map: detection threshold on the smoothed score", "",
              0.0, 1e6),
    ParamSpec("map_max_low", 0.45, "map: largest share of the energy below the kick band; "
              "the score fades out from half this share to all of it", "", 0.0, 1.0),
    ParamSpec("map_hold", 0.15, "map: hysteresis; near a previous frame's detection a peak "
              "needs only this fraction of map_threshold", "", 0.0, 1.0),
    ParamSpec("map_centroid_radius", 9.0, "map: a detection's centre is the kick-energy "
              "centroid within this radius of the map peak (0 = the peak)", "map px", 0.0,
              50.0),
    ParamSpec("map_seeds", 4, "map: strongest moving-target seeds probed with the direction "
              "shapes each frame (0 = the stationary map alone)", "", 0, 32),
    ParamSpec("hold_max_s", 4.0, "map: hold a confirmed kick detection by optical flow for at "
              "most this long after its last kick (0 = off)", "s", 0.0, 60.0),
    ParamSpec("hold_confirm", 3, "map: kick detections near one another within 1 s that start "
              "a hold", "", 1, 100),
    ParamSpec("rise_threshold", 2.5, "map: detection threshold next to bright structure that "
              "keeps rising against the scene for 1 s (bubbles, an ascending diver); at or "
              "above map_threshold: off", "", 0.1, 1e6),
    ParamSpec("ego_motion", True, "compensate the camera's own motion (global image shift, "
              "see ego_method)"),
    ParamSpec("ego_method", "pc", "camera shift measurement: pc = phase correlation of the "
              "whole frame; lk = Lucas-Kanade consensus of 8x6 cells", choices=EGO_METHODS),
    ParamSpec("ego_min_response", 0.05, "phase-correlation peak response below which a "
              "frame's shift is taken as zero", "", 0.0, 1.0),
    ParamSpec("ego_max_shift", 1.0, "largest compensated image shift over one window, as a "
              "fraction of the working width", "fraction", 0.0, 1.0),
]

# Fields whose change alters geometry, buffers or the meaning of buffered frames: reset.
RESET_FIELDS = ("scoring", "map_scale", "analysis_rate_hz", "work_width", "subwindow",
                "layout", "anchors_x", "anchors_y", "num_angles", "trajectory_lengths",
                "window_s", "ego_motion", "ego_method", "ego_max_shift")


def _choice(name: str, value: str, choices: tuple) -> None:
    if value not in choices:
        raise ValueError(f"{name}: {value!r} is not one of {', '.join(choices)}")


def _check(self) -> None:
    """Cross-field rules; raises ValueError with the reason."""
    _choice("layout", self.layout, LAYOUTS)
    _choice("scoring", self.scoring, SCORINGS)
    _choice("ego_method", self.ego_method, EGO_METHODS)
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


def _num_directions(self) -> int:
    """D: 1 + num_angles x speed rings (the paper layout has two rings)."""
    rings = 2 if self.layout == "paper" else len(self.trajectory_lengths)
    return 1 + self.num_angles * rings


DetectorConfig = config_class(
    "DetectorConfig", DETECTOR_PARAMS, __name__,
    doc="Immutable detector settings: one field per ``DETECTOR_PARAMS`` row.",
    namespace={"check": _check, "num_directions": property(_num_directions)})
