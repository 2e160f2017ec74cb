"""Bag replay and recording over rclpy, through rosbags (there is no ``ros2 bag`` here).

``BagPlayer`` publishes a bag's topics with their recorded QoS and timing (rate factor,
start offset, loop) and ``/clock`` (so nodes with ``use_sim_time`` run on bag time).
Messages go out as the recorded CDR bytes (no deserialisation), except that with
``decompress`` a ``CompressedImage`` topic is also published as ``sensor_msgs/Image``
(bgr8) on the topic without ``/compressed``, the shape of a live camera.

``replay_main`` (``diver-follow replay``) says in its start line every topic it publishes,
with its type, and stops cleanly on Ctrl-C or SIGTERM: exit status 0 and the summary.

``TopicRecorder`` subscribes to topics (raw CDR) and writes them to an MCAP bag; counts
are reported at the end, and the bag is closed cleanly on Ctrl-C.
"""

from __future__ import annotations

import importlib
import math
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image

from diver_follow import image as im
from diver_follow.bags import BagError, BagRecorder, open_bag
from diver_follow.nodes.common import header_at
from diver_follow.stamps import ns_to_stamp, stamp_to_sec


def msg_class(msgtype: str):
    """'sensor_msgs/msg/Image' -> the rclpy class (ImportError with the name if absent)."""
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def qos_from_offered(profiles) -> QoSProfile:
    """The first of a bag topic's offered QoS profiles (rosbags ``Qos``) for rclpy.

    A topic without recorded QoS gets the reliable default, as ``ros2 bag play`` does.
    """
    if not profiles:
        return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    q = profiles[0]
    best_effort = getattr(q.reliability, "name", str(q.reliability)).upper() == "BEST_EFFORT"
    latched = getattr(q.durability, "name", str(q.durability)).upper() == "TRANSIENT_LOCAL"
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(int(q.depth or 10), 1),
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


@dataclass
class PlayStats:
    """Messages published per topic, loops played, wall and bag seconds."""
    published: dict
    loops: int = 0
    wall_s: float = 0.0
    bag_s: float = 0.0


class BagPlayer(Node):
    """Publishes a bag. ``play()`` blocks (call it from a thread to spin other nodes)."""

    def __init__(self, bag: str | Path, rate: float = 1.0, start: float = 0.0,
                 loop: bool = False, clock: bool = True, topics=None, decompress=False,
                 on_image_sent=None, **kwargs):
        super().__init__("bag_player", **kwargs)
        self.on_image_sent = on_image_sent  # on_image_sent(image_msg) after each decompressed
        if not rate > 0:
            raise BagError(f"--rate must be positive, got {rate}")
        self.bag = Path(bag)
        self.rate, self.start, self.loop = float(rate), float(start), bool(loop)
        self.decompress = decompress
        self.stop_event = threading.Event()
        self.reader = open_bag(self.bag)
        length = self.reader.duration_ns * 1e-9
        if not (math.isfinite(self.start) and 0.0 <= self.start and
                (self.start == 0.0 or self.start < length)):
            self.reader.close()
            raise BagError(f"--start {start} s: the bag is {length:.3f} s long (need 0 <= "
                           "start < its length; nothing would be played, and with --loop "
                           "for ever)")
        wanted = [t for t in self.reader.topics if topics is None or t in topics]
        if not wanted:
            raise BagError(f"{self.bag}: none of the topics {topics} is in the bag "
                           f"({self.reader.describe_topics()})")
        self.topics = wanted
        self.pubs = {}
        self.raw_pubs = {}
        for topic in wanted:
            msgtype = self.reader.topics[topic]
            try:
                cls = msg_class(msgtype)
            except (ImportError, AttributeError):
                raise BagError(f"{topic}: message type {msgtype} is not installed") from None
            self.pubs[topic] = self.create_publisher(cls, topic,
                                                     qos_from_offered(self.reader.qos(topic)))
            if decompress and msgtype == "sensor_msgs/msg/CompressedImage":
                raw_topic = topic[: -len("/compressed")] if topic.endswith(
                    "/compressed") else topic + "/raw"
                self.raw_pubs[topic] = self.create_publisher(Image, raw_topic,
                                                             qos_profile_sensor_data)
        self.clock_pub = None
        if clock:
            self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.stats = PlayStats(published={t: 0 for t in wanted})

    def close(self):
        self.reader.close()

    def published(self) -> list[tuple[str, str]]:
        """(topic, message type) of everything ``play`` publishes, /clock included."""
        out = [(t, self.reader.topics[t]) for t in self.topics]
        out += [(p.topic_name, "sensor_msgs/msg/Image") for p in self.raw_pubs.values()]
        if self.clock_pub is not None:
            out.append(("/clock", "rosgraph_msgs/msg/Clock"))
        return out

    def _live(self) -> bool:
        """False (and stop) once the context is shut down: nothing more can be sent."""
        if not self.context.ok():
            self.stop_event.set()
        return not self.stop_event.is_set()

    def _publish_clock(self, t_ns: int):
        if self.clock_pub is None:
            return
        sec, nanosec = ns_to_stamp(t_ns)
        self.clock_pub.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))

    def play(self) -> PlayStats:
        t_wall0 = time.monotonic()
        while True:
            self._play_once()
            if not self.loop or self.stop_event.is_set():
                break
            self.stats.loops += 1
        self.stats.wall_s = time.monotonic() - t_wall0
        return self.stats

    def _play_once(self):
        r = self.reader
        t_first = r.start_ns + int(self.start * 1e9)
        wall0 = time.monotonic()
        last_t = t_first
        for topic, msgtype, t_ns, raw in r.raw(self.topics):
            if self.stop_event.is_set():
                return
            if t_ns < t_first:
                continue
            due = wall0 + (t_ns - t_first) * 1e-9 / self.rate
            while True:
                delay = due - time.monotonic()
                if delay <= 0 or self.stop_event.is_set():
                    break
                time.sleep(min(delay, 0.05))
            if not self._live():
                return
            try:
                self._publish_clock(t_ns)
                self.pubs[topic].publish(bytes(raw))
                self.stats.published[topic] += 1
                if topic in self.raw_pubs:
                    self._publish_decompressed(topic, msgtype, raw)
            except RuntimeError:  # RCLError: the context went down under the publish
                if self._live():
                    raise
                return
            last_t = t_ns
        self.stats.bag_s += (last_t - t_first) * 1e-9

    def _publish_decompressed(self, topic, msgtype, raw):
        msg = self.reader.typestore.deserialize_cdr(bytes(raw), msgtype)
        try:
            bgr = im.compressed_to_numpy(msg)
        except im.ImageFormatError as exc:
            self.get_logger().warning(f"{topic}: frame not decoded: {exc}",
                                      throttle_duration_sec=2.0)
            return
        h = msg.header
        header = header_at(stamp_to_sec(h.stamp), h.frame_id)
        out = im.numpy_to_image(bgr, "bgr8", header=header)
        self.raw_pubs[topic].publish(out)
        if self.on_image_sent is not None:
            self.on_image_sent(out)


class TopicRecorder(Node):
    """Records topics (raw CDR) into an MCAP bag via ``bags.BagRecorder``."""

    def __init__(self, out: str | Path, topics: dict[str, str], qos=None, on_message=None,
                 **kwargs):
        super().__init__("bag_recorder", **kwargs)
        self.on_message = on_message  # called as on_message(topic, cdr_bytes) after writing
        self.recorder = BagRecorder(out, topics)
        self.lock = threading.Lock()
        self.subs = []
        self.closed = False
        for topic, msgtype in topics.items():
            cls = msg_class(msgtype)
            self.subs.append(self.create_subscription(
                cls, topic, self._cb(topic), qos or qos_profile_sensor_data, raw=True))

    def _cb(self, topic):
        def on_msg(data: bytes):
            t = self.get_clock().now().nanoseconds
            with self.lock:
                if not self.closed:
                    self.recorder.write_raw(topic, t, data)
            if self.on_message is not None:
                self.on_message(topic, data)
        return on_msg

    def close(self) -> dict:
        with self.lock:
            if self.closed:
                return self.counts
            self.closed = True
            self.counts = self.recorder.close()
        return self.counts


def start_line(player: BagPlayer) -> str:
    """What ``diver-follow replay`` prints first: the bag, the rate, every topic it
    publishes with its type, and a hint when a camera goes out compressed only."""
    pubs = player.published()
    line = (f"replaying {player.bag} at x{player.rate:g}, publishing: "
            + ", ".join(f"{t} ({ty.split('/')[-1]})" for t, ty in pubs))
    if (any(ty == "sensor_msgs/msg/CompressedImage" for _, ty in pubs)
            and not any(ty == "sensor_msgs/msg/Image" for _, ty in pubs)):
        line += ("\n  (camera frames go out compressed only: a detector needs "
                 "input: compressed, or replay with --decompress for sensor_msgs/Image)")
    return line


def replay_main(a) -> int:
    # Ctrl-C and SIGTERM only stop the player; the context stays valid until the end, so
    # no publish can fail on a context a signal shut down.
    """``diver-follow replay``: play ``a.bag`` until it ends or Ctrl-C/SIGTERM; prints the
    start line and the summary; 0 on a clean stop."""
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    player = None
    try:
        player = BagPlayer(a.bag, rate=a.rate, start=a.start, loop=a.loop,
                           clock=not a.no_clock, topics=a.topics, decompress=a.decompress)
        print(start_line(player), flush=True)
        stop = player.stop_event
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        stats = player.play()
        for topic, n in stats.published.items():
            print(f"  {topic}: {n} messages")
        if stop.is_set():
            print("stopped by signal")
        return 0
    finally:
        if player is not None:
            player.close()
            player.destroy_node()
        rclpy.try_shutdown()


def record_main(a) -> int:
    """``diver-follow record``: record ``a.topics`` to the MCAP bag ``a.out`` until
    Ctrl-C or ``a.duration`` s; prints the counts; 0 on a clean stop."""
    rclpy.init()
    probe = rclpy.create_node("bag_recorder_probe")
    types: dict[str, str] = {}
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and len(types) < len(a.topics):
        for name, tys in probe.get_topic_names_and_types():
            if name in a.topics and tys:
                types[name] = tys[0]
        time.sleep(0.1)
    probe.destroy_node()
    missing = [t for t in a.topics if t not in types]
    if missing:
        rclpy.try_shutdown()
        raise BagError(f"no publisher found for {', '.join(missing)} within 5 s (the recorder "
                       "needs the message type)")
    rec = TopicRecorder(a.out, types)
    ex = SingleThreadedExecutor()
    ex.add_node(rec)
    print(f"recording {', '.join(types)} to {a.out} (Ctrl-C to stop)")
    t0 = time.monotonic()
    try:
        while rclpy.ok() and (a.duration is None or time.monotonic() - t0 < a.duration):
            ex.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        counts = rec.close()
        rec.destroy_node()
        rclpy.try_shutdown()
    for t, n in counts.items():
        print(f"  {t}: {n} messages")
    print(f"bag closed: {a.out}")
    return 0
