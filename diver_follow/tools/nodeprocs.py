"""The node processes behind ``demo``, ``demo --sim`` and ``bench``'s latency run: their DDS
environment, start and stop, and small waiting helpers. Imports no rclpy."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from diver_follow.pipeline import share_file

CAMERA = "/camera/image_raw"   # the detector's (and sim's) ``image``, remapped here
OUTPUTS = {                    # the nodes' output topics and their types
    "/diver/spectra": "sensor_msgs/msg/PointCloud2",
    "/diver/track": "diagnostic_msgs/msg/DiagnosticArray",
    "/diver/position": "geometry_msgs/msg/PointStamped",
    "/cmd_thrust": "geometry_msgs/msg/WrenchStamped",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def ros_env() -> dict:
    """This process's environment for the node processes: Fast DDS (unless
    ``RMW_IMPLEMENTATION`` says otherwise) with ``config/fastdds_shm.xml``, discovery on
    localhost, unbuffered output."""
    env = dict(os.environ)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(share_file("config", "fastdds_shm.xml"))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "1")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def start_nodes(env: dict, log_dir: Path, extra: dict[str, list[str]] | None = None,
                sim_time: bool = True, names=("detector", "tracker", "servo")):
    """Start ``python -m diver_follow.nodes.<name>`` for each of ``names`` (``follower``: the
    three nodes in one process) with the shipped
    parameter file and ``use_sim_time``, the camera remapped to ``CAMERA``, plus
    ``extra[name]`` ROS arguments; each logs to ``log_dir/<name>.log``. Returns name ->
    (Popen, log file), for ``stop_nodes``."""
    params = str(share_file("config", "diver_follow.yaml"))
    procs = {}
    for name in names:
        args = [sys.executable, "-m", f"diver_follow.nodes.{name}", "--ros-args",
                "--params-file", params, "-p", f"use_sim_time:={'true' if sim_time else 'false'}"]
        if name in ("detector", "sim", "follower"):
            args += ["-r", f"image:={CAMERA}"]
        args += (extra or {}).get(name, [])
        log = open(log_dir / f"{name}.log", "w")
        procs[name] = (subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT,
                                        start_new_session=True), log)
    return procs


def stop_nodes(procs, timeout: float = 10.0) -> dict[str, int]:
    """SIGINT every process of ``start_nodes``, kill what has not exited after ``timeout``
    seconds in all; returns name -> exit status."""
    codes = {}
    for name, (p, _) in procs.items():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    end = time.monotonic() + timeout
    for name, (p, log) in procs.items():
        try:
            codes[name] = p.wait(timeout=max(end - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            p.kill()
            codes[name] = p.wait()
        log.close()
    return codes


def prepare_run(out: Path, rec_name: str) -> tuple[dict, Path]:
    """Output folder, the DDS environment (also set for this process, before rclpy starts)
    and a fresh path for the recording."""
    out.mkdir(parents=True, exist_ok=True)
    env = ros_env()
    os.environ.update({k: env[k] for k in ("RMW_IMPLEMENTATION",
                                            "FASTRTPS_DEFAULT_PROFILES_FILE",
                                            "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    rec_path = out / rec_name
    if rec_path.exists():
        shutil.rmtree(rec_path)
    return env, rec_path


def wait_for(pred, timeout: float, step: float = 0.1) -> bool:
    """Poll ``pred()`` every ``step`` s for up to ``timeout`` s; its last value."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


def spin_until(ex, stop: threading.Event) -> None:
    """Spin the executor ``ex`` (50 ms slices) until ``stop`` is set."""
    while not stop.is_set():
        ex.spin_once(timeout_sec=0.05)
