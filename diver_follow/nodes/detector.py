"""Node ``detector``: camera frames in, directional Fourier spectra out.

Subscribes ``image`` (sensor_msgs/Image, sensor-data QoS) or, with ``input: compressed``,
``<resolved image topic>/compressed`` (sensor_msgs/CompressedImage), as image_transport
does: ``-r image:=/camera/image_raw`` gives ``/camera/image_raw/compressed`` (a remapping of
``image/compressed`` itself wins). A camera topic without any publisher after
``NO_PUBLISHER_WARN_S`` is warned about (throttled), with the other input's topic when that
one has a publisher. Each frame runs the pure detector core
and is published on ``diver/spectra`` (PointCloud2, layout in ``diver_follow.wire``) with
the source frame's header, optionally ``diver/debug_image``; ``/diagnostics`` once a
second.

Where a frame runs: when the detector is idle, at once in the subscription callback (no
hand-off to another thread: that costs a thread wake-up and GIL contention per frame).
When it is busy, the callback only queues the frame in a bounded deque (``queue_depth``;
when full the OLDEST queued frame is dropped and counted) for the worker thread. After a
frame processed in the callback, the frames that arrived meanwhile are taken from the DDS
reader into that deque at once, so a slow frame never leaves a backlog behind it either.

A malformed frame (any field that does not add up, an impossible ``nanosec``, or a stamp
up to ``OUT_OF_ORDER_S`` older than the previous frame's) is skipped and counted in
``frames_rejected_malformed`` without touching the detector's window. A frame of another
stream (encoding, width, height) or whose stamp jumps (more than the window forward, more
than ``OUT_OF_ORDER_S`` back) is adopted only once ``ADOPT_FRAMES`` such frames in a row
agree (``StreamGate``); until then each is skipped and counted in
``frames_rejected_unadopted``, so a lone odd frame never restarts the window, and a bag
loop or a new camera mode restarts it after ``ADOPT_FRAMES`` frames. A frame stamped like
the one before it (sent again) is skipped and counted in
``frames_rejected_duplicate_stamp``. A result holding a
non-finite number is never published (counted in ``results_dropped_non_finite``).
Warnings about skipped frames are throttled. After the context is shut down (a signal), a
failing publish ends the frame silently: a stop is not an error.
"""

from __future__ import annotations

import collections
import threading
import time
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage, Image, PointCloud2

from diver_follow import image as im
from diver_follow import wire
from diver_follow.nodes.common import (CAMERA_QOS, STREAM_QOS, RateMeter, diagnostic,
                                       run_node)
from diver_follow.config_tables import DETECTOR_NODE_PARAMS, DetectorNodeConfig
from diver_follow.params import ParamBinding, warn_unknown_parameters
from diver_follow.pipeline import default_reference_file
from diver_follow.detector import (DETECTOR_PARAMS, MIN_SIDE, DetectorConfig,
                                  DirectionalDetector, load_reference)


# A frame at most this much older than the previous one is late (dropped and counted as
# rejected); a bigger jump back is a new timeline (a bag loop), adopted once it persists.
OUT_OF_ORDER_S = 1.0
# Frames in a row a new stream or time base needs before it replaces the current one.
ADOPT_FRAMES = 5
# New streams followed at once (the oldest is forgotten beyond this).
MAX_CANDIDATES = 4
# Seconds without any publisher on the camera topic before the node warns.
NO_PUBLISHER_WARN_S = 3.0
# Result fields that go on the wire as floats: every one must be finite.
_FLOAT_FIELDS = ("centre", "score", "start", "end", "velocity", "band_energy", "ratio",
                 "similarity", "kick_hz", "amplitude", "freqs")


class StreamGate:
    """Decides which frames reach the detector core; pure Python, O(MAX_CANDIDATES) memory.

    The adopted stream is a source key (encoding, width, height) and the stamp of its
    last frame. ``admit(source, stamp, max_gap_s)`` returns ``(verdict, reason)``:

    - ``"start"``: the first frame ever: its stream is adopted at once (nothing to keep);
    - ``"accept"``: the adopted source, stamp in ``[last, last + max_gap_s]``;
    - ``"late"``: the adopted source, stamp up to ``OUT_OF_ORDER_S`` s before ``last``;
    - ``"adopt"``: the ``adopt_frames``-th candidate frame in a row of one source, stamps
      rising by at most ``max_gap_s`` each, no accepted frame in between: it becomes the
      adopted stream; the caller restarts its window;
    - ``"candidate"``: any other frame (another source, or a stamp jump): not used.
    """

    def __init__(self, adopt_frames: int = ADOPT_FRAMES):
        self.adopt_frames = int(adopt_frames)
        self.source = None
        self.last: float | None = None
        self._cand: dict = {}   # source -> [frames in a row, last stamp]

    def admit(self, source, stamp: float, max_gap_s: float) -> tuple[str, str]:
        if self.source is None:
            self._adopt(source, stamp)
            return "start", ""
        if source == self.source:
            d = stamp - self.last
            if 0.0 <= d <= max_gap_s:
                self.last = stamp
                self._cand.clear()
                return "accept", ""
            if -OUT_OF_ORDER_S <= d < 0.0:
                return "late", (f"header.stamp: {stamp:.3f} s is {-d:.3f} s older than the "
                                "last frame (out of order)")
            why = (f"header.stamp: {stamp:.3f} s jumps {d:+.3f} s from the last frame "
                   f"(beyond -{OUT_OF_ORDER_S:g} s .. +{max_gap_s:g} s)")
        else:
            why = f"stream {source} differs from the current {self.source}"
        c = self._cand.pop(source, None)
        if c is not None and 0.0 < stamp - c[1] <= max_gap_s:
            c = [c[0] + 1, stamp]
        else:
            c = [1, stamp]
        if c[0] >= self.adopt_frames:
            old = (self.source, self.last)
            self._adopt(source, stamp)
            return "adopt", (f"{why}; adopted after {self.adopt_frames} frames in a row "
                             f"(was {old[0]} at {old[1]:.3f} s)")
        self._cand[source] = c
        while len(self._cand) > MAX_CANDIDATES:
            self._cand.pop(next(iter(self._cand)))
        return "candidate", (f"{why}: not adopted until {self.adopt_frames} such frames "
                             f"come in a row ({c[0]} so far)")

    def _adopt(self, source, stamp: float) -> None:
        self.source, self.last = source, stamp
        self._cand.clear()


def non_finite_fields(result) -> list[str]:
    """Names of the result's wire float fields holding a NaN or inf (empty: all finite)."""
    bad = [n for n in _FLOAT_FIELDS
           if not np.isfinite(np.asarray(getattr(result, n), np.float64)).all()]
    if not np.isfinite(float(result.frame_rate)):
        bad.append("frame_rate")
    return bad


class DetectorNode(Node):
    def __init__(self, **kwargs):
        super().__init__("detector", **kwargs)
        self.node_params = ParamBinding(self, DETECTOR_NODE_PARAMS, DetectorNodeConfig,
                                        self._on_node_params)
        self.core_params = ParamBinding(self, DETECTOR_PARAMS, DetectorConfig,
                                        self._on_core_params)
        warn_unknown_parameters(self, [DETECTOR_NODE_PARAMS, DETECTOR_PARAMS])
        self._lock = threading.Lock()
        self.detector = DirectionalDetector(self.core_params.config,
                                            reference=self._load_reference())
        ncfg = self.node_params.config
        self._queue: collections.deque = collections.deque(maxlen=ncfg.queue_depth)
        self._cv = threading.Condition()
        self._busy = False  # a frame is being processed (in the callback or the worker)
        self._stop = False
        self.frames_in = RateMeter()
        self.frames_done = 0
        self.frames_inline = 0  # processed in the subscription callback
        self.dropped = 0
        self.rejected = 0       # malformed or late frames
        self.unadopted = 0      # frames of a stream or time base not (yet) adopted
        self.non_finite = 0     # results not published: a non-finite number in them
        self.gate = StreamGate()
        self._t_start = time.monotonic()
        self.proc_ms = collections.deque(maxlen=200)  # frame decode + core + publish
        self.core_ms = collections.deque(maxlen=200)  # the detector core alone
        self.last_status = "waiting for frames"
        self._said_status = None
        if ncfg.input == "compressed":
            self.sub = self.create_subscription(CompressedImage, self._compressed_topic(),
                                                self._on_frame, CAMERA_QOS)
        else:
            self.sub = self.create_subscription(Image, "image", self._on_frame, CAMERA_QOS)
        self.pub = self.create_publisher(PointCloud2, "diver/spectra", STREAM_QOS)
        # (msg, on_executor) callables fed every published spectra message (in-process)
        self.local_sinks: list = []
        self.debug_pub = self.create_publisher(Image, "diver/debug_image", CAMERA_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        self._worker = threading.Thread(target=self._work, name="detector-worker",
                                        daemon=True)
        self._worker.start()
        self.get_logger().info(
            f"detector ready: {self.sub.topic_name} ({ncfg.input}) -> {self.pub.topic_name}, "
            f"{len(self.detector.directions())} directions, window "
            f"{self.core_params.config.window_s:g} s")

    def _compressed_topic(self) -> str:
        """``<resolved image>/compressed``, unless ``image/compressed`` is remapped itself."""
        own = self.resolve_topic_name("image/compressed")
        if own != self.resolve_topic_name("image/compressed", only_expand=True):
            return own
        return self.resolve_topic_name("image") + "/compressed"

    def _check_publishers(self):
        """Warn (throttled) when the camera topic has had no publisher for a while."""
        if (self.frames_in.count or time.monotonic() - self._t_start < NO_PUBLISHER_WARN_S
                or self.count_publishers(self.sub.topic_name) > 0):
            return
        topic = self.sub.topic_name
        raw = self.node_params.config.input != "compressed"
        other = (topic + "/compressed" if raw else
                 topic[: -len("/compressed")] if topic.endswith("/compressed") else None)
        hint = ""
        if other and self.count_publishers(other) > 0:
            hint = (f"; {other} has one: set input: {'compressed' if raw else 'raw'}"
                    + (" (or replay with --decompress)" if raw else ""))
        self.get_logger().warning(
            f"no publisher on {topic} ({'raw' if raw else 'compressed'} input) after "
            f"{time.monotonic() - self._t_start:.0f} s: no frames will come{hint}",
            throttle_duration_sec=10.0)

    # ------------------------------------------------------------------ parameters
    def _load_reference(self):
        path = self.node_params.config.reference_file or str(default_reference_file())
        try:
            return load_reference(path)
        except (OSError, ValueError) as exc:
            self.get_logger().warning(f"reference spectrum {path!r} not loaded ({exc}); the "
                                      "Bhattacharyya score is off until a valid one is set")
            return None

    def _on_node_params(self, cfg, changed):
        # the part that can refuse first, so a refused set leaves the queue as it was
        ref = None
        if "reference_file" in changed:
            path = cfg.reference_file or str(default_reference_file())
            ref = load_reference(path)  # ValueError (bad, missing, unreadable) -> refused
        if "queue_depth" in changed:
            with self._cv:
                # a smaller queue drops its oldest frames: counted like a full queue's
                self.dropped += max(0, len(self._queue) - cfg.queue_depth)
                self._queue = collections.deque(self._queue, maxlen=cfg.queue_depth)
        if ref is not None:
            with self._lock:
                self.detector.set_reference(ref)

    def _on_core_params(self, cfg, changed):
        with self._lock:
            self.detector.set_config(cfg)

    # ------------------------------------------------------------------ input
    def _on_frame(self, msg):
        self.frames_in.tick()
        with self._cv:
            if self._busy or self._queue:
                self._enqueue(msg)
                return
            self._busy = True
        try:
            self.frames_inline += 1
            self._process_safely(msg)
        finally:
            late = self._take_pending()
            with self._cv:
                for m in late:
                    self._enqueue(m)
                self._busy = False
                if self._queue:
                    self._cv.notify()

    def _enqueue(self, msg):
        """Queue a frame for the worker (caller holds ``self._cv``): oldest out when full."""
        if len(self._queue) == self._queue.maxlen:
            self.dropped += 1
        self._queue.append(msg)
        self._cv.notify()

    def _take_pending(self) -> list:
        """Frames waiting in the DDS reader (they arrived during an in-callback frame),
        taken now, oldest first, at most the reader's depth."""
        out = []
        sub = self.sub
        try:
            for _ in range(max(int(CAMERA_QOS.depth), 1)):
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                out.append(taken[0])
                self.frames_in.tick()
        except Exception as exc:  # an rclpy without this take, a destroyed subscription:
            # the executor delivers the rest through the callback as before
            if not self.context.ok():
                return out   # shutting down (a signal): nothing to say
            self.get_logger().warning(f"direct take from the camera reader unavailable "
                                      f"({exc!r}); frames come through the callback",
                                      once=True)
        return out

    def _work(self):
        while True:
            with self._cv:
                while (self._busy or not self._queue) and not self._stop:
                    self._cv.wait(0.5)
                if self._stop:
                    return
                msg = self._queue.popleft()
                self._busy = True
            try:
                self._process_safely(msg)
            finally:
                with self._cv:
                    self._busy = False

    def _process_safely(self, msg):
        try:
            self.process(msg)
        except Exception as exc:  # never let one frame take the node down
            if not self.context.ok():
                return  # shutting down (a signal): the publisher's context is gone
            self.get_logger().error(f"frame skipped: unexpected error {exc!r}",
                                    throttle_duration_sec=2.0)

    def process(self, msg):
        """Decode one frame, run the core, publish. Returns the result (or None)."""
        t0 = time.perf_counter()
        try:
            lum = im.luminance_of(msg)
        except im.ImageFormatError as exc:
            return self._reject(str(exc))
        if min(lum.shape[:2]) < MIN_SIDE:
            return self._reject(f"a {lum.shape[1]}x{lum.shape[0]} frame: the detector needs "
                                f"at least {MIN_SIDE}x{MIN_SIDE}")
        source = (getattr(msg, "encoding", getattr(msg, "format", "")),
                  lum.shape[1], lum.shape[0])
        if not 0 <= int(msg.header.stamp.nanosec) < 1_000_000_000:
            return self._reject(f"header.stamp.nanosec: {msg.header.stamp.nanosec} is not "
                                "below 1e9")
        stamp = wire.stamp_to_sec(msg.header.stamp)
        with self._lock:
            verdict, why = self.gate.admit(source, stamp, self.detector.cfg.window_s)
            if verdict == "late":
                return self._reject(why)
            if verdict == "candidate":
                self.unadopted += 1
                self.get_logger().warning(f"frame skipped ({self.unadopted} so far): {why}",
                                          throttle_duration_sec=2.0)
                return None
            if verdict == "adopt":
                self.get_logger().info(f"window restarted: {why}",
                                       throttle_duration_sec=2.0)
                self.detector.reset()
            tc = time.perf_counter()
            dups = self.detector.duplicate_frames
            result = self.detector.process(lum, stamp)
            core_ms = (time.perf_counter() - tc) * 1e3
            duplicate = self.detector.duplicate_frames > dups
        if duplicate:
            self.get_logger().warning(
                f"frame skipped ({self.detector.duplicate_frames} so far): stamped "
                f"{stamp:.6f} s like the frame before it (sent again?)",
                throttle_duration_sec=2.0)
            return None
        if result is None:
            self._say_status("bootstrapping: filling the first window")
            return None
        bad = non_finite_fields(result)
        if bad:
            self.non_finite += 1
            self.get_logger().error(
                f"result not published ({self.non_finite} so far): non-finite numbers in "
                f"{', '.join(bad)} at stamp {stamp:.3f} s", throttle_duration_sec=2.0)
            return None
        self._say_status(result.status)
        out = wire.encode_spectra(result, msg.header)
        self.pub.publish(out)
        for sink in self.local_sinks:       # the follower's tracker, without DDS
            sink(out, threading.current_thread() is not self._worker)
        self.frames_done += 1
        self.proc_ms.append((time.perf_counter() - t0) * 1e3)
        self.core_ms.append(core_ms)
        if self.node_params.config.publish_debug_image:
            self._publish_debug(msg, result)
        return result

    def _reject(self, reason: str):
        self.rejected += 1
        self.get_logger().warning(f"bad frame skipped ({self.rejected} so far): {reason}",
                                  throttle_duration_sec=2.0)
        return None

    def _say_status(self, status: str):
        self.last_status = status
        if status != self._said_status:
            if status == "ok":
                self.get_logger().info("detector status: ok")
            else:
                self.get_logger().warning(f"detector status: {status}")
            self._said_status = status

    def _publish_debug(self, msg, result):
        from diver_follow.draw import draw_spectra

        try:
            bgr = (im.compressed_to_numpy(msg) if isinstance(msg, CompressedImage)
                   else im.to_bgr(msg))
        except im.ImageFormatError:
            return
        canvas = draw_spectra(np.ascontiguousarray(bgr).copy(), result)
        self.debug_pub.publish(im.numpy_to_image(canvas, "bgr8", header=msg.header))

    def _publish_diagnostics(self):
        self._check_publishers()
        ms = np.asarray(self.proc_ms) if self.proc_ms else np.zeros(1)
        core = np.asarray(self.core_ms) if self.core_ms else np.zeros(1)
        ok = self.last_status == "ok"
        level = DiagnosticStatus.OK if ok else DiagnosticStatus.WARN
        self.diag_pub.publish(diagnostic(self, "detector", level, self.last_status, {
            "input_rate_hz": f"{self.frames_in.rate():.2f}",
            "frames_processed": self.frames_done,
            "frames_processed_in_callback": self.frames_inline,
            "frames_dropped_queue_full": self.dropped,
            "frames_rejected_malformed": self.rejected,
            "frames_rejected_unadopted": self.unadopted,
            "frames_rejected_duplicate_stamp": self.detector.duplicate_frames,
            "results_dropped_non_finite": self.non_finite,
            "processing_ms_median": f"{float(np.median(ms)):.3f}",
            "processing_ms_max": f"{float(ms.max()):.3f}",
            "core_ms_median": f"{float(np.median(core)):.3f}",
            "queue_depth": self.node_params.config.queue_depth,
        }))

    def stop_work(self, timeout: float = 5.0) -> None:
        """Stop the worker thread and wait for it (it ends after the frame in hand, if
        any); queued frames are dropped. Idempotent; ``run_nodes`` calls it before the
        node leaves the executor, ``destroy_node`` too."""
        with self._cv:
            self._stop = True
            self._queue.clear()
            self._cv.notify_all()
        if self._worker.is_alive() and self._worker is not threading.current_thread():
            self._worker.join(timeout=timeout)

    def destroy_node(self):
        self.stop_work()
        return super().destroy_node()


def main(args=None):
    return run_node(DetectorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
