"""The follower's in-process links (``nodes.follower.link_in_process``, ``LocalInput``):
spectra go from the detector to the tracker and tracks from the tracker to the servo as
direct calls on the executor's thread, not through DDS; the topics are still published;
a call from another thread runs on the executor's thread, in order; a failing receiver
never reaches the sender."""

from __future__ import annotations

import threading

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from diver_follow import image as im  # noqa: E402
from diver_follow.nodes.common import COMMAND_QOS, STREAM_QOS, LocalInput, header_at  # noqa: E402
from diver_follow.nodes.detector import DetectorNode  # noqa: E402
from diver_follow.nodes.follower import link_in_process  # noqa: E402
from diver_follow.nodes.servo import ServoNode  # noqa: E402
from diver_follow.nodes.tracker import TrackerNode  # noqa: E402
from test_node_pipeline import FPS, kicking_frame  # noqa: E402


def test_local_input_runs_on_the_executor_thread_in_order(ros_context, executor, spin):
    node = Node("local_input_test", context=ros_context)
    executor.add_node(node)
    seen: list[tuple[int, threading.Thread]] = []
    inp = LocalInput(node, lambda m: seen.append((m, threading.current_thread())), depth=3)
    inp.deliver(0, on_executor=True)                     # inline: at once, on this thread
    assert seen == [(0, threading.current_thread())]
    spinner = threading.current_thread()
    t = threading.Thread(target=lambda: [inp.deliver(k, on_executor=False) for k in (1, 2)])
    t.start()
    t.join()
    assert len(seen) == 1                                # queued until the executor runs
    assert spin(executor, lambda: len(seen) == 3)
    assert [m for m, _ in seen] == [0, 1, 2]
    assert all(th is spinner for _, th in seen)          # the executor's (this) thread
    for k in range(3, 8):                                # past the depth: oldest dropped
        inp.deliver(k, on_executor=False)
    assert spin(executor, lambda: seen[-1][0] == 7)
    assert [m for m, _ in seen[3:]] == [5, 6, 7] and inp.dropped == 2


def test_local_input_failure_stays_with_the_receiver(ros_context, executor):
    node = Node("local_input_fail", context=ros_context)
    executor.add_node(node)

    def boom(msg):
        raise RuntimeError("receiver bug")

    inp = LocalInput(node, boom)
    inp.deliver("x", on_executor=True)                   # logged, not raised
    assert inp.delivered == 1


def test_follower_links_bypass_dds_and_still_publish(ros_context, executor, spin):
    det = DetectorNode(context=ros_context,
                       parameter_overrides=[Parameter("queue_depth", value=50)])
    trk = TrackerNode(context=ros_context)
    srv = ServoNode(context=ros_context,
                    parameter_overrides=[Parameter("enabled_at_start", value=True)])
    io = Node("follower_links_io", context=ros_context)
    spectra, tracks, cmds = [], [], []
    io.create_subscription(PointCloud2, "diver/spectra", spectra.append, STREAM_QOS)
    io.create_subscription(DiagnosticArray, "diver/track", tracks.append, STREAM_QOS)
    io.create_subscription(WrenchStamped, "cmd_thrust", cmds.append, COMMAND_QOS)
    outside = io.create_publisher(PointCloud2, "diver/spectra", STREAM_QOS)
    for n in (det, trk, srv, io):
        executor.add_node(n)
    link_in_process([det, trk, srv])
    assert trk.sub is None and srv.sub is None           # no DDS input left
    assert trk.local_input.deliver in det.local_sinks
    assert srv.local_input.deliver in trk.local_sinks
    handled = []
    srv_handle = srv._handle_track
    srv._handle_track = lambda m: (handled.append(m), srv_handle(m))
    answers = []
    for k in range(int(4 * FPS)):                        # frames straight into the node
        before, seen = det.frames_done, len(handled)
        det.process(im.numpy_to_image(kicking_frame(k), "mono8",
                                      header=header_at(100.0 + k / FPS, "camera")))
        if det.frames_done == before:
            continue                                     # still filling the first window
        # the spectra reached the tracker, and its track the servo, within the call
        assert trk.spectra_in == det.frames_done == trk.local_input.delivered
        assert len(handled) == seen + 1
        answers.append(handled[-1])
        # and the topics are still published for others
        assert spin(executor, lambda: len(spectra) == det.frames_done, timeout=5.0)
        assert answers[-1].header.stamp == spectra[-1].header.stamp
    done = det.frames_done
    assert done > 10
    assert spin(executor, lambda: tracks and cmds, timeout=5.0)
    # spectra from another process on the topic are not this tracker's input
    outside.publish(spectra[-1])
    spin(executor, lambda: False, timeout=0.5)
    assert trk.spectra_in == done
