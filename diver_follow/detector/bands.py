"""Spectral measures of the operators: the kick band's bins, the in-band peak and its
prominence, the band/high-band energy ratio and the Bhattacharyya coefficient.

All spectra here are amplitude spectra laid out bins x operators, (F, K), so that the
per-bin steps run along contiguous rows; ``freqs`` (F,) are the bin frequencies in Hz,
DC removed, evenly spaced from ``freqs[0]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import bhattacharyya

EPS = np.float32(1e-6)


def as_slice(ix: np.ndarray):
    """A run of consecutive indices as a slice (a view when indexing), else the indices."""
    ix = np.asarray(ix)
    if len(ix) and int(ix[-1]) - int(ix[0]) + 1 == len(ix) and np.all(np.diff(ix) == 1):
        return slice(int(ix[0]), int(ix[-1]) + 1)
    return ix


def band_masks(cfg, freqs: np.ndarray, harmonic: int = 1):
    """(band, near) masks for the kick band times ``harmonic``: the bins within a quarter
    bin of [h*lo, h*hi], and the out-of-band neighbours used for prominence (every bin
    below, and above up to half a band width)."""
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


def kick_bands(cfg, freqs: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """[(harmonic, band, near)]: the fundamental band, plus the second harmonic's when
    ``cfg.harmonic`` is on and it is resolved below Nyquist."""
    out = [(1, *band_masks(cfg, freqs, 1))]
    if cfg.harmonic:
        band2, near2 = band_masks(cfg, freqs, 2)
        if band2.sum() >= cfg.min_band_bins and near2.any():
            out.append((2, band2, near2))
    return out


@dataclass(frozen=True, eq=False)
class BandTables:
    """Bin indices of one bin layout: per kick band (harmonic, band bins, neighbour bins,
    neighbour count) as slices where they are runs; the bins above every band; the
    fundamental's bin count; the bins compared with the reference; descending ranks per
    band length; whether a band touches the first or last bin; the kick bins (all bands)
    and the first of them (the bins below are the low ones)."""

    bands: list
    above: np.ndarray
    above_s: object
    nband: int
    sim: object
    rank: dict
    edge: bool
    kick: object
    first: int


def band_tables(cfg, freqs: np.ndarray) -> BandTables:
    """The ``BandTables`` of ``freqs`` under ``cfg``'s band settings."""
    raw = []
    top = np.zeros(len(freqs), bool)
    for h, band, near in kick_bands(cfg, freqs):
        top |= band
        if band.any():
            raw.append((h, np.flatnonzero(band), np.flatnonzero(near)))
    above = (np.flatnonzero(freqs > freqs[top].max() + 1e-9) if top.any()
             else np.zeros(0, np.int64))
    kick = np.unique(np.concatenate([b for _, b, _ in raw])) if raw else np.zeros(0, np.int64)
    kick_s = as_slice(kick)
    first = int(kick_s.start if isinstance(kick_s, slice) else (kick.min() if len(kick) else 0))
    return BandTables(
        bands=[(h, as_slice(b), as_slice(n), len(n)) for h, b, n in raw],
        above=above, above_s=as_slice(above),
        nband=int(band_masks(cfg, freqs, 1)[0].sum()),
        sim=as_slice(np.flatnonzero(freqs <= cfg.similarity_max_hz + 1e-9)),
        rank={len(b): np.arange(len(b), 0, -1, dtype=np.int16 if len(b) < 30000
                                else np.int32)[:, None] for _, b, _ in raw},
        edge=any(int(b.min()) == 0 or int(b.max()) == len(freqs) - 1 for _, b, _ in raw),
        kick=kick_s, first=first)


class BandCache:
    """``band_tables`` kept while the bin layout and the band settings repeat."""

    _FIELDS = ("band_lo_hz", "band_hi_hz", "harmonic", "min_band_bins", "similarity_max_hz")

    def __init__(self):
        self._key = None
        self._tables: BandTables | None = None

    def get(self, cfg, freqs: np.ndarray) -> BandTables:
        key = (len(freqs), round(float(freqs[0]), 9) if len(freqs) else 0.0,
               *(getattr(cfg, f) for f in self._FIELDS))
        if self._key != key:
            self._key, self._tables = key, band_tables(cfg, freqs)
        return self._tables

    def clear(self) -> None:
        self._key = self._tables = None


def band_peaks(ampt: np.ndarray, a2t: np.ndarray | None, bt: BandTables) -> dict:
    """The in-band peak of each column of ``ampt`` (F, K): of the band or its second
    harmonic, whichever stands out more (peak x prominence; the fundamental wins ties).

    Returns ``peak`` and ``prom`` (peak / largest neighbour bin) (K,) float32; with the
    energies ``a2t`` (F, K) also ``pk`` (the peak's bin, the first of equal ones), ``harm``
    (its harmonic, float32) and ``band_e`` (energy in every kick band).
    """
    k = ampt.shape[1]
    full = a2t is not None
    band_e = np.zeros(k, np.float32) if full else None
    peak = prom = pk = hsel = None
    for h, bi, near, n_near in bt.bands:
        sub = ampt[bi]
        p_h = sub.max(axis=0)
        n_h = ampt[near].max(axis=0) if n_near else np.zeros(k, np.float32)
        prom_h = p_h / (n_h + EPS)
        j_h = None
        if full:
            # the first bin holding the peak: the largest descending rank among them
            nr = len(sub)
            first = np.subtract(nr, (np.equal(sub, p_h) * bt.rank[nr]).max(axis=0),
                                dtype=np.int64)
            np.minimum(first, nr - 1, out=first)                    # (all-NaN: the last)
            j_h = first + bi.start if isinstance(bi, slice) else bi[first]
            band_e += a2t[bi].sum(axis=0)
        if peak is None:
            peak, prom, pk, hsel = p_h, prom_h, j_h, np.ones(k, np.float32)
            continue
        take = prom_h * p_h > prom * peak
        peak, prom = np.where(take, p_h, peak), np.where(take, prom_h, prom)
        if full:
            pk = np.where(take, j_h, pk)
            hsel = np.where(take, np.float32(h), hsel)
    if peak is None:
        peak, prom = np.zeros(k, np.float32), np.zeros(k, np.float32)
        pk, hsel = np.zeros(k, np.int64), np.ones(k, np.float32)
    return {"peak": peak, "prom": prom, "pk": pk, "harm": hsel, "band_e": band_e}


def _refined_kick(ampt, freqs, bt: BandTables, peak, pk, harm) -> np.ndarray:
    """Kick frequency (Hz) from the peak bin, refined by a parabola through its two
    neighbours (no refinement at the first or last bin), divided by the harmonic."""
    nb, k = ampt.shape
    at = pk * k + np.arange(k)
    flat = ampt.reshape(-1)
    am = np.take(flat, at - k, mode="clip")
    ap = np.take(flat, at + k, mode="clip")
    den = am - 2 * peak + ap
    off = np.zeros(k, np.float32)
    np.divide(0.5 * (am - ap), den, out=off, where=np.abs(den) > 1e-12)
    off = np.minimum(np.maximum(off, -0.5), 0.5)
    if bt.edge:
        off = np.where((pk > 0) & (pk < nb - 1), off, 0.0)
    return np.where(peak > 0, (freqs[pk] + off * freqs[0]) / harm, 0.0)


def metrics(ampt: np.ndarray, a2t: np.ndarray, freqs: np.ndarray, bt: BandTables,
            ref: np.ndarray) -> dict:
    """Per-operator measures of amplitude spectra ``ampt`` (F, K) with energies ``a2t``:
    ``band_peaks``' peak, prom, pk, band_e, plus ``kick`` (Hz), ``ratio`` (band / higher-band
    energy, at most 1e6) and ``sim`` (Bhattacharyya coefficient to ``ref`` (F,) up to
    similarity_max_hz)."""
    k = ampt.shape[1]
    bp = band_peaks(ampt, a2t, bt)
    kick = _refined_kick(ampt, freqs, bt, bp["peak"], bp["pk"], bp["harm"])
    high_e = a2t[bt.above_s].sum(axis=0) if len(bt.above) else np.zeros(k, np.float32)
    ratio = np.minimum(bp["band_e"] / (high_e + EPS), np.float32(1e6))
    sim = bhattacharyya(ampt[bt.sim], ref[bt.sim], axis=0)
    return {"peak": bp["peak"], "prom": bp["prom"], "pk": bp["pk"], "band_e": bp["band_e"],
            "kick": kick, "ratio": ratio, "sim": sim}


def op_score(peak: np.ndarray, prom: np.ndarray, min_prominence: float) -> np.ndarray:
    """An operator's (or probe's) map-mode score: in-band peak x min(1, prominence /
    ``min_prominence``), float32."""
    return np.asarray(peak * np.minimum(1.0, prom / max(min_prominence, EPS)), np.float32)
