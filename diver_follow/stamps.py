"""Header-stamp time, shared by every stage that steps on stamps. ROS-free.

``StampGuard``
    Decides, for each new stamp (s), whether it continues the stream ("ok": 0 to
    ``max_forward`` s after the last accepted one), is a slightly older one to ignore
    ("stale"), a lone outlier to drop and count
    ("outlier": far in the future or in the past), or the confirmed start of a new
    timeline ("jump": ``confirm`` consecutive outliers consistent with each other, i.e.
    each 0..``max_forward`` s after the one before: a bag loop or a clock change). Only
    a "jump" should reset a consumer's state.

``StampClock``
    The one clock model for "how old is an estimate": maps the local clock (the node's
    ``now``, any time base, s) into the stamp timeline. Each accepted message with a stamp
    newer than any before gives a sample ``stamp - arrival`` (a repeated stamp gives none,
    so an upstream re-sending one message grows old); the offset is the largest sample of
    the last ``window`` seconds (the least-delayed message), so ``now(clock) = clock +
    offset`` is never earlier than a stamp that has arrived and a late-but-in-order
    message is simply older (its age includes its extra delay). ``now()`` never decreases
    between resets, so a consumer stepping on it never sees time run backwards from
    arrival jitter.

``StampTimeline``
    A guard and a clock together, what a node holds for its input stream.

Conversions between a header stamp (any object with integer ``sec`` and ``nanosec``,
e.g. ``builtin_interfaces/Time``) and seconds or nanoseconds: ``stamp_to_sec``,
``sec_to_stamp`` (its inverse: ``stamp_to_sec`` of the parts of ``t`` gives ``t`` back),
``stamp_to_ns``, ``ns_to_stamp``.
"""

from __future__ import annotations

import math
from collections import deque

__all__ = ["JUMP_CONFIRM", "NS_PER_S", "StampClock", "StampGuard", "StampTimeline", "VERDICTS",
           "ns_to_stamp", "sec_to_stamp", "stamp_to_ns", "stamp_to_sec"]

VERDICTS = ("ok", "stale", "outlier", "jump")
JUMP_CONFIRM = 3   # consecutive mutually consistent outliers that make a new timeline
NS_PER_S = 1_000_000_000


def stamp_to_sec(stamp) -> float:
    """Seconds of a header stamp: ``sec + nanosec * 1e-9``."""
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def sec_to_stamp(t: float) -> tuple[int, int]:
    """(sec, nanosec) of ``t`` seconds, nanosec rounded; (0, 0) for ``t`` < 0 (a header
    stamp cannot be negative). ValueError for a non-finite ``t``."""
    if not math.isfinite(t):
        raise ValueError(f"stamp {t!r} s is not finite")
    if t <= 0.0:
        return 0, 0
    sec = int(t // 1)
    nsec = int(round((t - sec) * 1e9))
    if nsec >= NS_PER_S:
        sec, nsec = sec + 1, nsec - NS_PER_S
    return sec, nsec


def stamp_to_ns(stamp) -> int:
    """Integer nanoseconds of a header stamp."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> tuple[int, int]:
    """(sec, nanosec) of ``ns`` integer nanoseconds (>= 0)."""
    return ns // NS_PER_S, ns % NS_PER_S


class StampGuard:
    """Classify each stamp against the accepted stream; see the module docstring.

    ``max_forward`` (s, > 0): the largest step forward that continues the stream.
    ``back_tolerance`` (s, >= 0): a stamp at most this much older than the last accepted
    one is "stale", not an outlier (an equal stamp is "ok"). ``confirm`` (>= 1): consecutive
    consistent outliers that form a jump. Counters: ``outliers``, ``jumps``, ``stale``.
    """

    def __init__(self, max_forward: float, back_tolerance: float = 0.0,
                 confirm: int = JUMP_CONFIRM) -> None:
        if not (math.isfinite(max_forward) and max_forward > 0.0):
            raise ValueError(f"max_forward must be > 0, got {max_forward!r}")
        if not (math.isfinite(back_tolerance) and back_tolerance >= 0.0):
            raise ValueError(f"back_tolerance must be >= 0, got {back_tolerance!r}")
        if int(confirm) < 1:
            raise ValueError(f"confirm must be >= 1, got {confirm!r}")
        self.max_forward = float(max_forward)
        self.back_tolerance = float(back_tolerance)
        self.confirm = int(confirm)
        self.outliers = 0
        self.jumps = 0
        self.stale = 0
        self.last: float | None = None
        self._pending: list[float] = []

    def reset(self) -> None:
        """Forget the stream (the next stamp is accepted as its start)."""
        self.last = None
        self._pending = []

    def check(self, stamp: float) -> str:
        """"ok" | "stale" | "outlier" | "jump" for ``stamp``; "ok" and "jump" accept it.
        A non-finite stamp is an outlier that never confirms a jump."""
        stamp = float(stamp)
        if not math.isfinite(stamp):
            self.outliers += 1
            return "outlier"
        if self.last is None:
            self.last = stamp
            return "ok"
        d = stamp - self.last
        if 0.0 <= d <= self.max_forward:
            self.last = stamp
            self._pending = []
            return "ok"
        if -self.back_tolerance <= d < 0.0:
            self.stale += 1
            return "stale"
        p = self._pending
        if p and 0.0 < stamp - p[-1] <= self.max_forward:
            p.append(stamp)
        else:
            self._pending = p = [stamp]
        if len(p) >= self.confirm:
            self.last = stamp
            self._pending = []
            self.jumps += 1
            return "jump"
        self.outliers += 1
        return "outlier"


class StampClock:
    """Local clock -> stamp timeline, monotone between resets; see the module docstring.

    ``window`` (s of local clock): how long a low-delay sample sets the offset; a longer
    window rides out more jitter, a shorter one follows a drifting clock sooner.
    """

    def __init__(self, window: float = 2.0) -> None:
        if not (math.isfinite(window) and window > 0.0):
            raise ValueError(f"window must be > 0, got {window!r}")
        self.window = float(window)
        self.reset()

    def reset(self) -> None:
        self._samples: deque[tuple[float, float]] = deque()  # (arrival, stamp - arrival)
        self._last_now: float | None = None
        self._newest: float | None = None    # the newest stamp observed

    @property
    def started(self) -> bool:
        return bool(self._samples)

    @property
    def newest(self) -> float | None:
        """The newest stamp observed since the last reset (None before the first)."""
        return self._newest

    def observe(self, stamp: float, arrival: float) -> None:
        """A message stamped ``stamp`` arrived at local time ``arrival`` (both s). A stamp
        no newer than one already observed is not a sample: a message sent again (or one
        that repeats its stamp) says nothing about the delay, and a stream of repeats
        would otherwise replace the real samples as the window moves on and hold ``now``
        within a window of the frozen stamp, so that it never looked old."""
        if not (math.isfinite(stamp) and math.isfinite(arrival)):
            return
        if self._newest is not None and stamp <= self._newest:
            return
        self._newest = stamp
        s = self._samples
        sample = stamp - arrival
        while s and s[-1][1] <= sample:  # a monotone deque: the max is at the left
            s.pop()
        s.append((arrival, sample))
        while len(s) > 1 and s[0][0] < arrival - self.window:
            s.popleft()

    def offset(self) -> float:
        """stamp - clock of the least-delayed recent message (NaN before the first)."""
        return self._samples[0][1] if self._samples else math.nan

    def now(self, clock: float) -> float:
        """The stamp-timeline time at local time ``clock``; never less than an earlier
        answer (NaN before the first message or for a non-finite ``clock``)."""
        if not self._samples or not math.isfinite(clock):
            return math.nan
        t = clock + self._samples[0][1]
        if self._last_now is not None and t < self._last_now:
            t = self._last_now
        self._last_now = t
        return t

    def age(self, stamp: float, clock: float) -> float:
        """How old (s) something stamped ``stamp`` is at local time ``clock``."""
        return self.now(clock) - stamp


class StampTimeline:
    """A ``StampGuard`` and a ``StampClock`` for one input stream.

    ``accept(stamp, arrival)`` returns the guard's verdict; "ok" and "jump" feed the clock
    ("jump" restarts it, the caller resets its own state), "stale"/"outlier" leave both
    untouched and the caller drops the message. ``now(clock)`` is the clock's answer.
    """

    def __init__(self, max_forward: float, back_tolerance: float = 0.0,
                 confirm: int = JUMP_CONFIRM, window: float = 2.0) -> None:
        self.guard = StampGuard(max_forward, back_tolerance, confirm)
        self.clock = StampClock(window)

    def accept(self, stamp: float, arrival: float) -> str:
        verdict = self.guard.check(stamp)
        if verdict == "jump":
            self.clock.reset()
        if verdict in ("ok", "jump"):
            self.clock.observe(stamp, arrival)
        return verdict

    def now(self, clock: float) -> float:
        return self.clock.now(clock)

    def reset(self) -> None:
        self.guard.reset()
        self.clock.reset()

    def counts(self) -> dict[str, int]:
        g = self.guard
        return {"stamp_outliers": g.outliers, "stamp_jumps": g.jumps, "stamp_stale": g.stale}
