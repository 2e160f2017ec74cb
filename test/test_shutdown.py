"""A signal is a clean stop (issue 15 #11): once the context is shut down, the sim's
timer and the detector's frame processing end quietly, with no exception and no error."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

import rclpy  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from diver_follow.nodes.detector import DetectorNode  # noqa: E402
from diver_follow.nodes.sim import SimNode  # noqa: E402

from test_fuzz import good_image, spy_logger  # noqa: E402


def test_sim_tick_after_shutdown_raises_nothing(ros_context):
    sim = SimNode(context=ros_context, parameter_overrides=[
        Parameter("width", value=96), Parameter("height", value=72)])
    sim._on_timer()
    assert sim.frames == 1
    rclpy.try_shutdown(context=ros_context)
    sim._on_timer()          # before the fix: RCLError from publish
    # the context may also go down in the middle of a tick
    real = sim.img_pub.publish

    def fail(msg):
        raise RuntimeError("publisher's context is invalid")
    sim.img_pub.publish = fail
    sim._on_timer()
    sim.img_pub.publish = real
    sim.destroy_node()


def test_detector_frame_after_shutdown_logs_no_error(ros_context):
    det = DetectorNode(context=ros_context)
    spy = spy_logger(det)

    def publish(msg):
        raise RuntimeError("Failed to publish: publisher's context is invalid")
    for k in range(25):
        det._process_safely(good_image(k))
    det.pub.publish = publish
    rclpy.try_shutdown(context=ros_context)
    for k in range(25, 30):
        det._process_safely(good_image(k))
    assert not [c for c in spy.calls if c[0] == "error"], spy.calls
    det.destroy_node()


def test_detector_reader_take_after_shutdown_says_nothing(ros_context):
    det = DetectorNode(context=ros_context)
    spy = spy_logger(det)
    rclpy.try_shutdown(context=ros_context)
    det.sub.destroy()        # what a shut-down context leaves: no usable reader

    assert det._take_pending() == []
    assert not [c for c in spy.calls if c[0] in ("warning", "error")], spy.calls
    det.destroy_node()
