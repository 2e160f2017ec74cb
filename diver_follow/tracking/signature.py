"""The running kick signature of the tracked diver (kick frequency and normalised
amplitude spectrum) and its similarity to a candidate."""

from __future__ import annotations

import math

import numpy as np

from ..types import bhattacharyya as _bc
from .estimate import Candidate

def _normalised(spectrum: np.ndarray | None) -> np.ndarray | None:
    if spectrum is None:
        return None
    a = np.abs(np.asarray(spectrum, dtype=float).ravel())
    if a.size == 0 or not np.all(np.isfinite(a)):
        return None
    total = float(a.sum())
    if total <= 0.0:
        return None
    return a / total


def bhattacharyya(p: np.ndarray, q: np.ndarray) -> float:
    """Bhattacharyya coefficient (``types.bhattacharyya``, float64) of two amplitude
    spectra of the same length, in [0, 1]; NaN when either is missing, empty, non-finite
    or all zero, or their lengths differ."""
    pn, qn = _normalised(p), _normalised(q)
    if pn is None or qn is None or pn.shape != qn.shape:
        return math.nan
    return float(_bc(pn, qn, dtype=np.float64))


class Signature:
    """Running kick signature: EMA of kick frequency and of the normalised spectrum."""

    def __init__(self) -> None:
        self.kick_hz = math.nan
        self.spectrum: np.ndarray | None = None
        self.freqs: np.ndarray | None = None
        self.updates = 0

    def _on_grid(self, c: Candidate) -> np.ndarray | None:
        spec = _normalised(c.spectrum)
        if spec is None:
            return None
        if self.spectrum is None:
            return spec
        if c.freqs is not None and self.freqs is not None:
            f = np.asarray(c.freqs, dtype=float).ravel()
            if f.shape == spec.shape and np.array_equal(f, self.freqs):
                return spec           # the signature's own grid (the usual case)
            if f.shape == spec.shape and np.all(np.isfinite(f)) and np.all(np.diff(f) > 0):
                if f.shape != self.freqs.shape or not np.allclose(f, self.freqs):
                    spec = _normalised(np.interp(self.freqs, f, spec, left=0.0, right=0.0))
                return spec
        return spec if spec.shape == self.spectrum.shape else None

    def update(self, c: Candidate, alpha: float) -> None:
        """Blend candidate ``c``'s kick frequency (Hz) and spectrum in with weight ``alpha``
        (the first update takes them as they are)."""
        a = 1.0 if self.updates == 0 else alpha
        if math.isfinite(c.kick_hz) and c.kick_hz > 0.0:
            self.kick_hz = (c.kick_hz if not math.isfinite(self.kick_hz)
                            else self.kick_hz + a * (c.kick_hz - self.kick_hz))
        spec = self._on_grid(c)
        if spec is not None:
            if self.spectrum is None:
                self.spectrum = spec
                if c.freqs is not None and np.shape(c.freqs) == spec.shape:
                    self.freqs = np.asarray(c.freqs, dtype=float).ravel().copy()
            else:
                self.spectrum = (1.0 - a) * self.spectrum + a * spec
        self.updates += 1

    def similarity(self, c: Candidate, kick_sigma_hz: float) -> float:
        """BC(spectra) x exp(-(dkick / kick_sigma)^2 / 2) in [0, 1]; NaN if unknown."""
        parts = []
        if math.isfinite(self.kick_hz) and math.isfinite(c.kick_hz) and c.kick_hz > 0.0:
            parts.append(math.exp(-0.5 * ((c.kick_hz - self.kick_hz) / kick_sigma_hz) ** 2))
        if self.spectrum is not None:
            spec = self._on_grid(c)
            if spec is not None:
                parts.append(float(_bc(spec, self.spectrum, dtype=np.float64)))
        return math.prod(parts) if parts else math.nan

