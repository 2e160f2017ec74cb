"""Message layouts: spectra round-trip through PointCloud2 and track through
DiagnosticArray; malformed messages raise WireError."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from diver_follow import wire
from diver_follow.nodes.common import header_at

pytest.importorskip("sensor_msgs.msg")


def fake_result(k=5, f=7, cands=(3, 1)):
    rng = np.random.default_rng(3)
    return SimpleNamespace(
        stamp=12.5, image_size=(768, 576),
        freqs=(0.6667 * np.arange(1, f + 1)).astype(np.float32),
        start=rng.random((k, 2)) * 700, end=rng.random((k, 2)) * 700,
        centre=rng.random((k, 2)) * 700, direction=np.arange(k, dtype=np.int32) % 17,
        velocity=rng.standard_normal((k, 2)), amplitude=rng.random((k, f)),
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
