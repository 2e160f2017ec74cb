"""Detector -> tracker glue shared by the nodes and the offline tools (one algorithm,
two drivers). ROS-free.

``candidates_from_spectra`` is what the tracker node does with each ``diver/spectra``
message; ``Pipeline`` runs the same detector and tracker objects in one loop without DDS
(``diver-follow track``), taking the same parameter YAML as the nodes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from diver_follow.params import build_config, flatten
from diver_follow.detector import (DETECTOR_PARAMS, DetectorConfig, DirectionalDetector,
                                  load_reference)
from diver_follow.tracking import TRACKER_PARAMS, Candidate, DiverTracker, TrackerConfig

MAX_CANDIDATES = 8


def candidates_from_spectra(spectra, limit: int = MAX_CANDIDATES) -> list[Candidate]:
    """The ranked candidates of one spectra result/message as tracker measurements."""
    out = []
    for i in np.asarray(spectra.candidates, int)[:limit]:
        out.append(Candidate(
            x=float(spectra.centre[i, 0]), y=float(spectra.centre[i, 1]),
            score=float(spectra.score[i]), direction=int(spectra.direction[i]),
            velocity=(float(spectra.velocity[i, 0]), float(spectra.velocity[i, 1])),
            kick_hz=float(spectra.kick_hz[i]),
            spectrum=np.asarray(spectra.amplitude[i], np.float64),
            freqs=np.asarray(spectra.freqs, np.float64)))
    return out


class RangeProxy:
    """A quantity that grows as the diver comes closer, for the servo's surge axis.

    The paper (Fig. 8) notes that the low-band amplitude FALLS as the diver comes closer,
    so the proxy is the inverse square root of the kick-band energy of the candidate
    nearest the estimate (within ``radius_px``), low-pass filtered (``smoothing`` per
    measurement). ``update(spectra, est)`` returns the filtered value when this step
    measured it, else NaN: no candidate near a measured ("tracking", not coasting)
    estimate, or no usable band energy. A value is never carried over a step that did not
    measure it (the servo then holds surge and, after its ``stale_timeout``, ramps it
    down); the filter forgets on any state but "tracking" (a lost track, a new diver).
    """

    def __init__(self, radius_px: float = 80.0, smoothing: float = 0.2) -> None:
        self.radius_px = float(radius_px)
        self.smoothing = float(smoothing)
        self.reset()

    def reset(self) -> None:
        self._filtered = math.nan
        self.value = math.nan

    def update(self, spectra, est) -> float:
        if getattr(est, "state", None) != "tracking":
            self.reset()
            return self.value
        self.value = math.nan
        if (getattr(est, "coasting", True) or not (math.isfinite(est.x)
                                                   and math.isfinite(est.y))
                or len(spectra.candidates) == 0):
            return self.value
        idx = np.asarray(spectra.candidates, int)
        d = np.hypot(spectra.centre[idx, 0] - est.x, spectra.centre[idx, 1] - est.y)
        j = int(np.argmin(d))
        if d[j] > self.radius_px:
            return self.value
        energy = float(spectra.band_energy[idx[j]])
        if not (math.isfinite(energy) and energy > 0):
            return self.value
        measured = 1.0 / math.sqrt(energy)
        f = self._filtered
        self._filtered = measured if not math.isfinite(f) else (
            (1 - self.smoothing) * f + self.smoothing * measured)
        self.value = self._filtered
        return self.value


def load_node_params(path: str | Path | None, node: str) -> dict[str, Any]:
    """``ros__parameters`` of one node from a ROS 2 parameter YAML (``{}`` if the file has
    no block for it). The file is checked whole first, as ``diver-follow params --check``
    does (``config_tables.check_file``: a misspelt key or node block, a wrong structure
    or a bad value is a ParamError naming it), so the offline tools never run silently on
    defaults the user did not mean."""
    if path is None:
        return {}
    from diver_follow.config_tables import check_file

    doc = check_file(path)
    for key in (node, "/" + node, "/**"):
        block = doc.get(key)
        if isinstance(block, dict) and isinstance(block.get("ros__parameters"), dict):
            return flatten(block["ros__parameters"])  # yaw: {kp: ..} -> yaw.kp
    return {}


def core_values(values: dict[str, Any], specs) -> dict[str, Any]:
    names = {s.name for s in specs}
    return {k: v for k, v in values.items() if k in names}


@dataclass
class StepOutput:
    stamp: float
    spectra: Any        # SpectraResult or None while bootstrapping
    estimate: Any       # TrackEstimate
    range_proxy: float


class Pipeline:
    """Detector + tracker in one loop, as the two nodes run them (without DDS)."""

    def __init__(self, params_file: str | Path | None = None, reference_file: str | None = None,
                 detector_overrides: dict | None = None, tracker_overrides: dict | None = None):
        det_vals = core_values(load_node_params(params_file, "detector"), DETECTOR_PARAMS)
        det_vals.update(detector_overrides or {})
        trk_vals = core_values(load_node_params(params_file, "tracker"), TRACKER_PARAMS)
        trk_vals.update(tracker_overrides or {})
        self.detector_config = build_config(DetectorConfig, DETECTOR_PARAMS, det_vals)
        self.tracker_config = build_config(TrackerConfig, TRACKER_PARAMS, trk_vals)
        if reference_file is None:
            ref_name = load_node_params(params_file, "detector").get("reference_file", "")
            reference_file = ref_name or str(default_reference_file())
        self.reference = load_reference(reference_file)
        self.detector = DirectionalDetector(self.detector_config, reference=self.reference)
        self.tracker = DiverTracker(self.tracker_config)
        self._range = RangeProxy()

    def step(self, luminance: np.ndarray, stamp: float) -> StepOutput:
        size = (int(luminance.shape[1]), int(luminance.shape[0]))
        result = self.detector.process(luminance, stamp)
        if result is None:
            # Bootstrapping: the detector node publishes nothing yet, so the tracker node
            # sees nothing either; report the tracker's current (searching) estimate.
            return StepOutput(stamp, None, self.tracker.predict_to(stamp), math.nan)
        est = self.tracker.step(stamp, candidates_from_spectra(result), size)
        return StepOutput(stamp, result, est, self._range.update(result, est))


def share_file(*parts) -> Path:
    """A file the package installs under ``share/diver_follow`` (config/, launch/).

    Looked up through the ament index (a colcon or ROS install), then under this Python's
    prefix (a pip install into a venv), then in the source tree (a plain checkout).
    """
    import sys

    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("diver_follow"), *parts)
        if p.exists():
            return p
    except Exception:  # no ament index entry on this path: try the other places
        pass
    p = Path(sys.prefix, "share", "diver_follow", *parts)
    if p.exists():
        return p
    return Path(__file__).resolve().parent.parent.joinpath(*parts)


def default_reference_file() -> Path:
    """config/reference_spectrum.yaml as installed (or from the source tree)."""
    return share_file("config", "reference_spectrum.yaml")
