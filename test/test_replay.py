"""Bag replay: order, stamps and rate preserved (within a stated tolerance), recorded QoS
offered, /clock drives a use_sim_time node; and the recorder writes a readable bag."""

import threading
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import CompressedImage, Image  # noqa: E402

from diver_follow import wire  # noqa: E402
from diver_follow.bags import open_bag, write_scene_bag  # noqa: E402
from diver_follow.footage import Frame, FrameTruth  # noqa: E402
from diver_follow.tools.replay import BagPlayer, TopicRecorder, qos_from_offered  # noqa: E402

RATE_TOLERANCE = 0.15  # replayed inter-frame gaps within 15 % of the recorded ones (median)


@pytest.fixture
def small_bag(tmp_path):
    frames = []
    for k in range(20):
        img = np.full((48, 64, 3), 40 + 5 * k, np.uint8)
        frames.append(Frame(k, k * 0.1, img, FrameTruth()))
    path = tmp_path / "small"
    write_scene_bag(path, frames, scene="test", seed=0)
    return path


def _play_in_thread(player):
    th = threading.Thread(target=player.play, daemon=True)
    th.start()
    return th


def test_replay_preserves_order_stamps_rate_and_qos(small_bag, ros_context, executor, spin):
    player = BagPlayer(small_bag, rate=2.0, decompress=True, context=ros_context)
    pub = player.pubs["/camera/image_raw/compressed"]
    assert pub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    io = Node("replay_test_io", context=ros_context)
    got, raw, arrival = [], [], []

    def on_comp(m):
        got.append(wire.stamp_to_sec(m.header.stamp))
        arrival.append(time.monotonic())

    io.create_subscription(CompressedImage, "/camera/image_raw/compressed", on_comp,
                           qos_profile_sensor_data)
    io.create_subscription(Image, "/camera/image_raw", lambda m: raw.append(m),
                           qos_profile_sensor_data)
    executor.add_node(io)
    assert spin(executor, lambda: pub.get_subscription_count() > 0, 5)
    th = _play_in_thread(player)
    assert spin(executor, lambda: len(got) >= 20 and len(raw) >= 20, 10)
    th.join(5)
    player.close()
    player.destroy_node()
    with open_bag(small_bag) as bag:
        want = [wire.stamp_to_sec(m.header.stamp) for _, _, _, m in
                bag.messages(["/camera/image_raw/compressed"])]
    assert got == want  # order and stamps
    assert [wire.stamp_to_sec(m.header.stamp) for m in raw] == want
    assert raw[0].encoding == "bgr8" and raw[0].width == 64
    gaps = np.diff(arrival)
    assert abs(np.median(gaps) - 0.05) <= RATE_TOLERANCE * 0.05 + 0.01  # 0.1 s at x2


def test_clock_drives_a_sim_time_node(small_bag, ros_context, executor, spin):
    player = BagPlayer(small_bag, rate=4.0, context=ros_context)
    node = Node("sim_time_listener", context=ros_context,
                parameter_overrides=[Parameter("use_sim_time", value=True)])
    clocks = []
    node.create_subscription(Clock, "/clock", lambda m: clocks.append(m), 10)
    executor.add_node(node)
    assert spin(executor, lambda: player.clock_pub.get_subscription_count() > 0, 5)
    th = _play_in_thread(player)
    assert spin(executor, lambda: len(clocks) >= 20, 10)
    th.join(5)
    start = player.reader.start_ns
    player.close()
    player.destroy_node()
    spin(executor, lambda: False, 0.2)
    now = node.get_clock().now().nanoseconds
    # the node's clock is the bag's time, not the wall clock
    assert start <= now <= start + int(2.5e9)
    assert abs(now - time.time_ns()) > 10**9


def test_qos_from_offered_defaults_to_reliable():
    q = qos_from_offered([])
    assert q.reliability == ReliabilityPolicy.RELIABLE


def test_recorder_writes_what_it_hears(tmp_path, ros_context, executor, spin):
    from std_msgs.msg import String

    rec = TopicRecorder(tmp_path / "rec", {"/chatter": "std_msgs/msg/String"},
                        context=ros_context)
    io = Node("rec_test_io", context=ros_context)
    pub = io.create_publisher(String, "/chatter", 10)
    executor.add_node(rec)
    executor.add_node(io)
    assert spin(executor, lambda: pub.get_subscription_count() > 0, 5)
    for k in range(10):
        pub.publish(String(data=f"m{k}"))
        spin(executor, lambda: False, 0.02)
    assert spin(executor, lambda: rec.recorder.counts["/chatter"] >= 10, 5)
    counts = rec.close()
    rec.destroy_node()
    assert counts == {"/chatter": 10}
    with open_bag(tmp_path / "rec") as bag:
        assert [m.data for _, _, _, m in bag.messages(["/chatter"])] == [f"m{k}"
                                                                          for k in range(10)]


def test_start_line_names_every_published_topic_and_type(small_bag, ros_context):
    from diver_follow.tools.replay import start_line

    player = BagPlayer(small_bag, context=ros_context)
    try:
        line = start_line(player)
        assert "/camera/image_raw/compressed (CompressedImage)" in line
        assert "/clock (Clock)" in line and "--decompress" in line
    finally:
        player.close()
        player.destroy_node()
    player = BagPlayer(small_bag, decompress=True, context=ros_context)
    try:
        line = start_line(player)
        assert "/camera/image_raw (Image)" in line and "--decompress" not in line
    finally:
        player.close()
        player.destroy_node()


def test_play_stops_quietly_when_the_context_goes_down(small_bag, ros_context):
    import rclpy

    player = BagPlayer(small_bag, rate=1.0, context=ros_context)
    th = _play_in_thread(player)
    time.sleep(0.5)
    rclpy.try_shutdown(context=ros_context)   # what a signal does to rclpy's context
    th.join(5)
    assert not th.is_alive() and player.stop_event.is_set()
    assert 0 < player.stats.published["/camera/image_raw/compressed"] < 20
    player.close()


@pytest.mark.system
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_ctrl_c_on_replay_exits_0_with_its_summary(sig):
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    proc = subprocess.Popen([sys.executable, "-m", "diver_follow.tools.cli", "replay",
                             str(root / "bags" / "pool")], cwd=root, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=dict(os.environ, PYTHONPATH=str(root)))
    first = proc.stdout.readline()
    assert first.startswith("replaying"), first
    time.sleep(1.5)
    proc.send_signal(getattr(signal, sig))
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, (out, err)
    assert "messages" in out and "stopped by signal" in out
    assert "Traceback" not in err and "RCLError" not in err, err


@pytest.mark.parametrize("start", [1e6, -1.0, float("nan"), float("inf")])
def test_a_start_beyond_the_bag_is_refused(small_bag, ros_context, start):
    """``--start`` past the bag's end (or negative, NaN, inf) is refused with the bag's
    length: it once published nothing with status 0, and with --loop spun for ever."""
    from diver_follow.bags import BagError

    with pytest.raises(BagError, match="the bag is .* s long"):
        BagPlayer(small_bag, start=start, loop=True, context=ros_context)
    p = BagPlayer(small_bag, start=0.0, context=ros_context)   # the start of a bag is fine
    p.close()
    p.destroy_node()
