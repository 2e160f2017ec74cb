"""The one-process follower (issue 16): ``scripts/follower`` runs the detector, tracker and
servo nodes in one process on one executor, with the same names, topics and parameter
YAML as the three processes; a camera stream published from here comes back as thrust."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from diver_follow import image as im  # noqa: E402
from diver_follow.nodes.common import CAMERA_QOS, header_at  # noqa: E402
from test_faults import FPS, kicking_frame  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
def test_follower_turns_camera_frames_into_thrust_in_one_process(tmp_path, ros_context,
                                                                 executor):
    params = tmp_path / "p.yaml"
    params.write_text("servo:\n  ros__parameters:\n    enabled_at_start: true\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "follower"), "--ros-args",
         "--params-file", str(ROOT / "config" / "diver_follow.yaml"),
         "--params-file", str(params)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    io = Node("follower_test_io", context=ros_context)
    pub = io.create_publisher(Image, "image", CAMERA_QOS)
    cmds: list[WrenchStamped] = []
    io.create_subscription(WrenchStamped, "cmd_thrust", cmds.append, 50)
    executor.add_node(io)
    stamps = set()
    try:
        names: set[str] = set()
        end = time.monotonic() + 40.0
        while time.monotonic() < end and not {"detector", "tracker", "servo"} <= names:
            executor.spin_once(timeout_sec=0.1)
            names = set(io.get_node_names())
        assert {"detector", "tracker", "servo"} <= names, names
        k, next_t = 0, time.monotonic()
        end = time.monotonic() + 60.0
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= next_t:
                stamp = 1000.0 + k / FPS
                stamps.add(round(stamp, 3))
                pub.publish(im.numpy_to_image(kicking_frame(k), "mono8",
                                              header=header_at(stamp, "camera")))
                k += 1
                next_t += 1.0 / FPS
            executor.spin_once(timeout_sec=0.01)
            if any(abs(c.wrench.torque.z) > 0.01 for c in cmds):
                break
        active = [c for c in cmds if abs(c.wrench.torque.z) > 0.01]
        assert active, f"no thrust after {k} frames ({len(cmds)} zero commands)"
        for c in cmds:
            v = (c.wrench.force.x, c.wrench.force.z, c.wrench.torque.y, c.wrench.torque.z)
            assert all(math.isfinite(x) and abs(x) <= 1.0 for x in v)
        # the camera's stamps are carried through to the commands answering them
        answered = {round(c.header.stamp.sec + c.header.stamp.nanosec * 1e-9, 3)
                    for c in active}
        assert answered & stamps, (sorted(answered)[:5], sorted(stamps)[:5])
        # the stop: the last command the servo sends on its way down is zeros, so a
        # thruster driver that holds its last setpoint is not left turning
        n = len(cmds)
        proc.send_signal(signal.SIGINT)
        end = time.monotonic() + 30.0
        while proc.poll() is None and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        for _ in range(10):
            executor.spin_once(timeout_sec=0.02)
        last = cmds[-1]
        assert len(cmds) > n and (last.wrench.force.x, last.wrench.force.z,
                                  last.wrench.torque.y, last.wrench.torque.z) == (0, 0, 0, 0), \
            (len(cmds) - n, last.wrench)
    finally:
        executor.remove_node(io)
        io.destroy_node()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
    assert proc.returncode == 0, err[-2000:]
    assert "Traceback" not in err, err[-2000:]
    assert "follower ready" in err, err[-2000:]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
def test_follower_stops_cleanly_while_frames_flow(ros_context, executor, sig):
    """The stop lands while camera frames keep coming (and the detector processes and
    publishes them): exit status 0, not a crash (-11 was seen in ~2 of 100 runs with
    rclpy's own signal handlers shutting the context down under the publishing nodes).
    test/stress_follower_sigint.py repeats this many times."""
    from sensor_msgs.msg import PointCloud2

    from diver_follow.nodes.common import STREAM_QOS

    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "follower"), "--ros-args",
         "-p", "servo:enabled_at_start:=true"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    io = Node("follower_stop_io", context=ros_context)
    pub = io.create_publisher(Image, "image", CAMERA_QOS)
    spectra = []
    io.create_subscription(PointCloud2, "diver/spectra", spectra.append, STREAM_QOS)
    executor.add_node(io)
    fps = 30.0
    k, next_t, sent_at = 0, time.monotonic(), None
    try:
        end = time.monotonic() + 90.0
        while time.monotonic() < end and proc.poll() is None:
            now = time.monotonic()
            if now >= next_t:
                pub.publish(im.numpy_to_image(kicking_frame(k), "mono8",
                                              header=header_at(1000.0 + k / fps, "camera")))
                k += 1
                next_t = max(next_t + 1.0 / fps, now)
            executor.spin_once(timeout_sec=0.005)
            if sent_at is None and len(spectra) >= 5:
                proc.send_signal(sig)          # frames keep coming after this
                sent_at = (k, len(spectra))
        assert sent_at is not None, f"no spectra after {k} frames"
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, (proc.returncode, sent_at, err[-2000:])
    assert "Traceback" not in err, err[-2000:]
