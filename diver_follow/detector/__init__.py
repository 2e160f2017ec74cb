"""The directional Fourier detector: where in the image is something kicking at 1-2 Hz?

Pure numpy/OpenCV (no ROS). ``DirectionalDetector.process(luminance, stamp)`` takes one
grey frame at a time and, once the first window is full, returns a ``SpectraResult`` for
every frame. The stages, one module each (docs/detector.md):

- ``window``: ring buffer, stamps, uniform resampling, the DFT matrices;
- ``operators``: the directional trajectories (the paper's 17) and their anchors;
- ``bands``: in-band peak, prominence, band ratio, Bhattacharyya coefficient;
- ``paper``: the paper's modes, ``scoring`` ratio and bhattacharyya;
- ``kickmap`` and ``probes``: the dense kick map with its probes and seeds (the default);
- ``hold``: holding a confirmed kick detection between kicks;
- ``egomotion``: the camera's own motion;
- ``facade``: ``DirectionalDetector``, which runs them.
"""

from diver_follow.detector.bands import bhattacharyya
from diver_follow.detector.config import (DETECTOR_PARAMS, STATUS_NO_CANDIDATE, STATUS_OK,
                                          DetectorConfig)
from diver_follow.detector.facade import MIN_SIDE, DirectionalDetector, build_reference
from diver_follow.detector.operators import Direction, direction_set
from diver_follow.detector.reference import (Reference, default_reference_path,
                                             load_reference, save_reference)
from diver_follow.detector.result import SpectraResult

__all__ = [
    "DETECTOR_PARAMS", "MIN_SIDE", "DetectorConfig", "DirectionalDetector", "Direction",
    "Reference", "SpectraResult", "STATUS_OK", "STATUS_NO_CANDIDATE", "bhattacharyya",
    "build_reference", "default_reference_path", "direction_set", "load_reference",
    "save_reference",
]
