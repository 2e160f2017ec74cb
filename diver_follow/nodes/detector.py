"""Node ``detector``: camera frames in, directional Fourier spectra out.

Subscribes ``image`` (sensor_msgs/Image, sensor-data QoS) or, with ``input: compressed``,
``image/compressed`` (sensor_msgs/CompressedImage). Each frame runs the pure detector core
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
``frames_rejected_malformed`` without touching the detector's window; a bigger jump back
(a bag loop) restarts the window. Warnings about skipped frames are throttled.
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
from diver_follow.spectra import (DETECTOR_PARAMS, DetectorConfig, DirectionalDetector,
                                  load_reference)


# A frame at most this much older than the previous one is late (dropped and counted as
# rejected); a bigger jump back is a new timeline (a bag loop) and restarts the window.
OUT_OF_ORDER_S = 1.0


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
        self.rejected = 0
        self.proc_ms = collections.deque(maxlen=200)  # frame decode + core + publish
        self.core_ms = collections.deque(maxlen=200)  # the detector core alone
        self.last_status = "waiting for frames"
        self._said_status = None
        self._source = None  # (encoding, width, height) of the current stream
        self._last_stamp = None  # stamp of the last frame given to the core
        if ncfg.input == "compressed":
            self.sub = self.create_subscription(CompressedImage, "image/compressed",
                                                self._on_frame, CAMERA_QOS)
        else:
            self.sub = self.create_subscription(Image, "image", self._on_frame, CAMERA_QOS)
        self.pub = self.create_publisher(PointCloud2, "diver/spectra", STREAM_QOS)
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
        if "queue_depth" in changed:
            with self._cv:
                self._queue = collections.deque(self._queue, maxlen=cfg.queue_depth)
        if "reference_file" in changed:
            path = cfg.reference_file or str(default_reference_file())
            ref = load_reference(path)  # raises ValueError/OSError -> change rejected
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
            self.get_logger().error(f"frame skipped: unexpected error {exc!r}",
                                    throttle_duration_sec=2.0)

    def process(self, msg):
        """Decode one frame, run the core, publish. Returns the result (or None)."""
        t0 = time.perf_counter()
        try:
            lum = im.luminance_of(msg)
        except im.ImageFormatError as exc:
            return self._reject(str(exc))
        source = (getattr(msg, "encoding", getattr(msg, "format", "")),
                  lum.shape[1], lum.shape[0])
        if not 0 <= int(msg.header.stamp.nanosec) < 1_000_000_000:
            return self._reject(f"header.stamp.nanosec: {msg.header.stamp.nanosec} is not "
                                "below 1e9")
        stamp = wire.stamp_to_sec(msg.header.stamp)
        last = self._last_stamp
        if last is not None and last - OUT_OF_ORDER_S <= stamp < last:
            # A late frame (a bigger jump back is a bag loop: the core restarts on it).
            return self._reject(f"header.stamp: {stamp:.3f} s is {last - stamp:.3f} s older "
                                "than the last frame (out of order)")
        with self._lock:
            if self._source is not None and source != self._source:
                self.get_logger().info(f"stream changed {self._source} -> {source}: reset",
                                       throttle_duration_sec=2.0)
                self.detector.reset()
            self._source = source
            self._last_stamp = stamp
            tc = time.perf_counter()
            result = self.detector.process(lum, stamp)
            core_ms = (time.perf_counter() - tc) * 1e3
        if result is None:
            self._say_status("bootstrapping: filling the first window")
            return None
        self._say_status(result.status)
        out = wire.encode_spectra(result, msg.header)
        self.pub.publish(out)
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
            "processing_ms_median": f"{float(np.median(ms)):.3f}",
            "processing_ms_max": f"{float(ms.max()):.3f}",
            "core_ms_median": f"{float(np.median(core)):.3f}",
            "queue_depth": self.node_params.config.queue_depth,
        }))

    def destroy_node(self):
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if self._worker.is_alive():
            self._worker.join(timeout=5.0)
        return super().destroy_node()


def main(args=None):
    return run_node(DetectorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
