"""Faults (issue 9): node processes killed and restarted mid-run, time going backwards, a
frame flood, and every parameter of every node refusing bad values (live and from YAML).

The process tests start the nodes like ``diver-follow demo`` does (``nodeprocs.start_nodes``,
this test process's ROS_DOMAIN_ID) and publish a kicking-blob camera stream at 10 fps
from here.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Image, PointCloud2  # noqa: E402

from diver_follow.tools import nodeprocs  # noqa: E402
from diver_follow import image as im  # noqa: E402
from diver_follow import wire  # noqa: E402
from diver_follow.config_tables import node_tables  # noqa: E402
from diver_follow.nodes.common import CAMERA_QOS, STREAM_QOS, header_at  # noqa: E402
from diver_follow.nodes.detector import DetectorNode  # noqa: E402
from diver_follow.nodes.servo import ServoNode  # noqa: E402
from diver_follow.nodes.tracker import TrackerNode  # noqa: E402

W, H, FPS = 320, 240, 10.0
STALE, RAMP, RATE = 0.5, 0.5, 20.0
# the watchdog bound: stale timeout + ramp + one period, plus slack for a loaded machine
ZERO_WITHIN = STALE + RAMP + 1.0 / RATE + 1.5


def kicking_frame(k: int) -> np.ndarray:
    """Grey water, noise, a patch left of centre whose brightness swings at 1.5 Hz and
    that wanders slowly (a stand-in for a diver's fins)."""
    rng = np.random.default_rng(k % 997)
    img = np.full((H, W), 90, np.float32) + rng.normal(0, 3, (H, W)).astype(np.float32)
    t = k / FPS
    cx, cy = 100 + 20 * math.sin(2 * math.pi * t / 40.0), 130
    yy, xx = np.mgrid[0:H, 0:W]
    blob = np.exp(-(((xx - cx) / 22.0) ** 2 + ((yy - cy) / 16.0) ** 2))
    img += (60 * math.sin(2 * math.pi * 1.5 * t)) * blob.astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def values(c):
    return (c.wrench.force.x, c.wrench.force.z, c.wrench.torque.y, c.wrench.torque.z)


class Feeder:
    """Publishes the camera stream at 10 fps and records cmd_thrust with arrival times."""

    def __init__(self, ctx, executor, topic=nodeprocs.CAMERA):
        self.io = Node("faults_io", context=ctx)
        self.pub = self.io.create_publisher(Image, topic, CAMERA_QOS)
        self.cmds: list[tuple[float, tuple]] = []
        self.io.create_subscription(
            WrenchStamped, "cmd_thrust",
            lambda m: self.cmds.append((time.monotonic(), values(m))), 50)
        executor.add_node(self.io)
        self.ex = executor
        self.k = 0
        self.next_t = time.monotonic()

    def run(self, seconds: float, until=None) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= self.next_t:
                lum = kicking_frame(self.k)
                self.pub.publish(im.numpy_to_image(
                    lum, "mono8", header=header_at(time.time(), "camera")))
                self.k += 1
                self.next_t = max(self.next_t + 1.0 / FPS, now - 0.5)
            self.ex.spin_once(timeout_sec=0.01)
            if until is not None and until():
                return True
        return until() if until is not None else True

    def active(self, since: float) -> bool:
        return any(t >= since and abs(v[3]) > 0.01 for t, v in self.cmds)

    def zero_from(self, since: float) -> float | None:
        """Arrival time from which every command after ``since`` is exactly zero."""
        after = [(t, v) for t, v in self.cmds if t >= since]
        last_nonzero = max((t for t, v in after if any(x != 0.0 for x in v)), default=None)
        return since if last_nonzero is None else last_nonzero


SERVO_ARGS = ["-p", "enabled_at_start:=true", "-p", f"stale_timeout:={STALE}",
              "-p", f"ramp_down_time:={RAMP}", "-p", f"rate:={RATE}"]


def _start(tmp_path, names, tag):
    d = tmp_path / tag
    d.mkdir()
    return nodeprocs.start_nodes(nodeprocs.ros_env(), d, extra={"servo": SERVO_ARGS},
                                 sim_time=False, names=names), d


def _logs(d):
    return {p.name: p.read_text() for p in d.glob("*.log")}


def test_kill_and_restart_tracker_then_detector(tmp_path, ros_context, executor):
    procs, d0 = _start(tmp_path, ("detector", "tracker", "servo"), "first")
    restarted = {}
    try:
        f = Feeder(ros_context, executor)
        assert f.run(45.0, until=lambda: f.active(0.0)), "servo never became active"
        for victim in ("tracker", "detector"):
            # servoing again (on a loaded machine the track may coast for a moment)
            t_check = time.monotonic()
            assert f.run(15.0, until=lambda: f.active(t_check)), \
                f"not active before killing {victim}"
            p, log = procs[victim] if victim not in restarted else restarted[victim]
            p.send_signal(signal.SIGKILL)
            p.wait(5)
            log.close()
            t_kill = time.monotonic()
            f.run(ZERO_WITHIN + 1.0)
            z = f.zero_from(t_kill)
            assert z - t_kill <= ZERO_WITHIN, f"{victim} killed: commands not zero in time"
            tail = [v for t, v in f.cmds if t > t_kill + ZERO_WITHIN]
            assert len(tail) >= 5 and all(v == (0.0, 0.0, 0.0, 0.0) for v in tail), \
                "the servo keeps publishing exact zeros"
            new, _ = _start(tmp_path, (victim,), f"restart_{victim}")
            restarted.update(new)
            t_restart = time.monotonic()
            assert f.run(40.0, until=lambda: f.active(t_restart)), \
                f"{victim} restarted: track not re-acquired / commands not resumed"
    finally:
        codes = nodeprocs.stop_nodes({k: v for k, v in procs.items() if v[0].poll() is None})
        codes.update(nodeprocs.stop_nodes(restarted))
    assert all(c == 0 for c in codes.values()), codes
    for d in tmp_path.iterdir():
        for name, text in _logs(d).items():
            assert "Traceback" not in text, f"{d.name}/{name}:\n{text[-2000:]}"


# ------------------------------------------------------------------ time going backwards
def test_bag_loop_stamps_jump_back_reset_cleanly(ros_context, executor, spin):
    det = DetectorNode(context=ros_context,
                       parameter_overrides=[Parameter("queue_depth", value=100)])
    trk = TrackerNode(context=ros_context)
    srv = ServoNode(context=ros_context, parameter_overrides=[
        Parameter("enabled_at_start", value=True)])
    io = Node("loop_io", context=ros_context)
    pub = io.create_publisher(Image, "image", CAMERA_QOS)
    spectra, tracks, cmds = [], [], []
    io.create_subscription(PointCloud2, "diver/spectra", spectra.append, STREAM_QOS)
    io.create_subscription(DiagnosticArray, "diver/track", tracks.append, STREAM_QOS)
    io.create_subscription(WrenchStamped, "cmd_thrust", cmds.append, 50)
    for n in (det, trk, srv, io):
        executor.add_node(n)
    assert spin(executor, lambda: pub.get_subscription_count() > 0, 5)
    n_loop, t0 = 60, 1000.0
    errors = []
    for node in (det, trk, srv):
        inner = node.get_logger()

        class Spy:
            def __getattr__(self, name, inner=inner):
                return getattr(inner, name)

            def error(self, msg, **kw):
                errors.append(msg)
        node._logger = Spy()
    resets_before = srv.ctl.clock_resets
    assert trk.tracker.stats["resets"] == 0
    done = [0]
    inner = det.process

    def process(msg):  # the worker's call: count frames finished
        try:
            return inner(msg)
        finally:
            done[0] += 1
    det.process = process
    sent = 0
    for loop in range(2):
        for k in range(n_loop):
            pub.publish(im.numpy_to_image(kicking_frame(k), "mono8",
                                          header=header_at(t0 + k / FPS, "camera")))
            sent += 1
            # one frame at a time (a loaded machine must not lose any to the reader's QoS)
            assert spin(executor, lambda: done[0] >= sent, 10), (done[0], sent)
        assert spin(executor, lambda: det.frames_done >= 20 * (loop + 1), 20), (
            det.frames_done, det.rejected, det.dropped, errors)
        spin(executor, lambda: False, 0.3)
        if loop == 0:
            first = len(spectra)
            assert trk.last is not None and trk.last.state == "tracking"
    stamps = [wire.stamp_to_sec(m.header.stamp) for m in spectra]
    second = stamps[first:]
    window = det.core_params.config.window_s
    assert second, "the detector publishes again after the loop"
    assert min(second) >= t0 + window - 2 / FPS, "the detector re-bootstrapped its window"
    assert trk.tracker.stats["resets"] >= 1, "the tracker reset"
    assert "back" in trk.tracker.last_reset_reason
    assert srv.loop.counts()["stamp_jumps"] >= 1, "the servo saw the jump and reset"
    assert srv.ctl.clock_resets == resets_before, "its controller never saw time run back"
    assert not errors, errors
    assert det._worker.is_alive()
    for c in cmds:
        assert all(math.isfinite(v) and -1 <= v <= 1 for v in values(c))


# ------------------------------------------------------------------ flood
def test_flood_keeps_latency_bounded_and_counts_drops(ros_context, executor, spin):
    depth = 2
    det = DetectorNode(context=ros_context,
                       parameter_overrides=[Parameter("queue_depth", value=depth)])
    io = Node("flood_io", context=ros_context)
    pub = io.create_publisher(Image, "image", CAMERA_QOS)
    diags, lag, state = [], [], {"sent": 0, "max_q": 0}
    frames = [im.numpy_to_image(kicking_frame(k), "mono8") for k in range(60)]

    inner = det.process

    def process(msg):  # runs on the detector's worker thread
        k = round((wire.stamp_to_sec(msg.header.stamp) - 1000.0) * FPS)
        lag.append(state["sent"] - 1 - k)  # frames sent after the one it starts on now
        return inner(msg)
    det.process = process
    io.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    executor.add_node(det)
    executor.add_node(io)
    assert spin(executor, lambda: pub.get_subscription_count() > 0, 5)
    n = 1500
    for k in range(n):
        msg = frames[k % len(frames)]
        msg.header = header_at(1000.0 + k / FPS, "camera")
        pub.publish(msg)
        state["sent"] = k + 1
        executor.spin_once(timeout_sec=0)
        state["max_q"] = max(state["max_q"], len(det._queue))
    assert spin(executor, lambda: not det._queue, 10)
    spin(executor, lambda: False, 1.5)
    assert det.dropped > 0, "a flood must overflow the queue"
    assert state["max_q"] <= depth
    assert lag, "frames were processed during the flood"
    # the detector works on recent frames, never a backlog: the frame it starts on is at
    # most the queue, the DDS reader's history (5) and one in flight behind the newest
    assert max(lag) <= depth + 5 + 2, max(lag)

    def dropped_in(m):
        kv = {v.key: v.value for v in m.status[0].values}
        return int(kv.get("frames_dropped_queue_full", -1))
    assert diags and dropped_in(diags[-1]) == det.dropped

    # after the flood, frames at the camera's pace are detected again (how many flood frames
    # were processed, and so whether a window filled during it, depends on the machine)
    for k in range(n, n + 40):
        msg = frames[k % len(frames)]
        msg.header = header_at(1000.0 + k / FPS, "camera")
        pub.publish(msg)
        spin(executor, lambda: False, 0.03)
    assert spin(executor, lambda: det.frames_done > 0, 10)


def test_idle_frames_run_in_the_callback_and_a_slow_one_leaves_no_backlog(ros_context,
                                                                         executor, spin):
    """An idle detector processes a frame in the subscription callback (the executor's
    thread); the frames that arrive while that frame is slow are taken from the DDS reader
    into the queue at once (oldest dropped and counted), and only the newest ones run
    next, on the worker thread."""
    import threading

    depth = 2
    det = DetectorNode(context=ros_context,
                       parameter_overrides=[Parameter("queue_depth", value=depth)])
    io = Node("slow_io", context=ros_context)
    pub = io.create_publisher(Image, "image", CAMERA_QOS)
    frames = [im.numpy_to_image(kicking_frame(k), "mono8") for k in range(10)]
    ran: list[tuple[int, str]] = []
    started, published = threading.Event(), threading.Event()
    inner = det.process

    def process(msg):
        k = round((wire.stamp_to_sec(msg.header.stamp) - 1000.0) * FPS)
        ran.append((k, threading.current_thread().name))
        if k == 0:  # the slow one: the others are published while it runs
            started.set()
            assert published.wait(10)
            time.sleep(0.3)  # let DDS deliver them to the detector's reader
        return inner(msg)
    det.process = process
    executor.add_node(det)
    executor.add_node(io)
    assert spin(executor, lambda: pub.get_subscription_count() > 0, 5)

    def send(k):
        msg = frames[k]
        msg.header = header_at(1000.0 + k / FPS, "camera")
        pub.publish(msg)

    def late_frames():
        assert started.wait(10)
        for k in range(1, 6):  # 5 = the camera QoS depth: none lost inside DDS
            send(k)
            time.sleep(0.01)
        published.set()
    th = threading.Thread(target=late_frames)
    th.start()
    send(0)
    assert spin(executor, lambda: len(ran) >= 1 + depth, 15), ran
    th.join(5)
    assert spin(executor, lambda: not det._queue and not det._busy, 10)
    spin(executor, lambda: False, 0.3)
    main = threading.current_thread().name
    assert ran[0] == (0, main), ran  # idle: in the callback, on the executor's thread
    assert [k for k, _ in ran] == [0, 4, 5], ran  # the newest `depth`, no backlog
    assert all(name == "detector-worker" for _, name in ran[1:]), ran
    assert det.dropped == 5 - depth
    assert det.frames_inline == 1
    # idle again: the next frame runs in the callback again
    send(6)
    assert spin(executor, lambda: len(ran) >= 4, 10), ran
    assert ran[3] == (6, main) and det.frames_inline == 2


# ------------------------------------------------------------------ parameters
def _bad_values(spec):
    """(value, why) pairs every one of which the node must refuse."""
    kind, out = spec.kind, []
    if kind is bool:
        out += [("yes", "type"), (1, "type"), (0.0, "type")]
    elif kind is int:
        out += [("3", "type"), (1.5, "type"), (True, "type"), ([1], "type")]
        if spec.lo is not None:
            out.append((int(math.floor(spec.lo)) - 1, "below"))
        if spec.hi is not None:
            out.append((int(math.ceil(spec.hi)) + 1, "above"))
    elif kind is float:
        out += [("1.0", "type"), (True, "type"), ([1.0], "type"), (math.nan, "finite"),
                (math.inf, "finite")]
        if spec.lo is not None:
            out.append((spec.lo - max(1.0, abs(spec.lo)), "below"))
        if spec.hi is not None:
            out.append((spec.hi + max(1.0, abs(spec.hi)), "above"))
    elif kind is str:
        out += [(5, "type"), (True, "type"), (["a"], "type")]
        if spec.choices:
            out.append(("definitely_not_a_choice", "choice"))
    else:
        ek = spec.element_kind
        n = spec.length if spec.length and spec.length > 0 else max(len(spec.default), 1)
        out += [("abc", "type"), (3.0, "type")]
        if ek in (int, float):
            out.append((["x"] * n, "type"))
            if spec.hi is not None:
                out.append(([ek(spec.hi + max(1.0, abs(spec.hi)))] * n, "above"))
            if spec.lo is not None:
                out.append(([ek(spec.lo - max(1.0, abs(spec.lo)))] * n, "below"))
        if spec.length is not None and spec.length > 0:
            out.append((list(spec.default) * 2 + list(spec.default[:1]), "length"))
        elif spec.length is not None and spec.length < 0 and spec.default:
            out.append((list(spec.default) + list(spec.default[:1]), "length"))
    return out


NODE_CLASSES = {"detector": DetectorNode, "tracker": TrackerNode, "servo": ServoNode}


def test_every_parameter_rejects_bad_values_live(ros_context):
    checked = 0
    for name, tables in node_tables().items():
        cls = NODE_CLASSES.get(name)
        if cls is None:
            from diver_follow.nodes.sim import SimNode as cls
        node = cls(context=ros_context)
        try:
            for specs, _ in tables:
                for spec in specs:
                    before = node.get_parameter(spec.name).value
                    for value, why in _bad_values(spec):
                        r = node.set_parameters([Parameter(spec.name, value=value)])[0]
                        assert not r.successful, f"{name}.{spec.name}={value!r} ({why}) accepted"
                        assert r.reason and (spec.name in r.reason or
                                             "read-only" in r.reason.lower()), \
                            f"{name}.{spec.name}={value!r}: reason {r.reason!r}"
                        assert node.get_parameter(spec.name).value == before
                        checked += 1
        finally:
            node.destroy_node()
    print("parameter values refused:", checked)
    assert checked > 300


BAD_YAML = {
    "detector": ("queue_depth", '"many"'),
    "tracker": ("publish_rate", "[1.0, 2.0]"),
    "servo": ("stale_timeout", "true"),
}
OUT_OF_RANGE_YAML = {"tracker": ("publish_rate", "0.001")}


def test_bad_yaml_at_start_up_is_a_clear_error_naming_the_key(tmp_path):
    env = nodeprocs.ros_env()
    runs = {}
    for tag, table in (("type", BAD_YAML), ("range", OUT_OF_RANGE_YAML)):
        for node, (key, val) in table.items():
            y = tmp_path / f"{node}_{tag}.yaml"
            y.write_text(f"{node}:\n  ros__parameters:\n    {key}: {val}\n")
            args = [sys.executable, "-m", f"diver_follow.nodes.{node}", "--ros-args",
                    "--params-file", str(y)]
            runs[(node, tag)] = (key, subprocess.Popen(
                args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                start_new_session=True))
    try:
        for (node, tag), (key, p) in runs.items():
            out, err = p.communicate(timeout=60)
            assert p.returncode == 2, (node, tag, p.returncode, err[-2000:])
            lines = [ln for ln in err.splitlines() if "parameter error" in ln]
            assert len(lines) == 1 and key in lines[0] and node in lines[0], err[-2000:]
            assert "Traceback" not in err
    finally:
        for _, p in runs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)


# ------------------------------------------------------------------ soak (short)
def test_soak_short_run_reports_and_loses_nothing():
    from diver_follow.tools.soak import run_soak

    res = run_soak(bag_seconds=30.0, print_report=False)
    assert res["frames_published"] == 300 and res["bag_seconds"] == pytest.approx(30.0)
    assert res["frames_dropped_queue_full"] == 0 and res["frames_rejected_malformed"] == 0
    assert res["frames_processed"] + res["frames_bootstrapping"] == res["frames_published"]
    assert res["frames_bootstrapping"] <= 25, "bootstraps once: stamps continue across loops"
    assert res["messages"]["spectra"] == res["frames_processed"]
    assert res["messages"]["track"] >= res["messages"]["spectra"]
    assert res["cmd_non_finite_or_out_of_range"] == 0
    assert res["max_queue_length"] <= res["queue_depth"]
    exp = res["diagnostics_expected"]
    assert exp - 3 <= res["diagnostics_received"] <= exp + 6, res
    assert set(res["diagnostics_by_node"]) == {"detector", "tracker", "servo"}
    assert res["rss_start_kib"] > 0 and res["rss_end_kib"] > 0


def test_soak_counts_a_real_loss_and_keeps_its_pace(monkeypatch):
    """Three spectra lost on the way (the detector's publish swallowed): the soak still
    sends every frame (it waits for its own consumers at most once, then books the gap as
    lost) and reports exactly those three as missing."""
    from diver_follow.nodes import detector as det_mod
    from diver_follow.tools.soak import run_soak

    orig_init = det_mod.DetectorNode.__init__

    def init(self, *a, **k):
        orig_init(self, *a, **k)
        publish, n = self.pub.publish, [0]

        def lossy(msg):
            n[0] += 1
            if 10 <= n[0] < 13:
                return
            publish(msg)
        self.pub.publish = lossy

    monkeypatch.setattr(det_mod.DetectorNode, "__init__", init)
    res = run_soak(bag_seconds=20.0, print_report=False, max_wall_s=60.0)
    assert res["frames_published"] == 200, res
    assert res["messages"]["spectra"] == res["frames_processed"] - 3, res


@pytest.mark.parametrize("what", ["missing", "directory", "binary", "not a reference"])
def test_a_reference_file_that_cannot_be_used_is_refused_live(ros_context, tmp_path, what):
    """``ros2 param set /detector reference_file PATH`` with a path that cannot be read
    (missing, a directory, binary junk) or is no reference: refused with a reason naming
    the path, the parameter and the reference in use unchanged, and the node goes on.
    (A missing file once raised FileNotFoundError out of the callback and took the
    detector process down.)"""
    path = {"missing": tmp_path / "typo.yaml", "directory": tmp_path}.get(what)
    if what == "binary":
        path = tmp_path / "junk.yaml"
        path.write_bytes(bytes(range(256)) * 4)
    elif what == "not a reference":
        path = tmp_path / "other.yaml"
        path.write_text("detector:\n  ros__parameters: {}\n")
    node = DetectorNode(context=ros_context)
    try:
        before = node.get_parameter("reference_file").value
        ref = node.detector.reference
        for call in (lambda: node.set_parameters([Parameter("reference_file",
                                                            value=str(path))])[0],
                     lambda: node.set_parameters_atomically([Parameter("reference_file",
                                                                       value=str(path))])):
            r = call()
            assert not r.successful and str(path) in r.reason, r.reason
            assert node.get_parameter("reference_file").value == before
            assert node.node_params.config.reference_file == before
            assert node.detector.reference is ref
        # refused with another key of the same table: that key does not land either
        depth = node._queue.maxlen
        r = node.set_parameters_atomically([Parameter("queue_depth", value=depth + 3),
                                            Parameter("reference_file", value=str(path))])
        assert not r.successful and str(path) in r.reason
        assert node._queue.maxlen == depth == node.node_params.config.queue_depth
        assert node.get_parameter("queue_depth").value == depth
    finally:
        node.destroy_node()
