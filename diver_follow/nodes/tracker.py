"""Node ``tracker``: directional spectra in, the diver's image position out (UKF).

Subscribes ``diver/spectra``. Each spectra message is one predict + update of the pure
``DiverTracker`` and is answered at once, with the spectra's header, on:

- ``diver/position``   geometry_msgs/PointStamped, image pixels (only while a track exists)
- ``diver/pose``       geometry_msgs/PoseWithCovarianceStamped: the same position with its
                       2x2 covariance in the x/y block (px^2), for tools that want it
- ``diver/track``      diagnostic_msgs/DiagnosticArray: state, kick frequency, velocity,
                       confidence, ... (layout in ``diver_follow.wire``); always published

A timer at ``publish_rate`` keeps the estimate and its state coming when spectra stop:
it runs predict-only steps, so silence turns the state to coasting, lost and then
searching within the configured timeouts (the state on ``diver/track`` is
``tracking.reported_state``). Every spectra message it answers restarts it, so while they
come more often than ``publish_rate`` it never fires. The timer works in
the spectra's stamp timeline through ``stamps.StampClock`` (the clock model the servo
uses too: the node's clock plus the offset of the least-delayed recent spectra, never
decreasing), so it agrees with bag stamps whether or not ``use_sim_time`` is set. Stamp
outliers are dropped by the core (``stamps.StampGuard``); repeated log lines are rate
limited with a count of what was held back, numerical warnings go to the log.
"""

from __future__ import annotations

import math
import re

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from diver_follow import wire
from diver_follow.config_tables import TRACKER_NODE_PARAMS, TrackerNodeConfig
from diver_follow.loglimit import LogLimiter
from diver_follow.nodes.common import (STREAM_QOS, diagnostic, handle_guarded, header_at,
                                       log_emitter, now_sec, replace_timer, run_node,
                                       take_directly)
from diver_follow.params import ParamBinding, warn_unknown_parameters
from diver_follow.pipeline import RangeProxy, candidates_from_spectra
from diver_follow.stamps import StampClock
from diver_follow.tracking import (TRACKER_PARAMS, DiverTracker, TrackerConfig,
                                   reported_state)


def prediction_due(elapsed: float, period: float, interval: float | None,
                   predict_timeout: float) -> bool:
    """Whether the predict-only timer publishes: ``elapsed`` s since the last spectra
    arrived, against twice their smoothed ``interval`` (at least 1.5 timer periods), but
    never waiting past ``predict_timeout`` (or 1.5 periods), so "coasting" is reported in
    time whatever the stream did before. (Once one long pause in the stream, taken into
    the interval, kept the timer silent for seconds and the track went from "tracking"
    to "lost" with no "coasting".) A negative or NaN ``elapsed`` is not due: the caller
    handles a clock gone back."""
    if not elapsed >= 0.0:
        return False
    wait = max(1.5 * period, 2.0 * (interval or 0.0))
    return elapsed >= min(wait, max(1.5 * period, predict_timeout))


class TrackerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("tracker", **kwargs)
        self.node_params = ParamBinding(self, TRACKER_NODE_PARAMS, TrackerNodeConfig,
                                        self._on_node_params)
        self.core_params = ParamBinding(self, TRACKER_PARAMS, TrackerConfig,
                                        lambda cfg, _: self.tracker.set_config(cfg))
        warn_unknown_parameters(self, [TRACKER_NODE_PARAMS, TRACKER_PARAMS])
        self.tracker = DiverTracker(self.core_params.config)
        self.log = LogLimiter(log_emitter(self))
        self.clock = StampClock()
        self.sub = self.create_subscription(PointCloud2, "diver/spectra", self._on_spectra,
                                            STREAM_QOS)
        self.pos_pub = self.create_publisher(PointStamped, "diver/position", STREAM_QOS)
        self.pose_pub = self.create_publisher(PoseWithCovarianceStamped, "diver/pose",
                                              STREAM_QOS)
        self.track_pub = self.create_publisher(DiagnosticArray, "diver/track", STREAM_QOS)
        self.local_sinks: list = []   # (msg, on_executor) callables fed every track message
        self.local_input = None
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._frame_id = self.node_params.config.frame_id
        self._image_size = (math.nan, math.nan)
        self._range = RangeProxy()
        self._last_arrival: float | None = None
        self._interval: float | None = None  # smoothed spectra arrival interval (s)
        self.spectra_in = 0
        self.bad_spectra = 0
        self.callback_errors = 0
        self.timer = self.create_timer(1.0 / self.node_params.config.publish_rate,
                                       self._on_timer)
        self.diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        self.last = None
        self.last_state = None
        self.get_logger().info(f"tracker ready: {self.sub.topic_name} -> "
                               f"{self.pos_pub.topic_name}, {self.track_pub.topic_name}")

    def take_spectra_from(self, detector) -> None:
        """Take the spectra straight from ``detector``, a node of this process, instead of
        subscribing to them (the follower): no DDS hop and no executor wake-up between the
        two. The spectra topic is still published for others; spectra other processes
        publish there are then not used."""
        self.local_input = take_directly(self, self._on_spectra, detector)

    def _on_node_params(self, cfg, changed):
        if "publish_rate" in changed:
            self.timer = replace_timer(self, self.timer, cfg.publish_rate, self._on_timer)

    def _on_spectra(self, msg):
        handle_guarded(self, self._handle_spectra, msg, "spectra")

    def _handle_spectra(self, msg):
        try:
            spectra = wire.decode_spectra(msg)
        except wire.WireError as exc:
            self.bad_spectra += 1
            self.log.log("warning", "bad spectra", f"spectra message skipped: {exc}")
            return
        self.spectra_in += 1
        self._frame_id = msg.header.frame_id or self._frame_id
        self._image_size = spectra.image_size
        cands = candidates_from_spectra(spectra)
        jumps = self.tracker.stats["stamp_jumps"]
        dropped = self._dropped()
        est = self.tracker.step(spectra.stamp, cands, spectra.image_size)
        if self._dropped() > dropped:
            self._flush_warnings()
            return  # dropped by the stamp rule, or sent again: nothing new to publish
        self._range.update(spectra, est)
        arrival = now_sec(self)
        if self.tracker.stats["stamp_jumps"] > jumps:
            self.clock.reset()
            self._interval = None
        if self._last_arrival is not None and arrival > self._last_arrival:
            gap = min(arrival - self._last_arrival, self._wait_cap())  # one pause is no rate
            self._interval = gap if self._interval is None else 0.9 * self._interval + 0.1 * gap
        self.clock.observe(spectra.stamp, arrival)
        self._last_arrival = arrival
        # the predict-only timer restarts: while spectra come faster than publish_rate it
        # never fires (a firing costs rclpy's executor a pass and a callback, about 1 ms of
        # CPU here; the reset itself costs one empty pass, rcl's reset waking the wait set)
        self.timer.reset()
        self._publish(est, msg.header)

    def _dropped(self) -> int:
        st = self.tracker.stats
        return st["stamp_outliers"] + st["stale_frames"] + st["duplicate_stamps"]

    def _wait_cap(self) -> float:
        return max(1.5 / self.node_params.config.publish_rate, self.tracker.cfg.predict_timeout)

    def _on_timer(self):
        if self._last_arrival is None:
            return
        clock = now_sec(self)
        if clock < self._last_arrival:
            # The clock went back (an NTP step, a bag looped with --clock): the mapping of
            # this clock into the stamps is void, and predicting from it would send the
            # old estimate again and again. Publish nothing until the next spectra.
            self.log.log("info", "clock back", "the node's clock went back: predictions "
                         "wait for the next spectra")
            self._last_arrival = None
            self._interval = None
            self.clock.reset()
            return
        if not prediction_due(clock - self._last_arrival,
                              1.0 / self.node_params.config.publish_rate, self._interval,
                              self.tracker.cfg.predict_timeout):
            return  # spectra are flowing (each was answered already) or only just late
        t = self.clock.now(clock)
        with self.log.warnings_to_log("tracker"):
            est = self.tracker.predict_to(t)
        self._publish(est, header_at(t, self._frame_id))

    def _flush_warnings(self):
        for w in self.tracker.drain_warnings():
            self.log.log("warning", re.sub(r"[-+0-9.e]+", "#", w)[:48], f"track: {w}")

    def _publish(self, est, header):
        self._flush_warnings()
        state = reported_state(est, self.tracker.cfg.predict_timeout)
        if self.last_state is not None and state != self.last_state:
            self.log.log("info", "state", f"track state {self.last_state} -> {state}")
        self.last = est
        self.last_state = state
        values = {
            "x": est.x, "y": est.y, "cov_xx": est.cov[0][0], "cov_xy": est.cov[0][1],
            "cov_yy": est.cov[1][1], "vx": est.velocity[0], "vy": est.velocity[1],
            "confidence": est.confidence, "kick_hz": est.kick_hz,
            "direction": est.direction, "coasting": est.coasting,
            "time_since_update": est.time_since_update,
            "image_w": self._image_size[0], "image_h": self._image_size[1],
            # measured at this stamp or NaN (a timer's prediction measures nothing)
            "range_proxy": math.nan if est.coasting else self._range.value,
        }
        track = wire.encode_track(values, state, header)
        self.track_pub.publish(track)
        for sink in self.local_sinks:       # the follower's servo, without DDS
            sink(track, True)              # (the tracker runs on the executor's thread)
        if est.state != "searching" and math.isfinite(est.x) and math.isfinite(est.y):
            p = PointStamped()
            p.header = header
            p.point.x, p.point.y = float(est.x), float(est.y)
            self.pos_pub.publish(p)
            pose = PoseWithCovarianceStamped()
            pose.header = header
            pose.pose.pose.position.x, pose.pose.pose.position.y = float(est.x), float(est.y)
            pose.pose.pose.orientation.w = 1.0
            cov = np.zeros((6, 6))
            cov[:2, :2] = np.asarray(est.cov, float).reshape(2, 2)
            cov[2, 2] = cov[3, 3] = cov[4, 4] = cov[5, 5] = 1e9  # unobserved
            pose.pose.covariance = cov.reshape(-1).tolist()
            self.pose_pub.publish(pose)

    def _publish_diagnostics(self):
        self.log.flush()
        est = self.last
        state = self.last_state or "searching"
        level = DiagnosticStatus.OK if state in ("tracking", "searching") \
            else DiagnosticStatus.WARN
        vals = {"state": state, "spectra_received": self.spectra_in,
                "spectra_rejected": self.bad_spectra,
                "spectra_failed_unexpectedly": self.callback_errors,
                "log_lines_suppressed": sum(self.log.suppressed.values())}
        vals.update({k: v for k, v in self.tracker.stats.items()})
        if est is not None:
            vals.update({"x": f"{est.x:.1f}", "y": f"{est.y:.1f}",
                         "kick_hz": f"{est.kick_hz:.2f}",
                         "time_since_update": f"{est.time_since_update:.2f}"})
        self.diag_pub.publish(diagnostic(self, "tracker", level, state, vals))


def main(args=None):
    return run_node(TrackerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
