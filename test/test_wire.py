"""Message layouts: spectra round-trip through PointCloud2 and track through
DiagnosticArray; malformed messages raise WireError."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from diver_follow import wire
from diver_follow.nodes.common import header_at

pytest.importorskip("sensor_msgs.msg")


def _unit(v):
    return v / np.maximum(np.hypot(v[:, :1], v[:, 1:]), 1e-9)


def fake_result(k=5, f=7, cands=(3, 1)):
    rng = np.random.default_rng(3)
    return SimpleNamespace(
        stamp=12.5, image_size=(768, 576),
        freqs=(0.6667 * np.arange(1, f + 1)).astype(np.float32),
        start=rng.random((k, 2)) * (768, 576), end=rng.random((k, 2)) * (768, 576),
        centre=rng.random((k, 2)) * (768, 576), direction=np.arange(k, dtype=np.int32) % 17,
        velocity=_unit(rng.standard_normal((k, 2))), amplitude=rng.random((k, f)),
        band_energy=rng.random(k), ratio=rng.random(k), similarity=rng.random(k),
        kick_hz=rng.random(k) + 1, score=rng.random(k), candidates=np.array(cands),
        frame_rate=10.0, status="ok")


def test_spectra_round_trip_is_self_describing():
    res = fake_result()
    msg = wire.encode_spectra(res, header_at(12.5, "camera"))
    assert msg.width == 5 and msg.height == 1 and msg.header.frame_id == "camera"
    assert {f.name for f in msg.fields} >= {"x", "y", "z", "amplitude", "freq0", "rank"}
    out = wire.decode_spectra(msg)
    assert out.stamp == pytest.approx(12.5)
    assert out.image_size == (768, 576)
    np.testing.assert_allclose(out.freqs, res.freqs, rtol=1e-4)
    np.testing.assert_allclose(out.amplitude, res.amplitude, rtol=1e-6)
    np.testing.assert_allclose(out.centre, res.centre, rtol=1e-6)
    np.testing.assert_allclose(out.start, res.start, rtol=1e-6)
    np.testing.assert_allclose(out.velocity, res.velocity, rtol=1e-6)
    np.testing.assert_array_equal(out.direction, res.direction)
    np.testing.assert_array_equal(out.candidates, [3, 1])
    np.testing.assert_allclose(out.score, res.score, rtol=1e-6)
    assert out.frame_rate == 10.0


def test_spectra_with_no_candidates_and_serialisation():
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2

    res = fake_result(cands=())
    msg = wire.encode_spectra(res, header_at(1.0, "camera"))
    back = deserialize_message(serialize_message(msg), PointCloud2)
    out = wire.decode_spectra(back)
    assert out.candidates.size == 0 and out.amplitude.shape == (5, 7)


def test_spectra_rejects_foreign_clouds():
    msg = wire.encode_spectra(fake_result(), header_at(1.0, "camera"))
    msg.fields = [f for f in msg.fields if f.name != "rank"]
    with pytest.raises(wire.WireError, match="missing rank"):
        wire.decode_spectra(msg)
    msg = wire.encode_spectra(fake_result(), header_at(1.0, "camera"))
    msg.data = bytes(msg.data)[:-4]
    with pytest.raises(wire.WireError, match="data"):
        wire.decode_spectra(msg)
    res = fake_result()
    res.freqs = np.array([1, 2, 4, 5, 6, 7, 8], np.float32)
    with pytest.raises(wire.WireError, match="uniformly"):
        wire.encode_spectra(res, header_at(1.0, "camera"))


def test_track_round_trip_and_errors():
    vals = dict(x=10.0, y=20.0, cov_xx=1.0, cov_xy=0.5, cov_yy=2.0, vx=1.0, vy=-1.0,
                confidence=0.7, kick_hz=1.4, direction=4, coasting=True,
                time_since_update=0.2, image_w=768, image_h=576)
    msg = wire.encode_track(vals, "tracking", header_at(3.25, "camera"))
    t = wire.decode_track(msg)
    assert t.state == "tracking" and t.x == 10.0 and t.direction == 4 and t.coasting
    assert t.stamp == pytest.approx(3.25) and math.isnan(t.range_proxy)
    with pytest.raises(wire.WireError, match="state"):
        wire.encode_track(vals, "asleep", header_at(1.0, "c"))
    msg.status[0].message = "asleep"
    with pytest.raises(wire.WireError, match="unknown track state"):
        wire.decode_track(msg)


def _reference_encode(result):
    """The layout, spelled out field by field with a structured array (the way the
    encoder used to write it): the fast encoder must produce the same bytes."""
    freqs = np.asarray(result.freqs, np.float64)
    n_bins = int(freqs.size)
    k = len(result.direction)
    rec = np.zeros(k, dtype=wire._dtype(max(n_bins, 1)))
    for dst, src, i in (("x", "centre", 0), ("y", "centre", 1), ("start_x", "start", 0),
                        ("start_y", "start", 1), ("end_x", "end", 0), ("end_y", "end", 1),
                        ("vx", "velocity", 0), ("vy", "velocity", 1)):
        rec[dst] = np.asarray(getattr(result, src), np.float32).reshape(k, 2)[:, i]
    rec["z"] = result.score
    rec["direction"] = result.direction
    rank = np.full(k, -1, np.int32)
    rank[np.asarray(result.candidates, np.int64)] = np.arange(len(result.candidates))
    rec["rank"] = rank
    for name in ("band_energy", "ratio", "similarity", "kick_hz"):
        rec[name] = getattr(result, name)
    rec["freq0"] = freqs[0] if n_bins else 0.0
    rec["freq_step"] = float(freqs[1] - freqs[0]) if n_bins >= 2 else 0.0
    rec["frame_rate"] = result.frame_rate
    rec["image_w"], rec["image_h"] = result.image_size
    if n_bins:
        rec["amplitude"] = np.asarray(result.amplitude, np.float32).reshape(k, n_bins)
    return rec


@pytest.mark.parametrize("k,f,cands", [(5, 7, (3, 1)), (40, 12, ()), (3, 1, (0,)),
                                       (0, 7, ()), (6, 0, (2,))])
def test_spectra_bytes_match_the_field_by_field_layout(k, f, cands):
    res = fake_result(k=k, f=f, cands=cands)
    if f == 0:
        res.amplitude = np.zeros((k, 0))
    msg = wire.encode_spectra(res, header_at(2.0, "camera"))
    ref = _reference_encode(res)
    assert bytes(msg.data) == ref.tobytes()
    assert msg.point_step == ref.dtype.itemsize and msg.row_step == k * ref.dtype.itemsize
    assert [(p.name, p.offset, p.datatype, p.count) for p in msg.fields] == [
        (n, ref.dtype.fields[n][1], dict(wire.SCALAR_FIELDS).get(n, 7),
         f if n == "amplitude" else 1) for n in ref.dtype.names]
    out = wire.decode_spectra(msg)
    np.testing.assert_array_equal(out.centre, np.stack([ref["x"], ref["y"]], 1))
    np.testing.assert_array_equal(out.start, np.stack([ref["start_x"], ref["start_y"]], 1))
    np.testing.assert_array_equal(out.end, np.stack([ref["end_x"], ref["end_y"]], 1))
    np.testing.assert_array_equal(out.velocity, np.stack([ref["vx"], ref["vy"]], 1))
    np.testing.assert_array_equal(out.direction, ref["direction"])
    np.testing.assert_array_equal(out.score, ref["z"])
    for name in ("band_energy", "ratio", "similarity", "kick_hz"):
        np.testing.assert_array_equal(getattr(out, name), ref[name])
    assert out.amplitude.shape == (k, f) and out.amplitude.dtype == np.float32
    if f:
        np.testing.assert_array_equal(out.amplitude, ref["amplitude"].reshape(k, f))
    np.testing.assert_array_equal(out.candidates, list(cands))
    # decoded arrays are the decoder's own (writable, not views of the message buffer)
    assert out.centre.flags.writeable and out.amplitude.flags.writeable


@pytest.mark.parametrize("column", ["x", "vy", "freq0", "image_h", "amplitude"])
def test_spectra_non_finite_value_is_refused_naming_the_field(column):
    msg = wire.encode_spectra(fake_result(), header_at(1.0, "camera"))
    rec = np.frombuffer(bytes(msg.data), wire._dtype(7)).copy()
    rec[column][2] = np.nan
    msg.data = rec.tobytes()
    with pytest.raises(wire.WireError, match=f"non-finite {column} "):
        wire.decode_spectra(msg)
    # the per-point measures may be undefined
    msg2 = wire.encode_spectra(fake_result(), header_at(1.0, "camera"))
    rec = np.frombuffer(bytes(msg2.data), wire._dtype(7)).copy()
    rec["similarity"][1] = np.nan
    msg2.data = rec.tobytes()
    assert np.isnan(wire.decode_spectra(msg2).similarity[1])


@pytest.mark.parametrize("column,value,what", [
    ("x", 3e38, "outside the 768x576 image"), ("y", -150.0, "outside the 768x576 image"),
    ("x", 768 * 1.26, "outside"), ("start_x", 1e9, "far outside"),
    ("end_y", -2e3, "far outside"),
    ("vx", 30.0, "more than a unit vector")])
def test_spectra_points_outside_the_image_are_refused_with_a_reason(column, value, what):
    """Issue 17.5: absurd coordinates never reach the tracker."""
    msg = wire.encode_spectra(fake_result(), header_at(1.0, "camera"))
    rec = np.frombuffer(bytes(msg.data), wire._dtype(7)).copy()
    rec[column][2] = value
    msg.data = rec.tobytes()
    with pytest.raises(wire.WireError, match=what):
        wire.decode_spectra(msg)
    # a few px past the border is still a detector's point
    rec[column][2] = {"x": 775.0, "y": -6.0}.get(column, 0.0)
    msg.data = rec.tobytes()
    wire.decode_spectra(msg)


def test_track_coasting_state_round_trips_and_three_state_messages_still_decode():
    """Issue 15.2: "coasting" is a state on the wire; old messages decode unchanged."""
    vals = {"x": 1.0, "y": 2.0, "coasting": True, "time_since_update": 1.4}
    t = wire.decode_track(wire.encode_track(vals, "coasting", header_at(3.0, "cam")))
    assert t.state == "coasting" and t.coasting and t.time_since_update == 1.4
    t = wire.decode_track(wire.encode_track(vals, "tracking", header_at(3.0, "cam")))
    assert t.state == "tracking" and t.coasting and t.time_since_update == 1.4
