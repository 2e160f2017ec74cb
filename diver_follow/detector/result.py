"""What the detector's stages hand each other and what it returns.

``FrameSpectra`` is a mode's input (the window and the operators' spectra of one frame),
``Detections`` its output; ``SpectraResult`` is the detector's result for one frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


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


@dataclass(frozen=True, eq=False)
class FrameSpectra:
    """A mode's input for one frame: the window (``samples``, a ``window.Samples``), the
    operators' amplitude spectra ``amp`` (K, F; the mode may change it), their measures
    ``metrics`` (``bands.metrics``: peak, prom, pk, band_e, kick, ratio, sim; each (K,)),
    ``valid`` (K,) in view, the bins' ``bands`` (``BandTables``), the newest operator
    positions ``end_work`` (K, 2, working px) and the sub-pixel ego shift ``frac`` they
    include, whether the window resolves the band, the time since the previous frame (s),
    and ``measure(ampt, a2t)``: the same measures for other spectra (F, K')."""

    samples: object
    amp: np.ndarray
    metrics: dict
    valid: np.ndarray
    bands: object
    end_work: np.ndarray
    frac: tuple
    resolvable: bool
    frame_dt: float
    measure: Callable


@dataclass(eq=False)
class Detections:
    """A mode's output for one frame: per operator (K,) the reported spectra and measures
    (a mode may replace operators, e.g. by probes), ``score``, ``candidates`` (C,) best
    first, newest positions ``end_work`` (K, 2, working px), ``centre`` (K, 2, source px;
    None = the newest positions), the mode's cues for ``last_metrics``, and ``maps`` (see
    ``SpectraResult.maps``)."""

    amp: np.ndarray
    band_energy: np.ndarray
    ratio: np.ndarray
    similarity: np.ndarray
    kick_hz: np.ndarray
    score: np.ndarray
    candidates: np.ndarray
    end_work: np.ndarray
    centre: np.ndarray | None = None
    cues: dict | None = None
    maps: dict | None = None
