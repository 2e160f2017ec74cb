"""The executor the node processes spin (``nodes.common.make_executor`` / ``run_node``):
the EventsExecutor where rclpy has it, the SingleThreadedExecutor as the fallback; a clean
exit (status 0) on SIGINT and SIGTERM with either; timers, live timer replacement and
subscriptions work on the EventsExecutor."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from diver_follow import wire  # noqa: E402
from diver_follow.tools import nodeprocs  # noqa: E402
from diver_follow.nodes import common  # noqa: E402
from diver_follow.nodes.common import STREAM_QOS, header_at  # noqa: E402
from diver_follow.nodes.servo import ServoNode  # noqa: E402
from diver_follow.nodes.tracker import TrackerNode  # noqa: E402

try:
    from rclpy.experimental import EventsExecutor  # noqa: F401
    HAVE_EVENTS = True
except ImportError:
    HAVE_EVENTS = False


def test_make_executor_kinds(ros_context, monkeypatch):
    monkeypatch.delenv(common.EXECUTOR_ENV, raising=False)
    ex, kind = common.make_executor(context=ros_context)
    try:
        assert kind == "single" and isinstance(ex, SingleThreadedExecutor)
    finally:
        ex.shutdown()
    monkeypatch.setenv(common.EXECUTOR_ENV, "events")
    ex, kind = common.make_executor(context=ros_context)
    assert kind == ("events" if HAVE_EVENTS else "single")
    assert isinstance(ex, SingleThreadedExecutor) == (kind == "single")
    ex.shutdown()
    monkeypatch.setenv(common.EXECUTOR_ENV, "threaded")
    with pytest.raises(ValueError, match=common.EXECUTOR_ENV):
        common.make_executor(context=ros_context)


def test_make_executor_falls_back_without_events_executor(ros_context, monkeypatch):
    monkeypatch.delenv(common.EXECUTOR_ENV, raising=False)
    monkeypatch.setitem(sys.modules, "rclpy.experimental", None)  # import -> ImportError
    ex, kind = common.make_executor(context=ros_context)
    assert kind == "single" and isinstance(ex, SingleThreadedExecutor)
    ex.shutdown()


@pytest.mark.skipif(not HAVE_EVENTS, reason="this rclpy has no EventsExecutor")
def test_events_executor_runs_subscriptions_timers_and_replaced_timers(ros_context):
    ex, kind = common.make_executor(context=ros_context, kind="events")
    assert kind == "events"
    trk = TrackerNode(context=ros_context,
                      parameter_overrides=[Parameter("publish_rate", value=50.0)])
    srv = ServoNode(context=ros_context, parameter_overrides=[
        Parameter("enabled_at_start", value=True), Parameter("stale_timeout", value=0.3),
        Parameter("ramp_down_time", value=0.2), Parameter("rate", value=50.0)])
    io = Node("executor_test_io", context=ros_context)
    cmds = []
    io.create_subscription(WrenchStamped, "cmd_thrust", cmds.append, 10)
    pub = io.create_publisher(DiagnosticArray, "diver/track", STREAM_QOS)
    for n in (trk, srv, io):
        ex.add_node(n)

    def spin_until(pred, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not pred():
            ex.spin_once(timeout_sec=0.01)
        return pred()

    try:
        assert spin_until(lambda: pub.get_subscription_count() > 0, 10)
        t0 = srv.get_clock().now().nanoseconds * 1e-9
        vals = dict(x=600.0, y=288.0, cov_xx=4.0, cov_xy=0.0, cov_yy=4.0, vx=0.0, vy=0.0,
                    confidence=0.9, kick_hz=1.5, direction=3, coasting=False,
                    time_since_update=0.0, image_w=768.0, image_h=576.0,
                    range_proxy=math.nan)
        for k in range(5):
            pub.publish(wire.encode_track(vals, "tracking", header_at(t0 + 0.05 * k, "cam")))
            spin_until(lambda: False, 0.05)
        # subscription answered at once, with the estimate's stamp
        assert spin_until(lambda: any(c.header.frame_id == "base_link"
                                      and wire.stamp_to_sec(c.header.stamp) >= t0 - 1e-6
                                      for c in cmds), 5)
        # the servo's timer (watchdog) keeps commands coming after the estimates stop
        n_before = len(cmds)
        assert spin_until(lambda: len(cmds) >= n_before + 3, 5)
        # a live rate change replaces the tracker's timer; the new one runs
        old = trk.timer
        fired = []
        trk._on_timer = lambda: fired.append(1)
        r = trk.set_parameters([Parameter("publish_rate", value=40.0)])[0]
        assert r.successful and trk.timer is not old
        assert old not in list(trk.timers)
        assert spin_until(lambda: len(fired) >= 3, 5)
    finally:
        for n in (trk, srv, io):
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()


def _wait_ready(p, log, timeout=60.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if "ready:" in log.read_text():
            return True
        if p.poll() is not None:
            return False
        time.sleep(0.1)
    return False


KINDS = ["single"] + (["events"] if HAVE_EVENTS else [])


@pytest.mark.parametrize("kind", KINDS)
def test_node_processes_exit_cleanly_on_sigint_and_sigterm(tmp_path, kind):
    env = nodeprocs.ros_env()
    env[common.EXECUTOR_ENV] = kind
    runs = []
    for node, sig in (("servo", signal.SIGINT), ("tracker", signal.SIGTERM),
                      ("detector", signal.SIGTERM), ("detector", signal.SIGINT)):
        log = tmp_path / f"{node}-{sig.name}.log"
        fh = open(log, "w")
        p = subprocess.Popen([sys.executable, "-m", f"diver_follow.nodes.{node}"], env=env,
                             stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
        runs.append((node, sig, p, log, fh))
    try:
        for node, sig, p, log, _ in runs:
            assert _wait_ready(p, log), (node, log.read_text()[-2000:])
        time.sleep(0.5)
        for node, sig, p, log, _ in runs:
            p.send_signal(sig)
        for node, sig, p, log, _ in runs:
            try:
                code = p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                code = "hung"
            assert code == 0, (node, sig.name, kind, code, log.read_text()[-2000:])
            assert "Traceback" not in log.read_text(), log.read_text()[-2000:]
    finally:
        for _, _, p, _, fh in runs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
            fh.close()


def test_unknown_executor_kind_is_a_clear_error(tmp_path):
    env = nodeprocs.ros_env()
    env[common.EXECUTOR_ENV] = "threaded"
    p = subprocess.run([sys.executable, "-m", "diver_follow.nodes.servo"], env=env,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr[-2000:]
    assert common.EXECUTOR_ENV in p.stderr and "Traceback" not in p.stderr


def test_malloc_tuning_is_switchable(monkeypatch):
    monkeypatch.setenv(common.MALLOC_ENV, "0")
    assert common.keep_large_buffers_mapped() is False
    monkeypatch.delenv(common.MALLOC_ENV)
    import platform
    if platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
        assert common.keep_large_buffers_mapped() is True


class _Ctx:
    def __init__(self):
        self.valid = True

    def ok(self):
        return self.valid


class _RacingExecutor:
    """spin_once as the SingleThreadedExecutor behaves when a signal shuts the context down
    between the loop's ok() check and the wait-set build: rclpy raises RCLError."""

    def __init__(self, shut_down_first: bool, after: int = 3):
        self.context, self.calls = _Ctx(), 0
        self.shut_down_first, self.after = shut_down_first, after

    def spin_once(self, timeout_sec=None):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        self.calls += 1
        if self.calls == self.after:
            if self.shut_down_first:
                self.context.valid = False
            raise _rclpy.RCLError("Failed to create wait set: the given context is not valid, "
                                  "either rcl_init() was not called or rcl_shutdown() was called.")


def test_spin_ends_quietly_when_a_signal_races_the_wait_set():
    ex = _RacingExecutor(shut_down_first=True)
    common.spin_until_shutdown(ex)  # no exception: it is the shutdown
    assert ex.calls == 3


def test_spin_reraises_a_runtime_error_while_the_context_is_valid():
    ex = _RacingExecutor(shut_down_first=False)
    with pytest.raises(RuntimeError, match="wait set"):
        common.spin_until_shutdown(ex)
    assert ex.calls == 3 and ex.context.ok()


def test_spin_stops_on_a_real_shutdown(ros_context):
    node = Node("spin_stop_probe", context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    fired = []

    def stop():
        fired.append(1)
        ros_context.try_shutdown()

    node.create_timer(0.01, stop)
    try:
        common.spin_until_shutdown(ex)  # returns (or raises the clean-shutdown exception)
    except Exception as exc:  # noqa: BLE001 - only rclpy's shutdown exceptions are clean
        from rclpy.executors import ExternalShutdownException, ShutdownException
        assert isinstance(exc, (ExternalShutdownException, ShutdownException)), exc
    assert fired and not ros_context.ok()


class _WakeCounter:
    def __init__(self):
        self.wakes = 0

    def wake(self):
        self.wakes += 1


def test_stop_signals_takes_the_signal_in_its_thread_and_wakes_the_executor():
    """The stop is taken by StopSignals' own thread (sigwait) and only sets a flag and
    wakes the executor: no handler runs in the thread that spins."""
    old = {s: signal.getsignal(s) for s in common.STOP_SIGNALS}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, common.STOP_SIGNALS)
    try:
        stop = common.StopSignals()              # its thread inherits the blocked mask
        ex = _WakeCounter()
        stop.attach(ex)
        assert not stop.is_set() and stop.signum is None
        signal.pthread_kill(stop._thread.ident, signal.SIGTERM)
        assert stop.event.wait(5.0)
        assert stop.signum == signal.SIGTERM and ex.wakes == 1
        stop._thread.join(5.0)
        assert not stop._thread.is_alive()
        stop.detach()
        late = _WakeCounter()
        stop.attach(late)                        # a stop that came first wakes at once
        assert late.wakes == 1
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for s, h in old.items():
            signal.signal(s, h)


def test_stop_signals_python_handler_only_sets_the_flag():
    old = {s: signal.getsignal(s) for s in common.STOP_SIGNALS}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, common.STOP_SIGNALS)
    try:
        stop = common.StopSignals()
        ex = _WakeCounter()
        stop.attach(ex)
        assert signal.getsignal(signal.SIGINT) == stop._on_python_signal
        stop._on_python_signal(signal.SIGINT, None)   # as Python calls it
        assert stop.is_set() and stop.signum == signal.SIGINT and ex.wakes == 0
        # end its thread (left waiting, it would take this process's later signals)
        signal.pthread_kill(stop._thread.ident, signal.SIGTERM)
        stop._thread.join(5.0)
        assert not stop._thread.is_alive() and stop.signum == signal.SIGINT
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for s, h in old.items():
            signal.signal(s, h)


def test_spin_ends_on_the_stop_event_with_the_context_still_valid(ros_context):
    import threading

    node = Node("spin_stop_event_probe", context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    stop = threading.Event()
    ticks = []

    def tick():
        ticks.append(1)
        if len(ticks) == 3:
            stop.set()
    node.create_timer(0.01, tick)
    try:
        common.spin_until_shutdown(ex, stop)
        assert len(ticks) == 3 and ros_context.ok()
    finally:
        ex.remove_node(node)
        node.destroy_node()
        ex.shutdown()
