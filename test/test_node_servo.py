"""Servo node on real rclpy: estimates in, commands out; watchdog, enable, live gains."""

import math
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_srvs.srv import SetBool  # noqa: E402

from diver_follow import wire  # noqa: E402
from diver_follow.nodes.common import STREAM_QOS, header_at  # noqa: E402
from diver_follow.nodes.servo import ServoNode  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def track_msg(stamp, state="tracking", x=600.0, y=288.0):
    vals = dict(x=x, y=y, cov_xx=4.0, cov_xy=0.0, cov_yy=4.0, vx=0.0, vy=0.0,
                confidence=0.9, kick_hz=1.5, direction=3, coasting=False,
                time_since_update=0.0, image_w=768.0, image_h=576.0, range_proxy=math.nan)
    return wire.encode_track(vals, state, header_at(stamp, "camera"))


class Harness:
    def __init__(self, ctx, executor, enabled=True, extra=None):
        ovr = [Parameter("enabled_at_start", value=enabled),
               Parameter("stale_timeout", value=0.3), Parameter("ramp_down_time", value=0.2),
               Parameter("rate", value=50.0)]
        ovr += [Parameter(k, value=v) for k, v in (extra or {}).items()]
        self.servo = ServoNode(context=ctx, parameter_overrides=ovr)
        self.io = Node("servo_test_io", context=ctx)
        self.pub = self.io.create_publisher(DiagnosticArray, "diver/track", STREAM_QOS)
        self.cmds = []
        self.io.create_subscription(WrenchStamped, "cmd_thrust", self.cmds.append, 10)
        self.cli = self.io.create_client(SetBool, "/servo/enable")
        executor.add_node(self.servo)
        executor.add_node(self.io)
        self.ex = executor

    def yaw(self, c):
        return c.wrench.torque.z

    def feed(self, spin, n=10, start=0, state=lambda k: "tracking"):
        """Wait for the servo, then publish estimates 50 ms apart from `start`; returns t0."""
        assert spin(self.ex, lambda: self.pub.get_subscription_count() > 0, 5)
        if not hasattr(self, "t0"):
            self.t0 = self.servo.get_clock().now().nanoseconds * 1e-9
        for k in range(start, start + n):
            self.pub.publish(track_msg(self.t0 + 0.05 * k, state=state(k)))
            spin(self.ex, lambda: False, 0.05)
        return self.t0


def test_estimates_in_commands_out_with_stamps(ros_context, executor, spin):
    h = Harness(ros_context, executor)
    t0 = h.feed(spin)
    stamped = [c for c in h.cmds if c.header.frame_id == "base_link"
               and abs(wire.stamp_to_sec(c.header.stamp) - (t0 + 0.45)) < 1e-6]
    assert stamped, "a command carries the estimate's stamp"
    # diver right of centre -> turn right (negative torque.z with the default signs)
    assert h.yaw(h.cmds[-1]) < -0.01
    for c in h.cmds:
        for v in (c.wrench.force.x, c.wrench.force.z, c.wrench.torque.y, c.wrench.torque.z):
            assert math.isfinite(v) and -1.0 <= v <= 1.0


def test_silence_ramps_to_zero_within_stale_timeout(ros_context, executor, spin):
    h = Harness(ros_context, executor)
    h.feed(spin)
    assert abs(h.yaw(h.cmds[-1])) > 0.01
    n = len(h.cmds)
    # stale_timeout 0.3 + ramp 0.2 + one period (0.02): zero by then, and it stays zero
    spin(executor, lambda: False, 0.3 + 0.2 + 0.1)
    spin(executor, lambda: False, 0.3)
    later = h.cmds[n:]
    assert later and all(h.yaw(c) == 0.0 for c in later[-5:])
    assert h.servo.last_command.mode != "active"


def test_lost_state_means_zero(ros_context, executor, spin):
    h = Harness(ros_context, executor)
    h.feed(spin, n=30, state=lambda k: "tracking" if k < 10 else "lost")
    assert h.yaw(h.cmds[-1]) == 0.0


def test_disabled_publishes_zeros_and_service_enables(ros_context, executor, spin):
    h = Harness(ros_context, executor, enabled=False)
    h.feed(spin, n=5)
    assert h.cmds and all(h.yaw(c) == 0.0 for c in h.cmds)
    assert h.cli.wait_for_service(timeout_sec=5)
    fut = h.cli.call_async(SetBool.Request(data=True))
    assert spin(executor, fut.done, 5) and fut.result().success
    h.feed(spin, n=10, start=5)
    assert h.yaw(h.cmds[-1]) < -0.01


def test_bad_gain_rejected_good_gain_live(ros_context, executor, spin):
    h = Harness(ros_context, executor)
    r = h.servo.set_parameters([Parameter("yaw.kp", value=-1.0)])[0]
    assert not r.successful and "yaw.kp" in r.reason
    r = h.servo.set_parameters_atomically([Parameter("yaw.u_min", value=0.5),
                                           Parameter("yaw.u_max", value=0.1)])
    assert not r.successful and r.reason
    r = h.servo.set_parameters([Parameter("yaw.kp", value=0.9)])[0]
    assert r.successful and h.servo.ctl.config.yaw.kp == 0.9


def test_malformed_track_is_skipped(ros_context, executor, spin):
    h = Harness(ros_context, executor)
    assert spin(executor, lambda: h.pub.get_subscription_count() > 0, 5)
    bad = DiagnosticArray()
    h.pub.publish(bad)
    msg = track_msg(1.0)
    msg.status[0].values[0].value = "not-a-number"
    h.pub.publish(msg)
    assert spin(executor, lambda: h.servo.bad_tracks >= 2, 3)
    assert all(math.isfinite(c.wrench.torque.z) for c in h.cmds)


def test_late_but_in_order_tracks_keep_the_servo_active(ros_context, monkeypatch):
    """Issue 15.1 on the real node: estimates 100 ms apart in stamp, arriving 10-180 ms
    late (in order), with the timer ticking in between. The node's clock is driven by
    the test, so the sequence is exact. No clock reset, no command that is not active
    after the first one, and the diagnostics say so."""
    import numpy as np

    import diver_follow.nodes.servo as servo_mod

    clock = [50.0]
    monkeypatch.setattr(servo_mod, "now_sec", lambda node: clock[0])
    node = ServoNode(context=ros_context, parameter_overrides=[
        Parameter("enabled_at_start", value=True)])
    try:
        rng = np.random.default_rng(1)
        modes, t, last = [], clock[0], clock[0]
        for k in range(120):
            arrival = max(50.0 + 0.1 * k + rng.uniform(0.01, 0.18), last + 1e-3)
            while t < arrival:
                clock[0] = t
                node._on_timer()
                modes.append(node.last_command.mode if node.last_command else None)
                t += 0.05
            clock[0] = last = arrival
            node._on_track(track_msg(1000.0 + 0.1 * k))
            modes.append(node.last_command.mode)
        after = modes[modes.index("active"):]
        assert node.ctl.clock_resets == 0
        assert after.count("active") == len(after), {m: after.count(m) for m in set(after)}
        vals = {}
        diag = []
        node.diag_pub.publish = diag.append
        node._publish_diagnostics()
        vals = {kv.key: kv.value for kv in diag[0].status[0].values}
        assert vals["commands_zeroed_while_tracking"] == "0"
    finally:
        node.destroy_node()


def test_nested_yaml_keys_load_and_are_checked_at_start_up(ros_context, tmp_path):
    """`yaw: {kp: ..}` (nested) and `surge.u_max` (dotted) both reach the config; a misspelt
    nested key is named with the nearest valid one; the committed file gives the defaults."""
    from diver_follow.config_tables import SERVO_NODE_PARAMS
    from diver_follow.control import SERVO_PARAMS, default_config
    from diver_follow.params import ParamError, warn_unknown_parameters

    def node(text):
        f = tmp_path / "p.yaml"
        f.write_text(text)
        return ServoNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(f)])

    n = node("servo:\n  ros__parameters:\n    yaw:\n      kp: 0.8\n      kpp: 1.0\n"
             "    surge.u_max: 0.4\n")
    try:
        assert n.ctl.config.yaw.kp == 0.8 and n.ctl.config.surge.u_max == 0.4
        assert n.get_parameter("yaw.kp").value == 0.8
        assert warn_unknown_parameters(n, [SERVO_NODE_PARAMS, SERVO_PARAMS]) == [
            "unknown parameter 'yaw.kpp' (did you mean 'yaw.kp'?): ignored"]
    finally:
        n.destroy_node()
    with pytest.raises(ParamError, match=r"servo\.yaw\.kp: expected a number"):
        node("servo:\n  ros__parameters:\n    yaw:\n      kp: fast\n")
    n = node((ROOT / "config" / "diver_follow.yaml").read_text())
    try:
        assert n.ctl.config == default_config()
    finally:
        n.destroy_node()


def test_timer_sleeps_while_estimates_flow_and_takes_over_when_they_stop(
        ros_context, executor, spin, monkeypatch):
    """Every answered estimate restarts the servo's timer: with estimates 50 ms apart and a
    2 Hz timer it never ticks, so each command is an estimate's answer; once they stop it
    ticks within a period and the watchdog ramps the command to zero."""
    ticks = []
    real = ServoNode._on_timer

    def spy(self):
        ticks.append(self.loop.estimate.stamp if self.loop.estimate is not None else None)
        real(self)

    monkeypatch.setattr(ServoNode, "_on_timer", spy)
    h = Harness(ros_context, executor, extra={"rate": 2.0, "stale_timeout": 1.0})
    t0 = h.feed(spin, n=24)                     # 1.2 s of estimates
    last = t0 + 0.05 * 23
    assert abs(h.yaw(h.cmds[-1])) > 0.01        # still steering: the estimates are fresh
    during = [s for s in ticks if s is not None and s < last - 1e-9]
    assert not during, during                    # no tick between two estimates
    assert spin(executor, lambda: any(s == last for s in ticks), 1.5), ticks
    # the ticks alone (no estimate since) bring it to zero: stale 1 s, ramp 0.2 s
    assert spin(executor, lambda: abs(h.yaw(h.cmds[-1])) == 0.0, 3.0)


def test_stop_sends_zeros_last(ros_context, executor, spin):
    """``stop_work`` (what ``run_nodes`` calls on SIGINT/SIGTERM, and ``destroy_node``):
    the timers stop and the last command is exact zeros, acknowledged by the subscriber."""
    h = Harness(ros_context, executor)
    h.feed(spin)
    assert abs(h.yaw(h.cmds[-1])) > 0.01
    n = len(h.cmds)
    h.servo.stop_work()
    spin(executor, lambda: len(h.cmds) > n, 2)
    spin(executor, lambda: False, 0.2)          # and nothing after it
    assert h.cmds[n:] and all(h.yaw(c) == 0.0 and c.wrench.force.x == 0.0
                              for c in h.cmds[n:]), [h.yaw(c) for c in h.cmds[n:]]
    assert h.servo.last_command.mode == "stopped"
    # tracks that still come while the executor spins (an embedding, a test) are not
    # answered, and the enable service says why
    n = len(h.cmds)
    h.feed(spin, n=5, start=20)
    assert len(h.cmds) == n
    fut = h.cli.call_async(SetBool.Request(data=True))
    assert spin(executor, fut.done, 5) and not fut.result().success
    assert "stopped" in fut.result().message


def test_a_clock_that_stands_still_still_zeroes(ros_context, executor, spin):
    """``use_sim_time`` with no /clock: the node's time stays 0, its timer never fires
    and nothing would age. An upstream that keeps re-sending one track then gets zeros
    from the steady backstop within stale_timeout + ramp_down_time + STEADY_PERIOD."""
    import time

    from diver_follow.nodes.servo import STEADY_PERIOD

    h = Harness(ros_context, executor, extra={"use_sim_time": True})
    assert h.servo.get_clock().now().nanoseconds == 0
    assert spin(executor, lambda: h.pub.get_subscription_count() > 0, 5)
    for k in range(10):
        h.pub.publish(track_msg(1000.0 + 0.05 * k))
        spin(executor, lambda: False, 0.05)
    assert abs(h.yaw(h.cmds[-1])) > 0.01
    frozen_at = time.monotonic()
    while time.monotonic() - frozen_at < 1.5:    # the same track again and again
        h.pub.publish(track_msg(1000.0 + 0.05 * 9))
        spin(executor, lambda: False, 0.05)
    assert 0.3 + 0.2 + STEADY_PERIOD < 1.5 - 0.5   # the backstop's deadline, with margin
    settled = h.cmds[-5:]
    assert all(h.yaw(c) == 0.0 for c in settled), [h.yaw(c) for c in settled]
    assert h.servo.loop.counts()["clock_stalls"] == 1


def test_a_refused_atomic_set_changes_nothing(ros_context, executor):
    """A parameter set that is refused in any part changes no part of it: the servo's
    node table (frame_id) and its core table (gains) are checked together before either
    is applied. (With one callback per table, rclpy ran the core's first: a valid yaw.kp
    went live while the set, refused for frame_id, was reported failed.)"""
    h = Harness(ros_context, executor)
    kp0 = h.servo.ctl.config.yaw.kp
    r = h.servo.set_parameters_atomically([Parameter("yaw.kp", value=kp0 + 0.3),
                                           Parameter("frame_id", value=5)])
    assert not r.successful and "frame_id" in r.reason
    assert h.servo.ctl.config.yaw.kp == kp0 and h.servo.core_params.config.yaw.kp == kp0
    assert h.servo.get_parameter("yaw.kp").value == kp0
    # refused by the core's rules with a valid node-table key in the same set: neither
    # lands (the put-back of a table applied before a refusing on_change: test_params)
    r = h.servo.set_parameters_atomically([Parameter("frame_id", value="odom"),
                                           Parameter("yaw.u_min", value=0.5),
                                           Parameter("yaw.u_max", value=0.1)])
    assert not r.successful and r.reason
    assert h.servo.node_params.config.frame_id == "base_link"
    assert h.servo.get_parameter("frame_id").value == "base_link"
    # and a good atomic set still lands whole
    r = h.servo.set_parameters_atomically([Parameter("yaw.kp", value=kp0 + 0.3),
                                           Parameter("frame_id", value="odom")])
    assert r.successful
    assert h.servo.ctl.config.yaw.kp == kp0 + 0.3 and h.servo.node_params.config.frame_id == "odom"


def test_an_unexpected_error_in_a_track_skips_it_and_the_watchdog_goes_on(
        ros_context, executor, spin, monkeypatch):
    """Any exception while handling one track message (here, the decoder failing in a way
    it never should) skips that message, is counted and logged; the node keeps running,
    and without good tracks its watchdog still brings the command to zero."""
    h = Harness(ros_context, executor)
    h.feed(spin)
    assert abs(h.yaw(h.cmds[-1])) > 0.01

    def broken(msg):
        raise RuntimeError("decoder bug")
    monkeypatch.setattr(wire, "decode_track", broken)
    h.feed(spin, n=10, start=10)
    assert h.servo.callback_errors == 10
    spin(executor, lambda: False, 0.3 + 0.2 + 0.2)
    assert h.cmds and h.yaw(h.cmds[-1]) == 0.0
