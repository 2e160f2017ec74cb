"""The reference amplitude spectrum of a kick (the paper's mode (b)): YAML I/O, the
synthetic default, and its values on a window's bins."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from diver_follow.detector.window import dft_matrix


@dataclass(frozen=True)
class Reference:
    """A reference amplitude spectrum (Hz, amplitude) plus free-form metadata."""

    freqs: np.ndarray
    amplitude: np.ndarray
    meta: dict = field(default_factory=dict)


def checked_reference(freqs, amplitude, meta=None) -> Reference:
    """A ``Reference`` from (freq, amplitude) pairs; ValueError naming what is wrong."""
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


def as_reference(reference) -> Reference | None:
    """A ``Reference``, a (freqs, amplitude) pair, or None (the synthetic one), checked."""
    if reference is None:
        return None
    if isinstance(reference, Reference):
        return checked_reference(reference.freqs, reference.amplitude, reference.meta)
    freqs, amp = reference
    return checked_reference(freqs, amp, {})


def synthetic_kick_spectrum(cfg, m: int, dt: float) -> np.ndarray:
    """Mean amplitude spectrum (F,) of pure sinusoidal kicks across the band (and, with
    ``cfg.harmonic``, their second harmonics below Nyquist) on an M-sample grid ``dt`` s
    apart."""
    spec, _ = dft_matrix(m, dt, cfg.decay_s)
    t = np.arange(m) * dt
    fk = np.linspace(cfg.band_lo_hz, cfg.band_hi_hz, 9)
    if cfg.harmonic:  # antiphase legs: the second harmonic alone
        fk = np.concatenate([fk, 2 * fk[2 * fk < 0.5 / dt]])
    ph = np.linspace(0.0, 2 * np.pi, 6, endpoint=False)
    sig = np.sin(2 * np.pi * fk[:, None, None] * t[None, None, :] + ph[None, :, None])
    x = sig.reshape(-1, m) @ spec
    nb = spec.shape[1] // 2
    return np.hypot(x[:, :nb], x[:, nb:]).mean(axis=0)


class ReferenceBins:
    """The reference on a window's bins (interpolated, or the synthetic one), kept while
    the bins, the config and the reference repeat."""

    def __init__(self):
        self._key = None
        self._value = None

    def get(self, reference: Reference | None, cfg, freqs: np.ndarray, m: int,
            dt: float) -> np.ndarray:
        key = (len(freqs), round(float(freqs[0]), 6) if len(freqs) else 0.0, cfg,
               id(reference))
        if self._key == key:
            return self._value
        if reference is None:
            ref = synthetic_kick_spectrum(cfg, m, dt)
        else:
            rf, ra = reference.freqs, reference.amplitude
            ref = np.interp(freqs, rf, ra, left=float(ra[0]), right=0.0)
        self._key, self._value = key, ref
        return ref

    def clear(self) -> None:
        self._key = self._value = None


def save_reference(path, freqs, amplitude, meta: dict | None = None,
                   comment: str | None = None) -> None:
    """Write a reference spectrum YAML: ``freqs_hz``, ``amplitude``, ``meta``; ``comment``
    lines go at the top as YAML comments."""
    import yaml

    ref = checked_reference(freqs, amplitude, meta)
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
    """Read a reference spectrum YAML written by ``save_reference`` (ValueError if bad,
    missing or unreadable)."""
    import yaml

    try:
        doc = yaml.safe_load(Path(path).read_text())
    except OSError as exc:          # missing, a directory, no permission: say which
        raise ValueError(f"reference {path}: cannot be read "
                         f"({exc.strerror or type(exc).__name__})") from exc
    except UnicodeDecodeError as exc:
        raise ValueError(f"reference {path}: not a text file ({exc.reason})") from exc
    except yaml.YAMLError as exc:
        raise ValueError(f"reference {path}: not valid YAML ({exc})") from exc
    if not isinstance(doc, dict) or "freqs_hz" not in doc or "amplitude" not in doc:
        raise ValueError(f"reference {path}: needs keys freqs_hz and amplitude")
    try:
        return checked_reference(doc["freqs_hz"], doc["amplitude"], doc.get("meta") or {})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"reference {path}: {exc}") from exc


def default_reference_path() -> Path:
    """config/reference_spectrum.yaml in the source tree (installed: share/diver_follow)."""
    return Path(__file__).resolve().parents[2] / "config" / "reference_spectrum.yaml"
