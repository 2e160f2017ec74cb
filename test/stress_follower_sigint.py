#!/usr/bin/env python3
"""Stress run (not a test: it asserts nothing, it counts): SIGINT (or SIGTERM) to a node
process while camera frames keep flowing into it, many times; prints how the runs ended.

    ./dev run python test/stress_follower_sigint.py --runs 60
    ./dev run python test/stress_follower_sigint.py --runs 60 --node detector --signal TERM

Each run starts ``scripts/<node>`` (default ``follower``: detector, tracker and servo in one
process), waits for its ready line and for its first ``diver/spectra`` message (the
window is full, frames are being processed and published), waits a random 0-``--jitter``
s more, sends the signal while this process keeps publishing the camera stream, and waits
for the exit. A crash shows as a negative exit status (-11: SIGSEGV, -6: SIGABRT). The
camera stream (``--size``, ``--encoding``, ``--fps``) is a kicking blob on noise, so the
tracker tracks and the servo commands while the stop lands. The ROS domain is claimed the
way the test suite claims one (test/conftest.py's lock files), so it runs beside pytest.
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import random
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "test"))
sys.path.insert(0, str(ROOT))

from conftest import _claim_domain  # noqa: E402  (sets nothing by itself)

os.environ["ROS_DOMAIN_ID"] = str(_claim_domain())
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import Image, PointCloud2  # noqa: E402

from diver_follow import image as im  # noqa: E402
from diver_follow.nodes.common import CAMERA_QOS, STREAM_QOS, header_at  # noqa: E402


def kicking_frames(w: int, h: int, fps: float, encoding: str, n: int) -> list[np.ndarray]:
    """``n`` frames (a whole number of 1.5 Hz periods when n/fps is): grey water, noise,
    a blob left of centre whose brightness swings at 1.5 Hz."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:h, 0:w]
    blob = np.exp(-(((xx - 0.3 * w) / (0.07 * w)) ** 2 + ((yy - 0.55 * h) / (0.07 * h)) ** 2))
    out = []
    for k in range(n):
        img = 90 + rng.normal(0, 3, (h, w)) + 60 * math.sin(2 * math.pi * 1.5 * k / fps) * blob
        g = np.clip(img, 0, 255).astype(np.uint8)
        out.append(np.ascontiguousarray(np.repeat(g[:, :, None], 3, axis=2))
                   if encoding == "bgr8" else g)
    return out


class Camera:
    """Publishes the frames at ``fps`` from a thread of its own, spinning its own executor
    (for the spectra subscription) in between."""

    def __init__(self, ctx, frames, encoding: str, fps: float):
        self.node = Node("stress_camera", context=ctx)
        self.pub = self.node.create_publisher(Image, "image", CAMERA_QOS)
        self.spectra = 0
        self.node.create_subscription(PointCloud2, "diver/spectra", self._on_spectra,
                                      STREAM_QOS)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.frames, self.encoding, self.fps = frames, encoding, fps
        self.k = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _on_spectra(self, _msg):
        self.spectra += 1

    def _run(self):
        nxt = time.monotonic()
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= nxt:
                img = self.frames[self.k % len(self.frames)]
                stamp = 1000.0 + self.k / self.fps
                self.pub.publish(im.numpy_to_image(img, self.encoding,
                                                   header=header_at(stamp, "camera")))
                self.k += 1
                nxt += 1.0 / self.fps
                if nxt < now:            # fell behind (loaded machine): no burst
                    nxt = now + 1.0 / self.fps
            self.ex.spin_once(timeout_sec=max(0.0, min(nxt - time.monotonic(), 0.01)))

    def close(self):
        self.stop.set()
        self.thread.join(5.0)
        self.ex.remove_node(self.node)
        self.node.destroy_node()
        self.ex.shutdown()


def one_run(cam: Camera, node: str, sig, jitter: float, ros_args: list[str],
            before_signal=None, timeout: float = 60.0) -> tuple[int | None, str, str]:
    """(exit status or None for a hang, where the signal landed, stderr tail);
    ``before_signal()`` is called just before the signal."""
    env = dict(os.environ, PYTHONUNBUFFERED="1", RCUTILS_LOGGING_BUFFERED_STREAM="0",
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, str(ROOT / "scripts" / node), "--ros-args", *ros_args]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    err: collections.deque = collections.deque(maxlen=40)
    ready = f"{node} ready" if node != "sim" else "ready"
    seen_ready = False
    spectra0 = cam.spectra
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        r, _, _ = select.select([proc.stderr], [], [], 0.05)
        if r:
            line = proc.stderr.readline()
            if line:
                err.append(line)
                seen_ready = seen_ready or ready in line
        if seen_ready and cam.spectra > spectra0:
            break
    if proc.poll() is not None or not (seen_ready and cam.spectra > spectra0):
        if before_signal is not None:
            before_signal()
    if proc.poll() is not None:
        return proc.returncode, "exited before the signal", "".join(err)
    if not (seen_ready and cam.spectra > spectra0):
        proc.kill()
        proc.wait()
        return None, "never ready or no spectra", "".join(err)
    time.sleep(random.uniform(0.0, jitter))
    where = f"after {cam.spectra - spectra0} spectra"
    if before_signal is not None:
        before_signal()
        where += ", camera gone"
    proc.send_signal(sig)
    try:
        _, tail = proc.communicate(timeout=30.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, tail = proc.communicate()
        return None, where + ", no exit within 30 s", "".join(err) + tail
    return proc.returncode, where, "".join(err) + tail


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=60)
    ap.add_argument("--node", default="follower",
                    choices=["follower", "detector", "tracker", "servo"])
    ap.add_argument("--signal", default="INT", choices=["INT", "TERM"])
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--size", default="768x576", help="WxH of the camera frames")
    ap.add_argument("--encoding", default="bgr8", choices=["bgr8", "mono8"])
    ap.add_argument("--jitter", type=float, default=1.5,
                    help="random extra wait (s) after the first spectra, before the signal")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--camera-per-run", action="store_true",
                    help="a fresh camera node and context per run, destroyed just before "
                    "the signal (the pattern of test/test_follower.py) instead of one "
                    "camera streaming through every stop")
    a = ap.parse_args(argv)
    random.seed(a.seed)
    w, h = (int(v) for v in a.size.lower().split("x"))
    sig = signal.SIGINT if a.signal == "INT" else signal.SIGTERM
    ros_args = ["--params-file", str(ROOT / "config" / "diver_follow.yaml"),
                "-p", "servo:enabled_at_start:=true"] if a.node == "follower" else []
    if a.node in ("tracker", "servo"):
        print("note: tracker/servo alone get no spectra from here; use follower or detector",
              file=sys.stderr)
        return 2
    frames = kicking_frames(w, h, a.fps, a.encoding, int(round(2 * a.fps)))

    def camera():
        ctx = Context()
        rclpy.init(context=ctx)
        return Camera(ctx, frames, a.encoding, a.fps), ctx

    def close(cam, ctx):
        cam.close()
        rclpy.try_shutdown(context=ctx)

    cam, ctx = camera()
    codes: collections.Counter = collections.Counter()
    t0 = time.monotonic()
    try:
        for i in range(a.runs):
            if a.camera_per_run and cam is None:
                cam, ctx = camera()
            before = (lambda: close(cam, ctx)) if a.camera_per_run else None
            rc, where, err = one_run(cam, a.node, sig, a.jitter, ros_args, before)
            if a.camera_per_run:
                cam = None
            codes[rc] += 1
            bad = rc != 0 or "Traceback" in err
            print(f"run {i + 1:3d}/{a.runs}: exit {rc} ({where})"
                  + ("  <-- " + err.strip().splitlines()[-1][:160] if bad and err.strip()
                     else ""), flush=True)
    finally:
        if cam is not None:
            close(cam, ctx)
    crashes = sum(n for rc, n in codes.items() if rc is not None and rc < 0)
    how = ("just after the camera (its own context) went away, as in test_follower.py"
           if a.camera_per_run else "while frames flow")
    print(f"\n{a.node}, SIG{a.signal} {how}; {a.size} {a.encoding} frames at "
          f"{a.fps:g} fps: {a.runs} runs in {time.monotonic() - t0:.0f} s; exit statuses "
          f"{dict(sorted(codes.items(), key=lambda kv: str(kv[0])))}; crashes (negative "
          f"status) {crashes}; hangs/never ready {codes.get(None, 0)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
