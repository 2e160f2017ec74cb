"""The shared definitions in ``diver_follow.types`` and ``diver_follow.stamps``: one owner
each, used by every module that needs them, with the behaviour they document."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from diver_follow import control, types, wire
from diver_follow.detector import bands
from diver_follow.stamps import ns_to_stamp, sec_to_stamp, stamp_to_ns, stamp_to_sec
from diver_follow.tracking import STATES, Signature, bhattacharyya, Candidate


def test_track_states_have_one_owner_and_the_wire_strings():
    assert types.TRACK_STATES == ("searching", "tracking", "coasting", "lost")
    assert wire.TRACK_STATES is types.TRACK_STATES
    assert control.TRACK_STATES is types.TRACK_STATES
    assert STATES == types.FILTER_STATES and set(STATES) < set(types.TRACK_STATES)


def test_the_decoded_track_is_the_servos_estimate():
    assert wire.TrackMessage is types.Estimate and control.Estimate is types.Estimate
    est = types.Estimate(10.0, "tracking", 1.0, 2.0, 640.0, 480.0, time_since_update=0.25)
    assert est.measured_at() == 9.75
    assert types.Estimate(10.0, "lost", 0, 0, 1, 1, time_since_update=math.nan
                          ).measured_at() == 10.0
    assert types.Estimate(10.0, "lost", 0, 0, 1, 1, time_since_update="x").measured_at() == 10.0


def test_one_bhattacharyya_for_the_detector_and_the_tracker():
    assert bands.bhattacharyya is types.bhattacharyya
    rng = np.random.default_rng(3)
    p, q = rng.random(12), rng.random(12)
    want = np.sum(np.sqrt(p / p.sum() * q / q.sum()))
    assert bhattacharyya(p, q) == pytest.approx(want, rel=1e-12)
    assert types.bhattacharyya(p, q).dtype == np.float32
    assert float(types.bhattacharyya(p, q)) == pytest.approx(want, rel=1e-6)
    cols = types.bhattacharyya(np.stack([p, q, np.zeros(12)], axis=1), q, axis=0)
    np.testing.assert_allclose(cols, [want, 1.0, 0.0], rtol=1e-6)
    sig = Signature()
    sig.update(Candidate(0, 0, 1.0, spectrum=q), 0.1)
    assert sig.similarity(Candidate(0, 0, 1.0, spectrum=p), 0.3) == pytest.approx(want,
                                                                                  rel=1e-12)


@pytest.mark.parametrize("t", [0.0, 0.1, 1.5, 1_700_000_000.1, 1_700_000_123.456789012,
                               1_699_999_999.9999999996])
def test_stamp_seconds_round_trip(t):
    sec, nsec = sec_to_stamp(t)
    assert 0 <= nsec < 1_000_000_000
    assert stamp_to_sec(SimpleNamespace(sec=sec, nanosec=nsec)) == t


def _stamp(parts):
    return SimpleNamespace(sec=parts[0], nanosec=parts[1])


def test_stamp_round_trip_over_many_bag_times():
    rng = np.random.default_rng(0)
    for ns in 1_700_000_000 * 10**9 + rng.integers(0, 10**12, 2000):
        stamp = _stamp(ns_to_stamp(int(ns)))
        assert stamp_to_ns(stamp) == ns
        t = stamp_to_sec(stamp)
        assert stamp_to_sec(_stamp(sec_to_stamp(t))) == t   # the node's header_at path


def test_negative_seconds_give_stamp_zero():
    assert sec_to_stamp(-3.2) == (0, 0)
    assert sec_to_stamp(-1e-12) == (0, 0)
    assert sec_to_stamp(-0.0) == (0, 0)


def test_a_non_finite_time_is_no_stamp():
    for t in (math.nan, math.inf):
        with pytest.raises(ValueError, match="not finite"):
            sec_to_stamp(t)
