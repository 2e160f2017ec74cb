"""The one place that knows the message layouts (standard ROS 2 types only, no custom .msg).

``diver/spectra`` is a ``sensor_msgs/PointCloud2``: one point per directional operator,
carrying the source frame's header. Why PointCloud2: it is the standard message that holds
a header plus a table of named, typed columns of any width (``PointField.count`` lets one
column hold a whole amplitude spectrum), every ROS tool can echo, record and replay it, and
its ``x``/``y`` columns put the operators where RViz can show them. Columns (FLOAT32 unless
noted):

    x, y            newest subwindow centre, source-image pixels
    z               detection score (higher = more diver-like)
    start_x/_y      trajectory start in the current window (oldest sample), pixels
    end_x/_y        trajectory end (newest sample), pixels
    vx, vy          unit image-motion vector of the direction ((0, 0): toward/away)
    direction       INT32, index of the direction in the detector's direction set
    rank            INT32, 0 = best candidate, 1 = second, ...; -1 = not a candidate
    band_energy     energy in the kick band
    ratio           kick-band energy / higher-band energy
    similarity      Bhattacharyya coefficient to the reference spectrum, 0..1
    kick_hz         frequency of the in-band peak, Hz
    freq0, freq_step  bin k of ``amplitude`` is at freq0 + k * freq_step Hz
    frame_rate      measured input frame rate, Hz
    image_w, image_h  source image size, pixels
    amplitude       FLOAT32 x F (count = F): the amplitude spectrum, DC and mirror removed

``diver/track`` is a ``diagnostic_msgs/DiagnosticArray`` with the spectra's header and one
``DiagnosticStatus`` named ``diver_track`` whose ``message`` is the track state
(searching | tracking | coasting | lost; "coasting": a confirmed track whose last
measurement is older than the tracker's ``predict_timeout``, which the servo treats as
lost; messages of the older three-state layout decode unchanged, and their staleness
still shows in ``coasting`` and ``time_since_update``) and whose key/values are numbers:
x, y, cov_xx, cov_xy, cov_yy, vx, vy, confidence, kick_hz, direction, coasting (0/1),
time_since_update, image_w, image_h, range_proxy. Any user can ``echo`` it; the servo
reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .stamps import stamp_to_sec
from .types import TRACK_STATES
from .types import Estimate as TrackMessage

_F32, _I32 = 7, 5  # sensor_msgs/PointField FLOAT32, INT32

SCALAR_FIELDS = [
    ("x", _F32), ("y", _F32), ("z", _F32),
    ("start_x", _F32), ("start_y", _F32), ("end_x", _F32), ("end_y", _F32),
    ("vx", _F32), ("vy", _F32),
    ("direction", _I32), ("rank", _I32),
    ("band_energy", _F32), ("ratio", _F32), ("similarity", _F32), ("kick_hz", _F32),
    ("freq0", _F32), ("freq_step", _F32), ("frame_rate", _F32),
    ("image_w", _F32), ("image_h", _F32),
]


MAX_BINS = 65536            # amplitude bins per point; more is a corrupt field table
MAX_IMAGE_SIDE = 1 << 20    # pixels; image_w/image_h beyond this are corrupt
# Geometry, score, spectra and frequency axis: the detector always writes them finite, so a
# message with NaN/inf in one is corrupt and refused whole. The per-point measures
# (band_energy, ratio, similarity, kick_hz) may be undefined; consumers check them.
_MUST_BE_FINITE = ("x", "y", "z", "start_x", "start_y", "end_x", "end_y", "vx", "vy",
                   "freq0", "freq_step", "frame_rate", "image_w", "image_h", "amplitude")


class WireError(ValueError):
    """A message does not have the layout this module writes."""


def _dtype(n_bins: int) -> np.dtype:
    names = [n for n, _ in SCALAR_FIELDS] + ["amplitude"]
    formats = ["<f4" if t == _F32 else "<i4" for _, t in SCALAR_FIELDS]
    formats.append(("<f4", (n_bins,)) if n_bins else "<f4")
    return np.dtype({"names": names, "formats": formats})


# Every column is 4 bytes, so a point is a row of 4-byte words: the scalar fields in
# SCALAR_FIELDS order (word i = field i), then the amplitude bins. encode/decode work on
# that (points x words) float32 matrix (and its int32 view for the INT32 columns): a few
# block copies instead of one strided copy per named field.
_COL = {name: i for i, (name, _) in enumerate(SCALAR_FIELDS)}
_AMP = len(SCALAR_FIELDS)
# columns that must be finite: geometry + score (x .. vy) and frequency axis .. amplitude
_FINITE_BLOCKS = ((_COL["x"], _COL["vy"] + 1), (_COL["freq0"], None))
assert all(t == _F32 for _, t in SCALAR_FIELDS[:_COL["direction"]])
assert [n for n, _ in SCALAR_FIELDS[_COL["direction"]:_COL["band_energy"]]] == [
    "direction", "rank"]
assert all(t == _F32 for _, t in SCALAR_FIELDS[_COL["band_energy"]:])
assert [n for n in _MUST_BE_FINITE] == [n for n, _ in SCALAR_FIELDS[:_COL["vy"] + 1]] + [
    n for n, _ in SCALAR_FIELDS[_COL["freq0"]:]] + ["amplitude"]

_FIELDS_CACHE: dict = {}


def _point_fields(n_bins: int, field_cls) -> list:
    """The PointField list of the layout for ``n_bins`` (built once per layout; the
    entries are shared between messages: treat them as read-only)."""
    key = (n_bins, field_cls)
    fields = _FIELDS_CACHE.get(key)
    if fields is None:
        fields = _FIELDS_CACHE[key] = tuple(
            field_cls(name=name, offset=offset, datatype=datatype, count=count)
            for name, offset, datatype, count in _layout_signature(n_bins))
    return list(fields)


def _uniform_step(freqs: np.ndarray) -> float:
    """The bin spacing of ``freqs`` (WireError unless uniform, as np.allclose(rtol=1e-4,
    atol=1e-6) of each difference to the first)."""
    step = float(freqs[1] - freqs[0])
    d = np.diff(freqs)
    if not np.all(np.abs(d - step) <= 1e-6 + 1e-4 * abs(step)):
        raise WireError("freqs: bins are not uniformly spaced")
    return step


def encode_spectra(result, header, msg_cls=None, field_cls=None):
    """A detector result (``spectra.SpectraResult``) as a PointCloud2 with ``header``."""
    if msg_cls is None:
        from sensor_msgs.msg import PointCloud2, PointField

        msg_cls, field_cls = PointCloud2, PointField
    freqs = np.asarray(result.freqs, np.float64)
    n_bins = int(freqs.size)
    step = _uniform_step(freqs) if n_bins >= 2 else 0.0
    f0 = float(freqs[0]) if n_bins else 0.0
    k = int(len(result.direction))
    words = _AMP + max(n_bins, 1)
    mat = np.zeros((k, words), "<f4")
    ints = mat.view("<i4")
    c = _COL
    mat[:, c["x"]:c["x"] + 2] = np.asarray(result.centre, np.float32).reshape(k, 2)
    mat[:, c["z"]] = result.score
    mat[:, c["start_x"]:c["start_x"] + 2] = np.asarray(result.start, np.float32).reshape(k, 2)
    mat[:, c["end_x"]:c["end_x"] + 2] = np.asarray(result.end, np.float32).reshape(k, 2)
    mat[:, c["vx"]:c["vx"] + 2] = np.asarray(result.velocity, np.float32).reshape(k, 2)
    ints[:, c["direction"]] = result.direction
    rank = ints[:, c["rank"]]
    rank[:] = -1
    cands = np.asarray(result.candidates, np.int64)
    rank[cands] = np.arange(cands.size, dtype=np.int32)
    for name in ("band_energy", "ratio", "similarity", "kick_hz"):
        mat[:, c[name]] = getattr(result, name)
    mat[:, c["freq0"]:_AMP] = (f0, step, float(result.frame_rate),
                               float(result.image_size[0]), float(result.image_size[1]))
    if n_bins:
        mat[:, _AMP:] = np.asarray(result.amplitude, np.float32).reshape(k, n_bins)
    msg = msg_cls()
    msg.header = header
    msg.height, msg.width = 1, k
    msg.fields = _point_fields(n_bins, field_cls)
    msg.is_bigendian = False
    msg.point_step = 4 * words
    msg.row_step = 4 * words * k
    msg.is_dense = True
    msg.data = mat.tobytes()
    return msg


@dataclass
class DecodedSpectra:
    """What a consumer recovers from ``diver/spectra`` alone (same names as SpectraResult)."""

    stamp: float
    image_size: tuple
    freqs: np.ndarray
    start: np.ndarray
    end: np.ndarray
    centre: np.ndarray
    direction: np.ndarray
    velocity: np.ndarray
    amplitude: np.ndarray
    band_energy: np.ndarray
    ratio: np.ndarray
    similarity: np.ndarray
    kick_hz: np.ndarray
    score: np.ndarray
    candidates: np.ndarray
    frame_rate: float
    status: str = "ok"


def _layout_signature(n_bins: int) -> tuple:
    """(name, offset, datatype, count) of every field, as ``encode_spectra`` writes them."""
    sig = _SIGNATURES.get(n_bins)
    if sig is None:
        dt = _dtype(max(n_bins, 1))
        kinds = dict(SCALAR_FIELDS)
        sig = _SIGNATURES[n_bins] = tuple(
            (name, dt.fields[name][1], _F32 if name == "amplitude" else kinds[name],
             n_bins if name == "amplitude" else 1) for name in dt.names)
    return sig


_SIGNATURES: dict = {}


def _check_fields(msg) -> tuple[int, np.dtype]:
    """Validate the field table; return (amplitude bins, record dtype)."""
    fields = msg.fields
    if len(fields) == _AMP + 1:  # fast path: exactly the table encode_spectra writes
        amp = fields[_AMP]
        if amp.name == "amplitude":
            n_bins = int(amp.count)
            if 0 <= n_bins <= MAX_BINS and tuple(
                    (f.name, int(f.offset), int(f.datatype), int(f.count))
                    for f in fields) == _layout_signature(n_bins):
                return n_bins, _dtype(max(n_bins, 1))
    names = {f.name: f for f in fields}
    missing = [n for n, _ in SCALAR_FIELDS if n not in names] + (
        [] if "amplitude" in names else ["amplitude"])
    if missing:
        raise WireError(f"fields: not a diver/spectra cloud, missing {', '.join(missing)}")
    kinds = dict(SCALAR_FIELDS)
    for name, f in names.items():
        want = _F32 if name == "amplitude" else kinds.get(name)
        if want is not None and (int(f.datatype) != want
                                 or (name != "amplitude" and int(f.count) != 1)):
            raise WireError(f"fields: {name} has datatype {f.datatype} x {f.count}, expected "
                            f"{want} x {'F' if name == 'amplitude' else 1}")
    if msg.is_bigendian:
        raise WireError("is_bigendian: the layout is little-endian")
    n_bins = int(names["amplitude"].count)
    if n_bins > MAX_BINS:
        raise WireError(f"fields: amplitude has {n_bins} bins, more than {MAX_BINS}")
    dt = _dtype(max(n_bins, 1))
    if int(msg.point_step) != dt.itemsize:
        raise WireError(f"point_step: {msg.point_step}, expected {dt.itemsize} for {n_bins} bins")
    for name in dt.names:
        if int(names[name].offset) != dt.fields[name][1]:
            raise WireError(f"fields: {name} at offset {names[name].offset}, expected "
                            f"{dt.fields[name][1]}")
    return n_bins, dt


# how far outside the image a point's centre may sit, as a fraction of the image side
# (the detector's subwindow centres reach a few px past the border, e.g. after ego-motion
# compensation); a trajectory's start/end may reach one image side beyond the borders
EDGE_MARGIN = 0.25


def _check_geometry(mat: np.ndarray, w: float, h: float) -> None:
    """WireError unless every point's centre (x, y) lies in the w x h image (with a margin
    of ``EDGE_MARGIN`` x the side), its start/end within one image side of it and (vx, vy)
    is at most a unit vector: numbers a detector can produce. Garbage coordinates would
    reach the tracker's filter (a sigma-point spread lost under a huge mean is a singular
    covariance)."""
    c = _COL
    x, y = mat[:, c["x"]], mat[:, c["y"]]
    mx, my = EDGE_MARGIN * w, EDGE_MARGIN * h
    bad = np.flatnonzero((x < -mx) | (x > w + mx) | (y < -my) | (y > h + my))
    if bad.size:
        i = int(bad[0])
        raise WireError(f"values: point {i} at ({float(x[i]):.4g}, {float(y[i]):.4g}) px lies "
                        f"outside the {w:g}x{h:g} image ({bad.size} such points)")
    for name in ("start_x", "end_x"):
        px, py = mat[:, c[name]], mat[:, c[name] + 1]
        far = (np.abs(px - 0.5 * w) > 1.5 * w) | (np.abs(py - 0.5 * h) > 1.5 * h)
        if far.any():
            i = int(np.flatnonzero(far)[0])
            raise WireError(f"values: point {i}'s {name[:-2]} ({float(px[i]):.4g}, "
                            f"{float(py[i]):.4g}) px is far outside the {w:g}x{h:g} image")
    v2 = (mat[:, c["vx"]].astype(np.float64) ** 2 + mat[:, c["vy"]].astype(np.float64) ** 2)
    if np.any(v2 > 1.0 + 1e-3):
        i = int(np.argmax(v2))
        raise WireError(f"values: point {i}'s (vx, vy) has length {math.sqrt(v2[i]):.4g}, "
                        "more than a unit vector")


def decode_spectra(msg) -> DecodedSpectra:
    n_bins, dt = _check_fields(msg)
    if msg.is_bigendian:
        raise WireError("is_bigendian: the layout is little-endian")
    k = int(msg.width) * int(msg.height)
    if int(msg.point_step) != dt.itemsize:
        raise WireError(f"point_step: {msg.point_step}, expected {dt.itemsize} for {n_bins} bins")
    buf = np.frombuffer(msg.data, np.uint8)
    if buf.size != k * dt.itemsize:
        raise WireError(f"data: {buf.size} bytes, expected {k} points x {dt.itemsize}")
    mat = buf.view("<f4").reshape(k, dt.itemsize // 4)
    ints = mat.view("<i4")
    for lo, hi in _FINITE_BLOCKS:
        if not np.isfinite(mat[:, lo:hi]).all():
            rec = buf.view(dt)
            bad = next(n for n in _MUST_BE_FINITE if not np.all(np.isfinite(rec[n])))
            raise WireError(f"values: non-finite {bad} (the detector never writes one)")
    c = _COL
    if k:
        w, h = float(mat[0, c["image_w"]]), float(mat[0, c["image_h"]])
        if not (0 < w <= MAX_IMAGE_SIDE and 0 < h <= MAX_IMAGE_SIDE):
            raise WireError(f"values: image size {w:g}x{h:g} is not a plausible image")
        _check_geometry(mat, w, h)
        f0, step = float(mat[0, c["freq0"]]), float(mat[0, c["freq_step"]])
        rate = float(mat[0, c["frame_rate"]])
        size = (int(w), int(h))
    else:
        f0 = step = rate = 0.0
        size = (0, 0)
    freqs = (f0 + step * np.arange(n_bins)).astype(np.float32)
    rank = ints[:, c["rank"]]
    order = np.flatnonzero(rank >= 0)
    cands = order[np.argsort(rank[order], kind="stable")].astype(np.int32)

    def cols(name, n=1):
        i = c[name]
        return np.array(mat[:, i:i + n] if n > 1 else mat[:, i], np.float32)

    return DecodedSpectra(
        stamp=stamp_to_sec(msg.header.stamp), image_size=size, freqs=freqs,
        start=cols("start_x", 2), end=cols("end_x", 2), centre=cols("x", 2),
        direction=np.array(ints[:, c["direction"]], np.int32), velocity=cols("vx", 2),
        amplitude=np.array(mat[:, _AMP:_AMP + n_bins], np.float32),
        band_energy=cols("band_energy"), ratio=cols("ratio"), similarity=cols("similarity"),
        kick_hz=cols("kick_hz"), score=cols("z"), candidates=cands, frame_rate=rate)


# ---------------------------------------------------------------------------- track
TRACK_KEYS = ("x", "y", "cov_xx", "cov_xy", "cov_yy", "vx", "vy", "confidence", "kick_hz",
              "direction", "coasting", "time_since_update", "image_w", "image_h",
              "range_proxy")


def encode_track(values: dict, state: str, header, hardware_id: str = "camera"):
    """``values`` has the TRACK_KEYS (missing ones are NaN); returns a DiagnosticArray."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    if state not in TRACK_STATES:
        raise WireError(f"state: {state!r} is not one of {TRACK_STATES}")
    level = {"tracking": DiagnosticStatus.OK, "coasting": DiagnosticStatus.WARN,
             "lost": DiagnosticStatus.WARN, "searching": DiagnosticStatus.OK}[state]
    st = DiagnosticStatus(level=level, name="diver_track", message=state,
                          hardware_id=hardware_id)
    st.values = [KeyValue(key=k, value=_num(values.get(k, math.nan))) for k in TRACK_KEYS]
    arr = DiagnosticArray()
    arr.header = header
    arr.status = [st]
    return arr


def _num(v) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    return repr(float(v))


def decode_track(msg) -> TrackMessage:
    sts = [s for s in msg.status if s.name == "diver_track"]
    if not sts:
        raise WireError("status: no 'diver_track' entry")
    st = sts[0]
    if st.message not in TRACK_STATES:
        raise WireError(f"message: unknown track state {st.message!r}")
    vals = {}
    for kv in st.values:
        if kv.key in TRACK_KEYS:
            try:
                vals[kv.key] = float(kv.value)
            except ValueError:
                raise WireError(f"values: {kv.key}={kv.value!r} is not a number") from None
    for k in TRACK_KEYS:
        vals.setdefault(k, math.nan)
    d = vals["direction"]
    return TrackMessage(stamp=stamp_to_sec(msg.header.stamp), state=st.message,
                        direction=int(d) if math.isfinite(d) else -1,
                        coasting=bool(vals["coasting"] == 1.0),
                        **{k: vals[k] for k in TRACK_KEYS if k not in ("direction",
                                                                        "coasting")})
