"""diver_follow.stamps: the shared outlier/jump rule and the stamp clock (pure, fast)."""

import math

import pytest

from diver_follow.stamps import JUMP_CONFIRM, StampClock, StampGuard, StampTimeline


def test_guard_ok_stale_outlier_and_jump():
    g = StampGuard(max_forward=5.0, back_tolerance=0.1)
    assert [g.check(t) for t in (10.0, 10.1, 10.1, 10.05)] == ["ok", "ok", "ok", "stale"]
    assert g.check(1e8) == "outlier" and g.check(-1e8) == "outlier"
    assert g.check(10.2) == "ok" and g.outliers == 2 and g.last == 10.2
    # a bag loop: JUMP_CONFIRM consecutive stamps consistent with each other
    verdicts = [g.check(1.0 + 0.1 * k) for k in range(JUMP_CONFIRM)]
    assert verdicts == ["outlier"] * (JUMP_CONFIRM - 1) + ["jump"]
    assert g.jumps == 1 and g.last == pytest.approx(1.0 + 0.1 * (JUMP_CONFIRM - 1))
    assert g.check(g.last + 0.1) == "ok"


def test_guard_outliers_that_disagree_never_make_a_jump():
    g = StampGuard(max_forward=1.0)
    g.check(100.0)
    for k in range(20):  # alternating far future / far past: never consistent
        assert g.check(1e8 if k % 2 else 5.0) == "outlier"
    assert g.check(math.nan) == "outlier" and g.jumps == 0 and g.last == 100.0
    # a good stamp between two outliers breaks the run
    g.check(200.0)
    g.check(100.1)
    assert g.check(200.1) == "outlier" and g.jumps == 0


def test_clock_maps_the_local_clock_monotonically_through_the_least_delayed_message():
    c = StampClock(window=2.0)
    assert math.isnan(c.now(0.0))
    c.observe(1000.0, 5.02)          # 20 ms delay
    assert c.now(5.10) == pytest.approx(1000.08)
    c.observe(1000.1, 5.28)          # 180 ms: late but in order
    assert c.now(5.30) == pytest.approx(1000.28)       # still the 20 ms offset
    assert c.age(1000.1, 5.30) == pytest.approx(0.18)  # the late one is older
    # a later, slower clock never makes now() run backwards
    c.observe(1000.2, 9.0)
    assert c.now(9.0) >= c.now(5.30)
    ages = []
    for k in range(50):
        c.observe(1000.3 + 0.1 * k, 9.0 + 0.1 * k + 0.05 * (k % 3))
        ages.append(c.age(1000.3 + 0.1 * k, 9.0 + 0.1 * k + 0.05 * (k % 3)))
    assert min(ages) >= 0.0 and max(ages) <= 0.1 + 1e-9


def test_a_repeated_stamp_is_no_sample_so_a_frozen_stream_grows_old():
    """A message sent again (same stamp, later) says nothing about the delay: with only
    repeats after 1000.0, its age grows with the local clock past the 2 s window, and a
    new stamp afterwards is mapped as before."""
    c = StampClock(window=2.0)
    c.observe(1000.0, 5.02)
    for k in range(1, 100):          # 10 s of repeats at 10 Hz
        c.observe(1000.0, 5.02 + 0.1 * k)
    assert c.age(1000.0, 5.02 + 9.9) == pytest.approx(9.9)
    c.observe(1010.0, 15.05)         # the stream moves on: the window's one sample again
    assert c.age(1010.0, 15.15) == pytest.approx(0.1)


def test_timeline_restarts_the_clock_on_a_jump_only():
    tl = StampTimeline(max_forward=10.0)
    for k in range(5):
        assert tl.accept(1000.0 + 0.1 * k, 1.0 + 0.1 * k) == "ok"
    assert tl.accept(1e8, 1.5) == "outlier"
    assert tl.now(1.5) == pytest.approx(1000.5)
    for k in range(JUMP_CONFIRM):
        v = tl.accept(3.0 + 0.1 * k, 2.0 + 0.1 * k)
    assert v == "jump" and tl.now(2.5) == pytest.approx(3.0 + 0.1 * (JUMP_CONFIRM - 1) + 0.3)
    assert tl.counts() == {"stamp_outliers": JUMP_CONFIRM, "stamp_jumps": 1,
                           "stamp_stale": 0}
