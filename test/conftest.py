"""Shared test fixtures.

ROS isolation: every pytest process claims a ROS_DOMAIN_ID of its own by holding an
exclusive lock file for that id (so two test processes running at once never share a
domain; LOCALHOST discovery alone does not isolate them), and discovery is limited to this
machine. Both are set before anything imports rclpy. Each rclpy test gets a private
``Context`` and executor.
"""

from __future__ import annotations

import atexit
import fcntl
import os
import sys
import tempfile
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

_DOMAIN_LOCK = None


def _claim_domain() -> int:
    global _DOMAIN_LOCK
    base = Path(tempfile.gettempdir())
    for domain in range(17, 101):
        fh = open(base / f"diver_follow_ros_domain_{domain}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        _DOMAIN_LOCK = fh  # held until this process exits, closed (unlocked) then
        atexit.register(fh.close)
        return domain
    raise RuntimeError("no free ROS_DOMAIN_ID in 17..100 for this test process")


os.environ["ROS_DOMAIN_ID"] = str(_claim_domain())
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)
os.environ.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "1")


@pytest.fixture
def ros_context():
    """A private, initialised rclpy Context, shut down after the test."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def executor(ros_context):
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ros_context)
    try:
        yield ex
    finally:
        for node in list(ex.get_nodes()):
            ex.remove_node(node)
            node.destroy_node()
        ex.shutdown()


def spin_until(executor, predicate, timeout: float = 5.0, step: float = 0.01) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout`` (s) passes."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=step)
        if predicate():
            return True
    return bool(predicate())


@pytest.fixture
def spin():
    return spin_until


def pytest_collection_modifyitems(config, items):
    """Apply the ``system``/``slow`` tiers listed in test/tiers.py."""
    from tiers import marker_for

    for item in items:
        for name in marker_for(item.path.name, item.originalname or item.name):
            item.add_marker(getattr(pytest.mark, name))
