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

    ``counts()``: ``commands_zeroed_while_tracking`` (commands from an enabled servo
    holding a fresh "tracking" estimate whose mode is not "active": must stay 0),
    ``stamp_outliers``, ``stamp_jumps``, ``stamp_stale``.
    """

    def __init__(self, cfg: ServoConfig | None = None) -> None:
        self.ctl = ServoController(cfg)
        self.timeline = StampTimeline(MAX_STAMP_STEP, self.ctl.config.stale_timeout)
        self.estimate: Any = None
        self.zeroed_while_tracking = 0
        self._last_arrival: float | None = None

    def set_config(self, cfg: ServoConfig) -> None:
        self.ctl.set_config(cfg)
        self.timeline.guard.back_tolerance = cfg.stale_timeout

    def on_estimate(self, est: Any, clock: float) -> Command | None:
        verdict = self.timeline.accept(est.stamp, clock)
        if verdict in ("stale", "outlier"):
            return None
        if verdict == "jump":
            self.ctl.reset()
        self.estimate = est
        self._last_arrival = clock
        return self.command(clock)

    def on_tick(self, clock: float) -> Command | None:
        if (self._last_arrival is not None
                and clock - self._last_arrival < 0.5 / self.ctl.config.rate):
            return None
        return self.command(clock)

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
                **self.timeline.counts()}
