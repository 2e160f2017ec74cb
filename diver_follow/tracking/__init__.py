"""UKF tracker of the diver's image position (paper Sec. III-C), ROS-free.

The detector hands over, once per frame, a ranked list of :class:`Candidate` (best first);
:class:`DiverTracker` turns it into a :class:`TrackEstimate`. The stages, one module each
(``docs/tracker.md`` describes them and the measurements behind the defaults):

* ``config``: the parameter table ``TRACKER_PARAMS`` and ``TrackerConfig``;
* ``estimate``: ``Candidate`` in, ``TrackEstimate`` out, ``reported_state``;
* ``motion``: ``DiverMotionModel``, the transition f(x, dt) and process noise Q(dt);
* ``ukf``: the filterpy UKF on that model (build, predict, update, check);
* ``signature``: the running kick signature and its similarity to a candidate;
* ``gating``: chi-square gate and the cost that selects a candidate;
* ``track``: one track's bookkeeping and lifecycle rules;
* ``tracklets``: the other divers' tracklets and the hand-over rule;
* ``tracker``: ``DiverTracker``, which runs them per frame.
"""

from ..types import FILTER_STATES
from .config import TRACKER_PARAMS, TrackerConfig
from .estimate import Candidate, TrackEstimate, reported_state
from .motion import DiverMotionModel
from .signature import Signature, bhattacharyya
from .tracker import MAX_COORD_PX, MAX_WARNINGS, DiverTracker
from .tracklets import MAX_TRACKLETS
from .ukf import FilterFailure

STATES = FILTER_STATES

__all__ = [
    "MAX_COORD_PX", "MAX_TRACKLETS", "MAX_WARNINGS", "STATES", "TRACKER_PARAMS", "Candidate",
    "DiverMotionModel", "DiverTracker", "FilterFailure", "Signature", "TrackEstimate",
    "TrackerConfig", "bhattacharyya", "reported_state",
]
