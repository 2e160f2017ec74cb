"""What goes into the tracker and what comes out: the detector's ``Candidate`` (one per
response, ranked best first) and the tracker's ``TrackEstimate`` at a stamp, with
``reported_state``, the state a consumer sees."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..types import COASTING, SEARCHING, TRACKING

@dataclass(frozen=True, eq=False)
class Candidate:
    """One detector response: image centre (px), score (higher is better), the winning
    direction index and its unit image-motion vector ((0, 0) = toward/away from the
    camera), kick frequency (Hz, NaN unknown) and optionally its amplitude spectrum."""

    x: float
    y: float
    score: float
    direction: int = -1
    velocity: tuple[float, float] = (0.0, 0.0)
    kick_hz: float = math.nan
    spectrum: np.ndarray | None = None
    freqs: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class TrackEstimate:
    """The tracker's answer at ``stamp``.

    ``x``, ``y`` (px) and ``cov`` (2x2, px^2) are NaN while ``state`` is "searching" (a
    tentative track is not published). ``confidence`` in [0, 1] is
    ``min(1, meas_noise_px / sigma_max)`` with ``sigma_max`` the 1-sigma length of the
    long axis of the position covariance: 1 means the track is at least as precise as a
    single detection, it decays as the covariance grows while coasting, 0 = no track.
    ``coasting`` is true when no gated measurement corrected the track at this stamp.
    ``velocity`` (px/s) is the track velocity (smoothed posterior motion for the
    'position' model, the state for 'velocity'). ``kick_hz`` is the running signature's
    kick frequency, ``direction`` the last accepted candidate's direction (-1 none).
    """

    stamp: float
    state: str
    x: float
    y: float
    cov: np.ndarray
    confidence: float
    kick_hz: float
    direction: int
    velocity: tuple[float, float]
    coasting: bool
    time_since_update: float

    @property
    def has_track(self) -> bool:
        return self.state != SEARCHING


def reported_state(est: TrackEstimate, predict_timeout: float) -> str:
    """The state to publish for ``est``: "coasting" for a "tracking" estimate whose last
    measurement is more than ``predict_timeout`` s old (its mean is no longer even
    predicted, only held), else ``est.state``. Consumers count "coasting" as lost."""
    if est.state == TRACKING and est.time_since_update > predict_timeout:
        return COASTING
    return est.state
