"""The detector node's input gate (issue 17): hostile but decodable frames.

Float and 16-bit frames full of NaN, inf and extreme values never put a non-finite number
on ``diver/spectra``; a lone frame of another stream or with an outlier stamp never
restarts the window; a new stream is adopted only after it persists; mixed resolutions do
not grow memory. The frames go through ``DetectorNode.process`` on a real in-process node.
"""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

pytest.importorskip("rclpy")

from diver_follow import image as im  # noqa: E402
from diver_follow import wire  # noqa: E402
from diver_follow.nodes import detector as detector_node  # noqa: E402
from diver_follow.nodes.common import header_at  # noqa: E402
from diver_follow.nodes.detector import ADOPT_FRAMES, DetectorNode, StreamGate  # noqa: E402

from test_fuzz import FPS, T0, H, W, blob_frame, capture, good_image  # noqa: E402


def published_floats(msg) -> np.ndarray:
    """Every float32 word of a spectra message (the int columns direction/rank left out)."""
    n_bins = [f.count for f in msg.fields if f.name == "amplitude"][0]
    rec = np.frombuffer(bytes(msg.data), wire._dtype(n_bins))
    cols = [n for n in rec.dtype.names if n not in ("direction", "rank")]
    return np.concatenate([np.asarray(rec[c], np.float64).reshape(len(rec), -1)
                           for c in cols], axis=1)


def hostile(k: int, encoding: str) -> np.ndarray:
    """The kicking blob with NaN, +-inf and extreme values sprinkled over it."""
    rng = np.random.default_rng(1000 + k)
    base = blob_frame(k).astype(np.float64)
    if encoding in ("16UC1", "mono16"):
        img = base * 256.0
        pick = rng.random((H, W))
        img[pick < 0.05] = 65535
        img[(pick >= 0.05) & (pick < 0.1)] = 0
        return img.astype(np.uint16)
    f = base.astype(np.float32)
    pick = rng.random((H, W))
    f[pick < 0.03] = np.nan
    f[(pick >= 0.03) & (pick < 0.05)] = np.inf
    f[(pick >= 0.05) & (pick < 0.07)] = -np.inf
    f[(pick >= 0.07) & (pick < 0.1)] = 3e38
    f[(pick >= 0.1) & (pick < 0.12)] = -3e38
    if k % 9 == 0:
        f[:] = np.nan          # now and then a frame with nothing finite in it
    return f


@pytest.mark.parametrize("encoding", ["32FC1", "16UC1"])
def test_fuzz_float_and_16bit_frames_publish_only_finite_numbers(ros_context, encoding):
    det = DetectorNode(context=ros_context)
    try:
        sent = capture(det.pub)
        for k in range(80):
            msg = im.numpy_to_image(hostile(k, encoding), encoding,
                                    header=header_at(T0 + k / FPS, "cam"))
            det.process(msg)
        assert len(sent) >= 40, (len(sent), det.non_finite, det.rejected)
        for m in sent:
            assert np.isfinite(published_floats(m)).all()
        assert det.non_finite == 0, "the luminance step alone keeps the core finite"
    finally:
        det.destroy_node()


def test_a_result_with_a_non_finite_number_is_dropped_and_counted(ros_context):
    det = DetectorNode(context=ros_context)
    try:
        sent = capture(det.pub)
        real = det.detector.process

        def poisoned(lum, stamp):
            r = real(lum, stamp)
            if r is not None and len(sent) >= 3:
                r.similarity = np.array(r.similarity, np.float32)
                r.similarity[0] = np.nan
            return r
        det.detector.process = poisoned
        for k in range(40):
            det.process(good_image(k))
        assert len(sent) == 3 and det.non_finite > 10
        assert all(np.isfinite(published_floats(m)).all() for m in sent)
    finally:
        det.destroy_node()


def odd_frame(k: int, kind: int):
    """A decodable frame that is not the good stream: other encoding, size or stamp."""
    t = T0 + k / FPS + 0.05
    if kind == 0:
        return im.numpy_to_image(np.dstack([blob_frame(k)] * 3), "bgr8",
                                 header=header_at(t, "cam"))
    if kind == 1:
        return im.numpy_to_image(blob_frame(k)[:80, :100].copy(), "mono8",
                                 header=header_at(t, "cam"))
    if kind == 2:
        return im.numpy_to_image(blob_frame(k), "mono8", header=header_at(t + 1e8, "cam"))
    return im.numpy_to_image(blob_frame(k), "mono8", header=header_at(t - 5e3, "cam"))


def stream(ctx, n: int, interleave: bool):
    det = DetectorNode(context=ctx)
    try:
        sent = capture(det.pub)
        for k in range(n):
            det.process(good_image(k))
            if interleave and k >= 3:
                det.process(odd_frame(k, k % 4))
        return ({round(wire.stamp_to_sec(m.header.stamp), 6): bytes(m.data) for m in sent},
                det.unadopted)
    finally:
        det.destroy_node()


def test_one_odd_frame_per_good_frame_never_blinds_the_detector(ros_context):
    clean, unadopted0 = stream(ros_context, 80, False)
    assert len(clean) > 40 and unadopted0 == 0
    mixed, unadopted = stream(ros_context, 80, True)
    assert unadopted == 80 - 3, "every odd frame is skipped and counted"
    assert mixed == clean, "odd frames changed or stopped the good stream's spectra"


def test_a_frame_sent_again_is_skipped_and_counted(ros_context):
    """Every good frame followed by a copy of itself (the same stamp): the spectra equal
    a clean run's, and every copy is counted in frames_rejected_duplicate_stamp (they
    once vanished without a trace and the status fell back to "bootstrapping")."""
    clean, _ = stream(ros_context, 60, False)
    det = DetectorNode(context=ros_context)
    try:
        sent = capture(det.pub)
        statuses = []
        for k in range(60):
            det.process(good_image(k))
            det.process(good_image(k))
            statuses.append(det.last_status)
        got = {round(wire.stamp_to_sec(m.header.stamp), 6): bytes(m.data) for m in sent}
        assert got == clean
        assert det.detector.duplicate_frames == 60
        assert statuses[-1] != "bootstrapping: filling the first window"
    finally:
        det.destroy_node()


def test_a_sustained_new_stream_or_time_base_is_adopted_after_it_persists(ros_context):
    det = DetectorNode(context=ros_context)
    try:
        sent = capture(det.pub)
        for k in range(40):
            det.process(good_image(k))
        n0 = len(sent)
        assert n0 > 10
        # a bag loop: the stamps jump back 4 s and stay there
        for k in range(40):
            msg = im.numpy_to_image(blob_frame(k), "mono8",
                                    header=header_at(T0 + k / FPS, "cam"))
            det.process(msg)
        assert det.unadopted == ADOPT_FRAMES - 1
        again = [wire.stamp_to_sec(m.header.stamp) for m in sent[n0:]]
        window = det.core_params.config.window_s
        assert again and min(again) >= T0 + (ADOPT_FRAMES - 1) / FPS + window - 2 / FPS
    finally:
        det.destroy_node()


def test_gate_rules():
    g = StreamGate(adopt_frames=3)
    a, b = ("mono8", 160, 120), ("bgr8", 160, 120)
    assert g.admit(a, 10.0, 2.0)[0] == "start"
    assert g.admit(a, 10.1, 2.0)[0] == "accept"
    assert g.admit(a, 10.1, 2.0)[0] == "accept"        # a repeat: the core drops it
    assert g.admit(a, 9.5, 2.0)[0] == "late"
    assert g.admit(a, 1e8, 2.0)[0] == "candidate"      # a lone far-future stamp
    assert g.admit(a, 10.2, 2.0)[0] == "accept" and g.last == 10.2
    # a new stream needs 3 in a row; a frame of the current one in between starts over
    assert [g.admit(b, 10.3 + 0.1 * i, 2.0)[0] for i in range(2)] == ["candidate"] * 2
    assert g.admit(a, 10.4, 2.0)[0] == "accept"
    assert [g.admit(b, 10.5 + 0.1 * i, 2.0)[0] for i in range(3)] == [
        "candidate", "candidate", "adopt"]
    assert g.source == b
    # candidates whose stamps do not follow each other never add up
    assert all(g.admit(a, 50.0 + 10 * i, 2.0)[0] == "candidate" for i in range(10))


def test_many_sizes_keep_the_candidates_and_memory_bounded(ros_context, monkeypatch):
    builds = []
    real_build = detector_node.DirectionalDetector.reset
    det = DetectorNode(context=ros_context)
    try:
        def counting_reset(self=det.detector):
            builds.append(1)
            return real_build(self)
        monkeypatch.setattr(det.detector, "reset", counting_reset)
        rng = np.random.default_rng(5)

        def hostile_round(k0: int, n: int):
            for k in range(k0, k0 + n):
                det.process(good_image(k))
                w, h = 16 + 8 * (k % 29), 16 + 4 * (k % 31)   # a new size each frame
                lum = rng.integers(0, 255, (h, w), dtype=np.uint8)
                det.process(im.numpy_to_image(lum, "mono8",
                                              header=header_at(T0 + k / FPS + 0.05, "c")))
                assert len(det.gate._cand) <= detector_node.MAX_CANDIDATES

        tracemalloc.start()
        try:
            hostile_round(0, 20)
            first, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            hostile_round(20, 120)
            last, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert len(builds) == 1, "only the first frame built the window: a lone frame of " \
            "another size never rebuilt it"
        assert last - first < 2 * 2**20, (first, last)
        assert peak - first < 8 * 2**20, (first, peak)
        assert det.frames_done > 90
    finally:
        det.destroy_node()


def test_frames_of_every_encoding_at_their_extremes_stay_finite():
    for enc in ("32FC1", "64FC1"):
        dt = im.encoding_info(enc).dtype
        f = np.full((H, W), np.finfo(dt).max, dt)
        f[::2] = -np.finfo(dt).max
        f[::3] = np.nan
        lum = im.to_luminance(im.numpy_to_image(f, enc))
        assert np.isfinite(lum).all() and lum.max() <= im.FLOAT_MAX and lum.min() >= 0.0
    assert math.isfinite(im.FLOAT_MAX)


# ------------------------------------------------------------------ topics (issue 15)
@pytest.mark.parametrize("remap, want", [
    ([], "/image/compressed"),
    (["-r", "image:=/camera/image_raw"], "/camera/image_raw/compressed"),
    (["-r", "image/compressed:=/cam/jpeg"], "/cam/jpeg"),
    (["-r", "__ns:=/bot"], "/bot/image/compressed"),
])
def test_compressed_topic_follows_the_resolved_image_topic(ros_context, remap, want):
    from rclpy.parameter import Parameter

    det = DetectorNode(context=ros_context, cli_args=["--ros-args", *remap],
                       parameter_overrides=[Parameter("input", value="compressed")])
    try:
        assert det.sub.topic_name == want
    finally:
        det.destroy_node()


def test_no_publisher_on_the_camera_topic_is_warned_with_the_other_topic(
        ros_context, executor, spin, monkeypatch):
    from rclpy.node import Node
    from sensor_msgs.msg import CompressedImage

    from diver_follow.nodes.common import CAMERA_QOS
    from test_fuzz import spy_logger

    monkeypatch.setattr(detector_node, "NO_PUBLISHER_WARN_S", 0.0)
    det = DetectorNode(context=ros_context)
    io = Node("jpeg_cam", context=ros_context)
    io.create_publisher(CompressedImage, "image/compressed", CAMERA_QOS)
    spy = spy_logger(det)
    executor.add_node(det)
    executor.add_node(io)

    def warned():
        return [c for c in spy.calls if c[1].startswith("no publisher on /image")]
    assert spin(executor, lambda: warned() and "compressed" in warned()[0][1], 5)
    msg = warned()[0][1]
    assert "raw input" in msg and "/image/compressed has one" in msg
    assert warned()[0][2].get("throttle_duration_sec")


def test_no_warning_while_frames_come(ros_context, executor, spin, monkeypatch):
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from diver_follow.nodes.common import CAMERA_QOS
    from test_fuzz import spy_logger

    monkeypatch.setattr(detector_node, "NO_PUBLISHER_WARN_S", 0.0)
    det = DetectorNode(context=ros_context)
    io = Node("raw_cam", context=ros_context)
    io.create_publisher(Image, "image", CAMERA_QOS)
    spy = spy_logger(det)
    executor.add_node(det)
    executor.add_node(io)
    spin(executor, lambda: False, 2.5)
    assert not [c for c in spy.calls if c[1].startswith("no publisher")]


def test_a_frame_too_small_for_the_detector_is_rejected_with_its_size(ros_context):
    """Frames under MIN_SIDE px a side, even a steady stream of them, are skipped and
    counted as malformed with their size (they once reached the core once adopted and
    came back as an 'unexpected error', uncounted)."""
    from diver_follow.detector import MIN_SIDE

    det = DetectorNode(context=ros_context)
    try:
        errors = []
        real = det.get_logger

        class Spy:
            def __init__(self, log):
                self.log = log

            def __getattr__(self, name):
                return getattr(self.log, name)

            def error(self, text, **kw):
                errors.append(text)
                return self.log.error(text, **kw)
        det.get_logger = lambda: Spy(real())
        for k in range(3 * ADOPT_FRAMES):
            tiny = im.numpy_to_image(np.zeros((MIN_SIDE - 1, 20), np.uint8), "mono8",
                                     header=header_at(T0 + k / FPS, "cam"))
            assert det.process(tiny) is None
        assert det.rejected == 3 * ADOPT_FRAMES and not errors
        # the good stream afterwards is taken as usual
        sent = capture(det.pub)
        for k in range(40):
            det.process(good_image(k))
        assert sent
    finally:
        det.destroy_node()
