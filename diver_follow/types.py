"""What several modules share: the track states, the published track estimate, and the
Bhattacharyya coefficient. ROS-free, imports nothing from the package (stamp conversions
live in ``diver_follow.stamps``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["COASTING", "Estimate", "FILTER_STATES", "LOST", "SEARCHING", "TRACKING",
           "TRACK_STATES", "bhattacharyya"]

# ---------------------------------------------------------------------------- track states
SEARCHING = "searching"   # no confirmed track
TRACKING = "tracking"     # a confirmed track, measured within predict_timeout
COASTING = "coasting"     # confirmed, but its last measurement is older than predict_timeout
LOST = "lost"             # confirmed, no measurement for lost_timeout; kept for re-acquisition
#: every state on the wire (the ``diver/track`` status message), in this order
TRACK_STATES = (SEARCHING, TRACKING, COASTING, LOST)
#: the tracker's own states; "coasting" is derived from "tracking" when it is reported
FILTER_STATES = (SEARCHING, TRACKING, LOST)


# ---------------------------------------------------------------------------- estimate
@dataclass(frozen=True)
class Estimate:
    """The published track (``diver/track``), as ``wire.decode_track`` reads it and the
    servo consumes it. No validation here: consumers cope with anything.

    ``stamp`` (s, the image's header stamp); ``state`` one of ``TRACK_STATES`` (a consumer
    counts anything but "tracking" as lost); ``x``/``y`` the image position (px, origin
    top left, y down); ``image_w``/``image_h`` (px); ``vx``/``vy`` the track's image
    velocity (px/s, NaN unknown); ``range_proxy`` a quantity that GROWS as the diver gets
    closer (NaN unknown: the servo holds surge at zero; <= 0 is not physical, no surge);
    ``coasting`` true when no measurement corrected the track at ``stamp``;
    ``time_since_update`` (s) since the last measurement (NaN unknown: taken as 0);
    ``cov_xx``/``cov_xy``/``cov_yy`` the position covariance (px^2); ``confidence`` in
    [0, 1]; ``kick_hz`` the diver's kick frequency (Hz); ``direction`` the detector's
    direction index (-1 none).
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
    cov_xx: float = math.nan
    cov_xy: float = math.nan
    cov_yy: float = math.nan
    confidence: float = math.nan
    kick_hz: float = math.nan
    direction: int = -1

    def measured_at(self) -> float:
        """Stamp (s) of the measurement this estimate rests on: ``stamp -
        time_since_update`` (``stamp`` when that is unknown or negative)."""
        tsu = self.time_since_update
        try:
            known = math.isfinite(tsu) and tsu > 0.0
        except TypeError:
            known = False
        return self.stamp - tsu if known else self.stamp


# ---------------------------------------------------------------------------- spectra
def bhattacharyya(p: np.ndarray, q: np.ndarray, axis: int = -1,
                  dtype=np.float32) -> np.ndarray:
    """Bhattacharyya coefficient of amplitude spectra ``p`` (bins along ``axis``: -1 for
    (..., F), 0 for (F, K)) and ``q`` (F,), computed and returned in ``dtype`` (float32
    for the detector's arrays, float64 for the tracker's signature).

    Both are treated as distributions (negatives clipped to 0, normalised to unit sum):
    sum_i sqrt(p_i q_i) / sqrt(sum p * sum q), clipped to [0, 1]; 1 = same shape, 0 =
    disjoint support or an all-zero spectrum.
    """
    zero = dtype(0.0)
    p = np.maximum(np.asarray(p, dtype), zero)
    q = np.maximum(np.asarray(q, np.float64), 0.0)
    qs = float(q.sum())
    if qs <= 0:
        return np.zeros(np.delete(p.shape, axis % p.ndim), dtype)
    sq = np.sqrt(q / qs).astype(dtype)
    num = sq @ np.sqrt(p) if axis % p.ndim == 0 and p.ndim > 1 else np.sqrt(p) @ sq
    ps = p.sum(axis=axis)
    bc = num / np.sqrt(np.maximum(ps, dtype(1e-30)))
    return np.clip(np.where(ps > 0, bc, zero), 0.0, 1.0).astype(dtype)
