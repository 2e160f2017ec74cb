"""Node ``servo``: the tracked diver's image position in, thrust commands out. Safe first.

Subscribes ``diver/track`` (diagnostic_msgs/DiagnosticArray from the tracker: state,
position, velocity, image size, range proxy). Publishes ``cmd_thrust``
(geometry_msgs/WrenchStamped, normalised [-1, 1]): ``force.x`` surge, ``force.z`` heave,
``torque.y`` pitch, ``torque.z`` yaw (signs and the vertical axis set by parameters).

- Each new estimate is answered at once (the command carries the estimate's stamp); a
  timer at ``rate`` keeps commands coming and runs the watchdog.
- Watchdog: when the track is not ``tracking``, is coasting on prediction alone, or no
  estimate arrived within ``stale_timeout``, commands ramp to zero within
  ``ramp_down_time`` and stay zero; the integrators reset. A stale track is never
  extrapolated.
- ``~/enable`` (std_srvs/SetBool) enables/disables; disabled at start unless
  ``enabled_at_start``; while disabled it publishes exact zeros.
- Gains are live: ``ros2 param set /servo yaw_kp 0.8`` (validated, no bump).

Timing is kept in the estimates' stamp timeline: ``now`` is the newest stamp plus the
clock time elapsed since it arrived, so bag stamps and wall or sim clocks all agree.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from std_srvs.srv import SetBool

from diver_follow import wire
from diver_follow.control import SERVO_PARAMS, Estimate, ServoConfig, ServoController
from diver_follow.nodes.common import (COMMAND_QOS, STREAM_QOS, diagnostic, header_at,
                                       now_sec, run_node)
from diver_follow.config_tables import SERVO_NODE_PARAMS, ServoNodeConfig
from diver_follow.params import ParamBinding


class ServoNode(Node):
    def __init__(self, **kwargs):
        super().__init__("servo", **kwargs)
        self.node_params = ParamBinding(self, SERVO_NODE_PARAMS, ServoNodeConfig)
        self.core_params = ParamBinding(self, SERVO_PARAMS, ServoConfig, self._on_core)
        self.ctl = ServoController(self.core_params.config)
        self.sub = self.create_subscription(DiagnosticArray, "diver/track", self._on_track,
                                            STREAM_QOS)
        self.pub = self.create_publisher(WrenchStamped, "cmd_thrust", COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.srv = self.create_service(SetBool, "~/enable", self._on_enable)
        self.estimate: Estimate | None = None
        self._last_stamp: float | None = None
        self._last_arrival = 0.0
        self.bad_tracks = 0
        self.published = 0
        self.last_command = None
        self._rate = self.core_params.config.rate
        self.timer = self.create_timer(1.0 / self._rate, self._on_timer)
        self.diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f"servo ready: {self.sub.topic_name} -> {self.pub.topic_name}, "
            f"{'ENABLED' if self.ctl.enabled else 'disabled'} "
            f"(service {self.resolve_service_name('~/enable')})")

    def _on_core(self, cfg, changed):
        self.ctl.set_config(cfg)  # ValueError -> the change is rejected with the reason
        # (rate is read-only: the timer keeps its period)

    def _on_enable(self, request, response):
        self.ctl.enable(bool(request.data))
        response.success = True
        response.message = "servo enabled" if request.data else "servo disabled: zeros"
        self.get_logger().info(response.message)
        self._step()
        return response

    def _on_track(self, msg):
        try:
            t = wire.decode_track(msg)
        except wire.WireError as exc:
            self.bad_tracks += 1
            self.get_logger().warning(f"track message skipped: {exc}",
                                      throttle_duration_sec=2.0)
            return
        if self._last_stamp is not None and t.stamp < self._last_stamp - 1.0:
            self.get_logger().info("track stamps went backwards (bag loop?): servo reset")
            self.ctl.reset()
        state = t.state
        stale = self.core_params.config.stale_timeout
        if state == "tracking" and (t.coasting or not (t.time_since_update <= stale)):
            state = "lost"  # prediction only: never servo on an extrapolated track
        self.estimate = Estimate(stamp=t.stamp, state=state, x=t.x, y=t.y,
                                 image_w=t.image_w, image_h=t.image_h, vx=t.vx, vy=t.vy,
                                 range_proxy=t.range_proxy)
        self._last_stamp = t.stamp
        self._last_arrival = now_sec(self)
        self._step(stamp=t.stamp, frame_stamp=msg.header.stamp)

    def _now(self) -> float:
        if self._last_stamp is None:
            return now_sec(self)
        return self._last_stamp + max(now_sec(self) - self._last_arrival, 0.0)

    def _on_timer(self):
        if self._last_stamp is not None and now_sec(self) - self._last_arrival < 0.5 / self._rate:
            return  # just answered an estimate
        self._step()

    def _step(self, stamp: float | None = None, frame_stamp=None):
        now = self._now() if stamp is None else stamp
        cmd = self.ctl.update(now, self.estimate)
        vals = (cmd.surge, cmd.heave, cmd.pitch, cmd.yaw)
        if not all(math.isfinite(v) and -1.0 <= v <= 1.0 for v in vals):
            # The controller guarantees this; a second fence costs nothing.
            self.get_logger().error(f"controller produced {vals}; sending zeros")
            self.ctl.reset()
            vals = (0.0, 0.0, 0.0, 0.0)
        w = WrenchStamped()
        if frame_stamp is not None:
            w.header.stamp = frame_stamp
            w.header.frame_id = self.node_params.config.frame_id
        else:
            w.header = header_at(now, self.node_params.config.frame_id)
        w.wrench.force.x, w.wrench.force.z = float(vals[0]), float(vals[1])
        w.wrench.torque.y, w.wrench.torque.z = float(vals[2]), float(vals[3])
        if self.last_command is None or cmd.mode != self.last_command.mode:
            self.get_logger().info(f"servo mode: {cmd.mode}")
        self.last_command = cmd
        self.pub.publish(w)
        self.published += 1

    def _publish_diagnostics(self):
        mode = self.last_command.mode if self.last_command else self.ctl.mode
        level = DiagnosticStatus.OK if mode in ("active", "disabled") else DiagnosticStatus.WARN
        vals = {"mode": mode, "enabled": self.ctl.enabled, "commands_published": self.published,
                "track_messages_rejected": self.bad_tracks}
        vals.update(self.ctl.diagnostics())
        self.diag_pub.publish(diagnostic(self, "servo", level, mode, vals))


def main(args=None):
    return run_node(ServoNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
