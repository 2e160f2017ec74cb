"""The servo as the node runs it: ``ServoController`` on the shared stamp clock. No rclpy.

``ServoLoop`` takes estimates (with their local arrival time) and timer ticks and returns
commands; the age of an estimate comes from ``stamps.StampTimeline``, the clock model the
tracker uses too.
"""

from __future__ import annotations

from typing import Any

from .pid import _finite
from .servo_config import ServoConfig
from .servo_controller import Command, ServoController
from .stamps import StampTimeline

__all__ = ["MAX_STAMP_STEP", "ServoLoop"]

# A track stamp more than this (s) after the last one is an outlier unless it starts a
# sustained new timeline (stamps.StampGuard).
MAX_STAMP_STEP = 10.0


class ServoLoop:
    """The servo as a node runs it: estimates and timer ticks in, commands out. ROS-free.

    Holds a :class:`ServoController`, the newest estimate and the input stream's
    :class:`diver_follow.stamps.StampTimeline`, the one clock model for the age of an
    estimate: ``now`` for the controller is the local clock mapped into the stamp
    timeline (never decreasing), so a late but in-order estimate is older, never a
    clock running backwards.

    * ``on_estimate(est, clock)``: ``clock`` is the local time (s, any time base) at
      arrival. A lone outlier stamp (more than ``MAX_STAMP_STEP`` s ahead, or older than
      the last by more than ``stale_timeout``) is dropped and counted and returns None; a
      stamp slightly older than the last is ignored (None). ``stamps.JUMP_CONFIRM``
      consecutive consistent outliers are a new timeline (a bag loop): the controller is
      reset and the estimate used. Otherwise returns the command.
    * ``on_tick(clock)``: the timer; None right after an estimate was answered (within
      half a servo period), else the command at ``now``. Before any estimate: zeros.
    * A local ``clock`` that goes back (an NTP step, a bag looped with ``--clock``) voids
      the mapping from it into the stamp timeline: the timeline, the controller and the
      estimate are dropped (counted in ``clock_jumps_back``) and that call answers zeros
      (``on_tick``) or starts afresh from its estimate (``on_estimate``). Before this, a
      tick on a clock behind the last arrival returned None until the clock caught up,
      holding the last command.
    * ``on_steady_tick(steady, clock)``: the backstop for a local clock that stands still
      (``use_sim_time`` with no ``/clock``, a paused or ended ``/clock``): a node's timers
      then never fire and ``now`` never moves, so nothing would age. ``steady`` is a
      monotonic clock that always runs (give ``on_estimate`` its reading too, so the time
      counts from the estimate's arrival, not from the next steady tick). When no
      estimate with a newer stamp has come for ``stale_timeout + ramp_down_time`` of
      steady time and ``clock`` has not moved past
      where it was when the last one came, the controller and the estimate are dropped
      and the answer is zeros (mode "stale", counted in ``clock_stalls``) on every steady
      tick until a newer estimate comes or the clock moves, else None (the clock's own
      timer keeps the watchdog). Until a newer estimate comes, one sent again is answered
      with zeros and not used: the clock that stood still cannot tell its age.

    ``counts()``: ``commands_zeroed_while_tracking`` (commands from an enabled servo
    holding a fresh "tracking" estimate whose mode is not "active": must stay 0),
    ``stamp_outliers``, ``stamp_jumps``, ``stamp_stale``, ``clock_jumps_back``,
    ``clock_stalls``.
    """

    def __init__(self, cfg: ServoConfig | None = None) -> None:
        self.ctl = ServoController(cfg)
        self.timeline = StampTimeline(MAX_STAMP_STEP, self.ctl.config.stale_timeout)
        self.estimate: Any = None
        self.zeroed_while_tracking = 0
        self.clock_jumps_back = 0
        self.clock_stalls = 0
        self._last_arrival: float | None = None
        self._last_clock: float | None = None
        self._fresh = 0                        # how many answered estimates had a newer one
        self._mark: tuple[int, float, float] | None = None  # (fresh, steady, clock)
        self._stalled = False   # the steady backstop dropped the estimate (until a newer one)

    def set_config(self, cfg: ServoConfig) -> None:
        self.ctl.set_config(cfg)
        self.timeline.guard.back_tolerance = cfg.stale_timeout

    def on_estimate(self, est: Any, clock: float,
                    steady: float | None = None) -> Command | None:
        self._check_clock(clock)
        newest = self.timeline.clock.newest
        verdict = self.timeline.accept(est.stamp, clock)
        if verdict in ("stale", "outlier"):
            return None
        if verdict == "jump":
            self.ctl.reset()
        if self.timeline.clock.newest != newest:   # a stamp newer than any before it
            self._fresh += 1
            self._stalled = False
            if steady is not None and _finite(steady, clock):
                self._mark = (self._fresh, steady, clock)   # the backstop counts from here
        elif self._stalled:      # a track the stall dropped, sent again: it stays dropped
            return Command.zero("stale" if self.ctl.enabled else "disabled")
        self.estimate = est
        self._last_arrival = clock
        return self.command(clock)

    def on_tick(self, clock: float) -> Command | None:
        if self._check_clock(clock):
            return self.command(clock)
        if (self._last_arrival is not None
                and clock - self._last_arrival < 0.5 / self.ctl.config.rate):
            return None
        return self.command(clock)

    def on_steady_tick(self, steady: float, clock: float) -> Command | None:
        if self._check_clock(clock):
            return self.command(clock)
        mark = self._mark
        if (mark is None or mark[0] != self._fresh or not _finite(clock)
                or clock > mark[2]):
            self._mark = (self._fresh, steady, clock)
            return None
        cfg = self.ctl.config
        if steady - mark[1] <= cfg.stale_timeout + cfg.ramp_down_time:
            return None
        if not self._stalled:
            self.clock_stalls += 1
            self._stalled = True
            self.estimate = None
            self.ctl.reset()
        return Command.zero("stale" if self.ctl.enabled else "disabled")

    def _check_clock(self, clock: float) -> bool:
        """True when ``clock`` went back since the last call: everything was dropped."""
        last = self._last_clock
        if not _finite(clock):
            return False
        self._last_clock = clock
        if last is None or clock >= last:
            return False
        self.clock_jumps_back += 1
        self.timeline.reset()
        self.ctl.reset()
        self.estimate = None
        self._last_arrival = None
        self._mark = None
        return True

    def command(self, clock: float) -> Command:
        """The command at local time ``clock`` (what ``on_tick`` returns when due)."""
        now = self.timeline.now(clock)
        if not _finite(now):  # no estimate yet
            return Command.zero("stale" if self.ctl.enabled else "disabled")
        cmd = self.ctl.update(now, self.estimate)
        est = self.estimate
        if (self.ctl.enabled and est is not None and est.state == "tracking"
                and cmd.mode != "active"
                and now - est.measured_at() <= self.ctl.config.stale_timeout
                and now - est.stamp >= -self.ctl.config.stale_timeout):
            self.zeroed_while_tracking += 1
        return cmd

    def counts(self) -> dict[str, int]:
        return {"commands_zeroed_while_tracking": self.zeroed_while_tracking,
                "clock_jumps_back": self.clock_jumps_back, "clock_stalls": self.clock_stalls,
                **self.timeline.counts()}
