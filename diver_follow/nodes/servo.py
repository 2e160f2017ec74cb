"""Node ``servo``: the tracked diver's image position in, thrust commands out. Safe first.

Subscribes ``diver/track`` (diagnostic_msgs/DiagnosticArray from the tracker: state,
position, velocity, image size, range proxy). Publishes ``cmd_thrust``
(geometry_msgs/WrenchStamped, normalised [-1, 1]): ``force.x`` surge, ``force.z`` heave,
``torque.y`` pitch, ``torque.z`` yaw (signs and the vertical axis set by parameters).

- Each new estimate is answered at once (the command carries the estimate's stamp); a
  timer at ``rate``, restarted by every answered estimate, keeps commands coming and runs
  the watchdog when they stop (one period after the last answered estimate).
- Watchdog (``control.ServoController``, the rule lives in the core): when the track is
  not ``tracking`` (``coasting`` counts as lost), or its last measurement is older than
  ``stale_timeout``, commands ramp to zero within ``ramp_down_time`` and stay zero; the
  integrators reset. A stale track is never extrapolated.
- A lone outlier stamp is dropped and counted; only a sustained jump (a bag loop) resets
  (``stamps.StampGuard``). Repeated log lines are rate limited with a count of what was
  held back. Diagnostics carry ``commands_zeroed_while_tracking`` (must stay 0).
- The node's clock is a ROS clock (sim time under ``use_sim_time``); a second timer on
  the steady clock (``STEADY_PERIOD``) is the backstop for one that stands still (no or a
  paused ``/clock``: the first timer then never fires) or jumps back: zeros, see
  ``ServoLoop.on_steady_tick``. On a stop (SIGINT/SIGTERM, ``stop_work``) the last
  command sent is zeros.
- ``~/enable`` (std_srvs/SetBool) enables/disables; disabled at start unless
  ``enabled_at_start``; while disabled it publishes exact zeros.
- Gains are live: ``ros2 param set /servo yaw.kp 0.8`` (validated, no bump).

Timing is kept in the estimates' stamp timeline by ``stamps.StampClock`` (the clock model
the tracker uses too): the node's clock plus the offset of the least-delayed recent
estimate, never decreasing, so bag stamps and wall or sim clocks all agree and a late
estimate is older, not a clock running backwards.
"""

from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from std_srvs.srv import SetBool

from diver_follow import wire
from diver_follow.config_tables import SERVO_NODE_PARAMS, ServoNodeConfig
from diver_follow.control import SERVO_PARAMS, Command, Estimate, ServoConfig, ServoLoop
from diver_follow.loglimit import LogLimiter
from diver_follow.nodes.common import (COMMAND_QOS, STREAM_QOS, diagnostic,
                                       handle_guarded, header_at, log_emitter, now_sec,
                                       run_node, take_directly)
from diver_follow.params import ParamBinding, warn_unknown_parameters

#: period (s, steady clock) of the backstop for a node clock that stands still: the zeros
#: come within stale_timeout + ramp_down_time + this of the last new track
STEADY_PERIOD = 0.25


class ServoNode(Node):
    def __init__(self, **kwargs):
        super().__init__("servo", **kwargs)
        self.node_params = ParamBinding(self, SERVO_NODE_PARAMS, ServoNodeConfig)
        self.core_params = ParamBinding(self, SERVO_PARAMS, ServoConfig, self._on_core)
        warn_unknown_parameters(self, [SERVO_NODE_PARAMS, SERVO_PARAMS])
        self.loop = ServoLoop(self.core_params.config)
        self.ctl = self.loop.ctl
        self.log = LogLimiter(log_emitter(self))
        self.local_input = None
        self.sub = self.create_subscription(DiagnosticArray, "diver/track", self._on_track,
                                            STREAM_QOS)
        self.pub = self.create_publisher(WrenchStamped, "cmd_thrust", COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.srv = self.create_service(SetBool, "~/enable", self._on_enable)
        self.bad_tracks = 0
        self.callback_errors = 0
        self.published = 0
        self.last_command = None
        self._rate = self.core_params.config.rate
        self.timer = self.create_timer(1.0 / self._rate, self._on_timer)
        self.diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        self.steady_timer = self.create_timer(STEADY_PERIOD, self._on_steady_timer,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._stopped = False
        self.get_logger().info(
            f"servo ready: {self.sub.topic_name} -> {self.pub.topic_name}, "
            f"{'ENABLED' if self.ctl.enabled else 'disabled'} "
            f"(service {self.resolve_service_name('~/enable')})")

    @property
    def estimate(self):
        return self.loop.estimate

    def take_track_from(self, tracker) -> None:
        """Take the track straight from ``tracker``, a node of this process, instead of
        subscribing to it (the follower; see ``TrackerNode.take_spectra_from``). The stale
        track watchdog is the same timer either way."""
        self.local_input = take_directly(self, self._on_track, tracker)

    def _on_core(self, cfg, changed):
        self.loop.set_config(cfg)  # ValueError -> the change is rejected with the reason
        # (rate is read-only: the timer keeps its period)

    def _on_enable(self, request, response):
        if self._stopped:
            response.success = False
            response.message = "servo stopped: it sends nothing more"
            return response
        self.ctl.enable(bool(request.data))
        response.success = True
        response.message = "servo enabled" if request.data else "servo disabled: zeros"
        self.get_logger().info(response.message)
        self._publish(self.loop.command(now_sec(self)))
        return response

    def _on_track(self, msg):
        # a message that fails is not used: the timer and its watchdog go on from the last
        handle_guarded(self, self._handle_track, msg, "track")

    def _handle_track(self, msg):
        if self._stopped:  # after the stop's zeros nothing more is sent
            return
        try:
            t = wire.decode_track(msg)
        except wire.WireError as exc:
            self.bad_tracks += 1
            self.log.log("warning", "bad track", f"track message skipped: {exc}")
            return
        est = Estimate(stamp=t.stamp, state=t.state, x=t.x, y=t.y, image_w=t.image_w,
                       image_h=t.image_h, vx=t.vx, vy=t.vy, range_proxy=t.range_proxy,
                       coasting=t.coasting, time_since_update=t.time_since_update)
        jumps, outliers = self.loop.timeline.guard.jumps, self.loop.timeline.guard.outliers
        cmd = self.loop.on_estimate(est, now_sec(self), time.monotonic())
        if self.loop.timeline.guard.outliers > outliers:
            self.log.log("warning", "outlier", f"track stamped {t.stamp:.3f} s dropped: a "
                         "lone outlier stamp (counted in stamp_outliers)")
        if self.loop.timeline.guard.jumps > jumps:
            self.log.log("info", "jump", "track stamps jumped for several messages (bag "
                         "loop?): servo reset")
        if cmd is not None:
            # the timer restarts: it runs one period after the newest estimate, so while
            # estimates come more often than ``rate`` it never fires
            self.timer.reset()
            self._publish(cmd, frame_stamp=msg.header.stamp)

    def _on_timer(self):
        with self.log.warnings_to_log("servo"):
            cmd = self.loop.on_tick(now_sec(self))
        if cmd is not None:
            self._publish(cmd)

    def _on_steady_timer(self):
        with self.log.warnings_to_log("servo"):
            stalls, jumps = self.loop.clock_stalls, self.loop.clock_jumps_back
            cmd = self.loop.on_steady_tick(time.monotonic(), now_sec(self))
        if self.loop.clock_stalls > stalls:
            self.log.log("warning", "clock stall",
                         f"no new track and the node's clock has not moved for "
                         f"{self.ctl.config.stale_timeout + self.ctl.config.ramp_down_time:g}"
                         " s of steady time (use_sim_time with no or a paused /clock?): "
                         "commands zeroed until a newer track comes")
        if self.loop.clock_jumps_back > jumps:
            self.log.log("warning", "clock back",
                         "the node's clock went back: servo reset, commands zeroed")
        if cmd is not None:
            self._publish(cmd)

    def stop_work(self, timeout: float = 0.5) -> None:
        """The stop: timers cancelled, zeros sent and waited for (up to ``timeout`` s for
        the subscribers to acknowledge), so a thruster driver that holds its last setpoint
        is left at zero. Idempotent; ``run_nodes`` calls it before the node leaves the
        executor, ``destroy_node`` too."""
        if self._stopped:
            return
        self._stopped = True
        for t in (self.timer, self.steady_timer):
            t.cancel()
        try:
            self._publish(Command.zero("stopped"))
            self.pub.wait_for_all_acked(Duration(seconds=timeout))
        except Exception as exc:  # noqa: BLE001 - a stop must finish; say what failed
            self.get_logger().warning(f"could not send the stop's zero command: {exc}")

    def destroy_node(self):
        self.stop_work()
        return super().destroy_node()

    def _publish(self, cmd, frame_stamp=None):
        vals = (cmd.surge, cmd.heave, cmd.pitch, cmd.yaw)
        if not all(math.isfinite(v) and -1.0 <= v <= 1.0 for v in vals):
            # The controller guarantees this; a second fence costs nothing.
            self.log.log("error", "fence", f"controller produced {vals}; sending zeros")
            self.ctl.reset()
            vals = (0.0, 0.0, 0.0, 0.0)
        w = WrenchStamped()
        w.header.frame_id = self.node_params.config.frame_id
        if frame_stamp is not None:
            w.header.stamp = frame_stamp
        else:
            now = self.loop.timeline.now(now_sec(self))
            w.header = header_at(now if math.isfinite(now) else now_sec(self),
                                 self.node_params.config.frame_id)
        w.wrench.force.x, w.wrench.force.z = float(vals[0]), float(vals[1])
        w.wrench.torque.y, w.wrench.torque.z = float(vals[2]), float(vals[3])
        if self.last_command is None or cmd.mode != self.last_command.mode:
            self.log.log("info", "mode", f"servo mode: {cmd.mode}")
        self.last_command = cmd
        self.pub.publish(w)
        self.published += 1

    def _publish_diagnostics(self):
        self.log.flush()
        mode = self.last_command.mode if self.last_command else self.ctl.mode
        level = DiagnosticStatus.OK if mode in ("active", "disabled") else DiagnosticStatus.WARN
        vals = {"mode": mode, "enabled": self.ctl.enabled, "commands_published": self.published,
                "track_messages_rejected": self.bad_tracks,
                "track_messages_failed_unexpectedly": self.callback_errors,
                "log_lines_suppressed": sum(self.log.suppressed.values())}
        vals.update(self.loop.counts())
        vals.update(self.ctl.diagnostics())
        self.diag_pub.publish(diagnostic(self, "servo", level, mode, vals))


def main(args=None):
    return run_node(ServoNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
