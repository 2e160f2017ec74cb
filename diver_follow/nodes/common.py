"""Glue shared by the nodes: QoS profiles, the Jazzy main() idiom, diagnostics helpers."""

from __future__ import annotations

import sys
import time
from typing import Callable

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

from diver_follow.params import ParamError

# Cameras and bags publish best effort: a reliable subscriber would hear nothing.
CAMERA_QOS = qos_profile_sensor_data
# Our own derived streams: reliable, shallow (a late consumer gets the newest, not a backlog).
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


def now_sec(node) -> float:
    t = node.get_clock().now().nanoseconds
    return t * 1e-9


def header_at(stamp_sec: float, frame_id: str):
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    sec = int(stamp_sec // 1)
    nsec = int(round((stamp_sec - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return Header(stamp=Time(sec=max(sec, 0), nanosec=max(nsec, 0)), frame_id=frame_id)


class RateMeter:
    """Counts events and reports their rate over the last report period (wall time)."""

    def __init__(self):
        self.count = 0
        self._last_count = 0
        self._last_t = time.monotonic()

    def tick(self, n: int = 1):
        self.count += n

    def rate(self) -> float:
        t = time.monotonic()
        dt = max(t - self._last_t, 1e-9)
        r = (self.count - self._last_count) / dt
        self._last_count, self._last_t = self.count, t
        return r


def diagnostic(node, name: str, level: int, message: str, values: dict):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    st = DiagnosticStatus(level=level, name=f"{node.get_name()}: {name}", message=message,
                          hardware_id=node.get_name())
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    arr.status = [st]
    return arr


def replace_timer(node, timer, rate_hz: float, callback):
    """A live rate change: the old timer is cancelled and destroyed, a new one returned."""
    timer.cancel()
    node.destroy_timer(timer)
    return node.create_timer(1.0 / rate_hz, callback)


def run_node(factory: Callable, args=None) -> int:
    """The Jazzy main() idiom: init, spin, clean shutdown on Ctrl-C or external shutdown.

    A parameter error at start-up (e.g. a wrong-typed YAML value) is printed as one clear
    line naming the key, and the process exits with status 2 instead of a traceback.
    """
    import os

    import cv2
    import rclpy
    from rclpy.executors import ExternalShutdownException

    cv2.setNumThreads(int(os.environ.get("OPENCV_NUM_THREADS", "1")))
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParamError as exc:
        print(f"[FATAL] parameter error: {exc}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
