"""Fuzzing the three nodes' inputs (issue 9).

Detector: >= 10,000 malformed sensor_msgs/Image (every field lying in every way the type
allows) interleaved with a good kicking-blob stream, fed to ``DetectorNode.process`` on a
real node; the node stays up, every bad frame is counted and logged through the throttle,
nothing is published from a bad frame, and the spectra of the good frames are byte-equal
to a clean run of the same frames. A smaller batch goes through real DDS publishing.
Tracker: malformed PointCloud2 (fields, offsets, sizes, NaN/inf, huge K/F). Servo:
garbage DiagnosticArray tracks; no command ever leaves it non-finite or out of [-1, 1].
"""

from __future__ import annotations

import math
import random
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("rclpy")

from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Image, PointCloud2, PointField  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from diver_follow import image as im  # noqa: E402
from diver_follow import wire  # noqa: E402
from diver_follow.nodes.common import CAMERA_QOS, STREAM_QOS, header_at  # noqa: E402
from diver_follow.nodes.detector import DetectorNode  # noqa: E402
from diver_follow.nodes.servo import ServoNode  # noqa: E402
from diver_follow.nodes.tracker import TrackerNode  # noqa: E402

W, H, FPS = 160, 120, 10.0
T0 = 1000.0


def blob_frame(k: int) -> np.ndarray:
    """Grey water, noise and a patch whose brightness swings at 1.5 Hz, drifting right."""
    rng = np.random.default_rng(k)
    img = np.full((H, W), 90, np.float32) + rng.normal(0, 3, (H, W)).astype(np.float32)
    t = k / FPS
    yy, xx = np.mgrid[0:H, 0:W]
    blob = np.exp(-(((xx - 55 - 4 * t) / 11.0) ** 2 + ((yy - 65) / 8.0) ** 2))
    img += (60 * math.sin(2 * math.pi * 1.5 * t)) * blob.astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def good_image(k: int) -> Image:
    return im.numpy_to_image(blob_frame(k), "mono8", header=header_at(T0 + k / FPS, "cam"))


class LogSpy:
    """Stands in for a node's logger: records every call (not forwarded: rclpy keys a
    logger's throttle state and severity by call site, which a wrapper would merge)."""

    def __init__(self, inner):
        self.inner = inner
        self.calls: list[tuple[str, str, dict]] = []

    def __getattr__(self, name):
        attr = getattr(self.inner, name)
        if name not in ("debug", "info", "warning", "warn", "error", "fatal"):
            return attr

        def log(message, **kwargs):
            self.calls.append((name, message, kwargs))
            return True
        return log

    def unthrottled(self, levels=("warning", "warn", "error", "fatal")):
        return [c for c in self.calls if c[0] in levels
                and not c[2].get("throttle_duration_sec")]


def spy_logger(node) -> LogSpy:
    spy = LogSpy(node._logger)
    node._logger = spy
    return spy


def capture(publisher) -> list:
    """Record what a node publishes (and still publish it)."""
    out = []
    real = publisher.publish

    def publish(msg):
        out.append(msg)
        return real(msg)
    publisher.publish = publish
    return out


# ------------------------------------------------------------------------ bad Images
ENC_BPP = {"mono8": 1, "rgb8": 3, "bgr8": 3, "rgba8": 4, "mono16": 2, "16UC1": 2,
           "32FC1": 4, "yuv422": 2, "bgra8": 4}
UNKNOWN_ENC = ["", "MONO8", "bayer_rggb8", "jpeg", "mono 8", "8UC2", "64FC1", "rgb16",
               "yuv420", "\u00e9nc", "mono8\t", "x" * 300, "nv12", "bgr8 "]


def _img(h, w, enc, step, data, stamp, big=0):
    msg = Image(height=h, width=w, encoding=enc, step=step, is_bigendian=big, data=data)
    msg.header = header_at(stamp, "cam")
    return msg


def bad_image(rng: random.Random, last_good: float) -> Image:
    """One malformed frame; its stamp is never one of the good frames' stamps."""
    kind = rng.randrange(12)
    h, w = rng.randint(1, 200), rng.randint(1, 200)
    enc = rng.choice(list(ENC_BPP))
    bpp = ENC_BPP[enc]
    if enc == "yuv422" and w % 2:
        w += 1
    stamp = last_good + rng.choice([0.013, 0.037, 0.071])  # between good frames
    row = w * bpp
    if kind == 0:    # step shorter than a row
        step = rng.randint(0, row - 1)
        return _img(h, w, enc, step, bytes(h * max(step, 1)), stamp)
    if kind == 1:    # step longer than a row, data sized for tight rows
        return _img(h, w, enc, row + rng.randint(1, 9), bytes(h * row), stamp)
    if kind == 2:    # truncated data
        return _img(h, w, enc, row, bytes(rng.randint(0, h * row - 1)), stamp)
    if kind == 3:    # oversized data
        return _img(h, w, enc, row, bytes(h * row + rng.randint(1, 4000)), stamp)
    if kind == 4:    # unknown encodings
        return _img(h, w, rng.choice(UNKNOWN_ENC), w, bytes(h * w), stamp)
    if kind == 5:    # lying encoding: a mono8 buffer claiming a wider pixel
        lie = rng.choice(["rgb8", "bgr8", "mono16", "32FC1", "rgba8", "16UC1"])
        return _img(H, W, lie, W, blob_frame(0).tobytes(), stamp)
    if kind == 6:    # lying encoding, step consistent with it, data still mono8-sized
        lie = rng.choice(["rgb8", "mono16", "32FC1"])
        return _img(H, W, lie, W * ENC_BPP[lie], blob_frame(0).tobytes(), stamp)
    if kind == 7:    # zero sizes
        zh, zw = rng.choice([(0, w), (h, 0), (0, 0)])
        return _img(zh, zw, enc, zw * bpp, b"", stamp)
    if kind == 8:    # absurd sizes (uint32 fields at their limits)
        big = rng.choice([16385, 100_000, 2**31, 2**32 - 1])
        ah, aw = rng.choice([(big, 4), (4, big), (big, big)])
        return _img(ah, aw, "mono8", min(aw, 2**32 - 1), bytes(64), stamp)
    if kind == 9:    # height*step beyond any sane frame, sides legal
        return _img(16000, 16000, "rgba8", 64000, bytes(1000), stamp)
    if kind == 10:   # odd width for packed 4:2:2
        ow = w | 1
        return _img(h, ow, rng.choice(["yuv422", "yuv422_yuy2"]), ow * 2, bytes(h * ow * 2),
                    stamp)
    # kind 11: a well-formed frame with a broken stamp: late (out of order) or an
    # impossible nanosec field
    msg = im.numpy_to_image(blob_frame(rng.randint(0, 50)), "mono8")
    if rng.random() < 0.5:
        msg.header = header_at(last_good - rng.choice([0.05, 0.1, 0.35, 0.9]), "cam")
    else:
        msg.header = Header(stamp=Time(sec=int(last_good),
                                       nanosec=rng.randint(1_000_000_000, 2**32 - 1)),
                            frame_id="cam")
    return msg


def run_detector(ctx, good_frames: int, bad_per_good: int, seed: int = 0):
    det = DetectorNode(context=ctx, parameter_overrides=[Parameter("queue_depth", value=5)])
    try:
        spy = spy_logger(det)
        sent = capture(det.pub)
        rng = random.Random(seed)
        bad = 0
        for k in range(good_frames):
            det.process(good_image(k))
            for _ in range(bad_per_good):
                assert det.process(bad_image(rng, T0 + k / FPS)) is None
                bad += 1
        out = {round(wire.stamp_to_sec(m.header.stamp), 6): bytes(m.data) for m in sent}
        return out, sent, det.rejected, bad, spy, det.frames_done
    finally:
        det.destroy_node()


def test_detector_fuzz_10000_bad_frames(ros_context):
    n_good = 120
    clean, clean_msgs, rej0, _, _, done0 = run_detector(ros_context, n_good, 0)
    assert rej0 == 0 and done0 > 50, "the clean stream must produce spectra"
    fuzzed, msgs, rejected, bad, spy, done = run_detector(ros_context, n_good, 84)
    assert bad >= 10_000
    assert rejected == bad, "every malformed frame is refused and counted"
    good = {round(T0 + k / FPS, 6) for k in range(n_good)}
    assert set(fuzzed) <= good, "spectra only ever carry a good frame's stamp"
    assert len(msgs) == len(clean_msgs) == done == done0
    assert fuzzed.keys() == clean.keys()
    assert all(fuzzed[s] == clean[s] for s in clean), "bad frames changed the good results"
    rejects = [c for c in spy.calls if "bad frame skipped" in c[1]]
    assert rejects and all(c[2].get("throttle_duration_sec", 0) >= 1.0 for c in rejects)
    assert len(spy.unthrottled()) <= 5, spy.unthrottled()[:10]


def test_detector_resolution_change_every_frame_does_not_flood(ros_context):
    det = DetectorNode(context=ros_context)
    try:
        spy = spy_logger(det)
        sent = capture(det.pub)
        for k in range(300):
            w, h = 16 + 8 * (k % 7), 16 + 4 * (k % 5)
            lum = np.random.default_rng(k).integers(0, 255, (h, w), dtype=np.uint8)
            det.process(im.numpy_to_image(lum, "mono8", header=header_at(T0 + k / FPS, "c")))
        assert not sent, "a stream that never keeps its size never fills a window"
        changes = [c for c in spy.calls if "differs from the current" in c[1]]
        assert changes and all(c[2].get("throttle_duration_sec") for c in changes)
        assert len(spy.unthrottled(levels=("info", "warning", "error"))) <= 5
        # back to a steady stream: it bootstraps and publishes
        for k in range(300, 340):
            det.process(good_image(k))
        assert sent
    finally:
        det.destroy_node()


def test_detector_fuzz_over_dds(ros_context, executor, spin):
    det = DetectorNode(context=ros_context,
                       parameter_overrides=[Parameter("queue_depth", value=100)])
    io = Node("fuzz_io", context=ros_context)
    pub = io.create_publisher(Image, "image", CAMERA_QOS)
    spectra = []
    io.create_subscription(PointCloud2, "diver/spectra", spectra.append, STREAM_QOS)
    executor.add_node(det)
    executor.add_node(io)
    assert spin(executor, lambda: pub.get_subscription_count() > 0, 5)
    rng = random.Random(7)
    n_bad = 0
    for k in range(40):
        pub.publish(good_image(k))
        spin(executor, lambda: False, 0.005)
        for _ in range(8):  # (the sensor-data QoS keeps 5: no bursts)
            pub.publish(bad_image(rng, T0 + k / FPS))
            n_bad += 1
            spin(executor, lambda: False, 0.003)
    assert spin(executor, lambda: det.rejected >= n_bad * 0.8 and det.frames_done >= 10, 20), \
        (det.rejected, n_bad, det.frames_done, det.dropped)
    assert det._worker.is_alive()
    good = {round(T0 + k / FPS, 6) for k in range(40)}
    assert spectra and {round(wire.stamp_to_sec(m.header.stamp), 6) for m in spectra} <= good


# ------------------------------------------------------------------------ tracker
K, F = 12, 8


def spectra_msg(i: int, stamp: float):
    """A detector-shaped spectra message: one strong candidate moving right."""
    rng = np.random.default_rng(i)
    centre = rng.uniform((20, 20), (300, 220), (K, 2)).astype(np.float32)
    centre[0] = (100 + 2.0 * i, 120)
    score = rng.uniform(0, 0.2, K).astype(np.float32)
    score[0] = 5.0
    res = SimpleNamespace(
        freqs=np.linspace(0.5, 4.0, F), direction=np.arange(K), centre=centre,
        start=centre - 3, end=centre, velocity=np.tile([1.0, 0.0], (K, 1)), score=score,
        candidates=[0, 3, 5], band_energy=np.full(K, 2.0), ratio=np.ones(K),
        similarity=np.full(K, 0.8), kick_hz=np.full(K, 1.5), frame_rate=10.0,
        image_size=(320, 240), amplitude=rng.uniform(0, 1, (K, F)))
    return wire.encode_spectra(res, header_at(stamp, "cam"))


def _with(msg, **changes):
    out = PointCloud2(header=msg.header, height=msg.height, width=msg.width,
                      fields=[PointField(name=f.name, offset=f.offset, datatype=f.datatype,
                                         count=f.count) for f in msg.fields],
                      is_bigendian=msg.is_bigendian, point_step=msg.point_step,
                      row_step=msg.row_step, data=bytes(msg.data), is_dense=msg.is_dense)
    for k, v in changes.items():
        setattr(out, k, v)
    return out


def _poke(msg, column, value, row=None):
    n_bins = [f.count for f in msg.fields if f.name == "amplitude"][0]
    rec = np.frombuffer(bytes(msg.data), wire._dtype(n_bins)).copy()
    if row is None:
        rec[column] = value
    else:
        rec[column][row] = value
    return _with(msg, data=rec.tobytes())


def bad_spectra(rng: random.Random, good):
    kind = rng.randrange(10)
    if kind == 0:   # a field missing or renamed
        fields = list(good.fields)
        j = rng.randrange(len(fields))
        if rng.random() < 0.5:
            fields.pop(j)
        else:
            f = fields[j]
            fields[j] = PointField(name=f.name + "_", offset=f.offset, datatype=f.datatype,
                                   count=f.count)
        return _with(good, fields=fields)
    if kind == 1:   # wrong datatype / count / offset
        fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                  for f in good.fields]
        f = fields[rng.randrange(len(fields))]
        what = rng.randrange(3)
        if what == 0:
            f.datatype = rng.choice([1, 2, 3, 4, 6, 8]) if f.datatype == 7 else 7
        elif what == 1:
            f.count = rng.choice([0, 2, 2**32 - 1, 70000]) if f.name != "amplitude" else \
                rng.choice([F + 1, 2**32 - 1, 70000, 2**31])
        else:
            f.offset = f.offset + rng.choice([1, 4, -4 if f.offset >= 4 else 8])
        return _with(good, fields=fields)
    if kind == 2:   # point_step lies
        return _with(good, point_step=good.point_step + rng.choice([-4, 4, 1000]))
    if kind == 3:   # truncated / oversized data
        n = len(good.data)
        data = bytes(good.data)[: rng.randrange(n)] if rng.random() < 0.5 else \
            bytes(good.data) + bytes(rng.randint(1, 300))
        return _with(good, data=data)
    if kind == 4:   # huge K claimed, no data for it
        return _with(good, width=rng.choice([10**6, 2**31, 2**32 - 1]),
                     height=rng.choice([1, 3, 2**32 - 1]))
    if kind == 5:   # non-finite in a column the tracker uses
        col = rng.choice(["x", "y", "z", "start_x", "end_y", "vx", "vy", "amplitude",
                          "image_w", "image_h", "freq0", "freq_step", "frame_rate"])
        val = rng.choice([math.nan, math.inf, -math.inf])
        return _poke(good, col, val, row=rng.choice([None, 0, K - 1]))
    if kind == 6:   # absurd image size
        return _poke(good, rng.choice(["image_w", "image_h"]), rng.choice([0, -5, 1e30]))
    if kind == 7:   # big-endian flag
        return _with(good, is_bigendian=True)
    if kind == 8:   # fields of some other cloud entirely (an RViz xyz cloud)
        fields = [PointField(name=n, offset=4 * i, datatype=7, count=1)
                  for i, n in enumerate("xyz")]
        return _with(good, fields=fields, point_step=12, width=len(good.data) // 12,
                     data=bytes(good.data)[: 12 * (len(good.data) // 12)])
    # kind 9: an empty message
    return PointCloud2(header=good.header)


def run_tracker(ctx, n_good: int, bad_per_good: int):
    trk = TrackerNode(context=ctx)
    try:
        spy = spy_logger(trk)
        tracks = capture(trk.track_pub)
        rng = random.Random(3)
        for i in range(n_good):
            stamp = T0 + i / FPS
            good = spectra_msg(i, stamp)
            trk._on_spectra(good)
            for _ in range(bad_per_good):
                trk._on_spectra(bad_spectra(rng, good))
        res = [(round(wire.stamp_to_sec(m.header.stamp), 6), m.status[0].message,
                [(kv.key, kv.value) for kv in m.status[0].values]) for m in tracks]
        return res, trk.bad_spectra, spy
    finally:
        trk.destroy_node()


def test_tracker_fuzz_malformed_spectra(ros_context):
    clean, rej0, _ = run_tracker(ros_context, 60, 0)
    assert rej0 == 0 and clean[-1][1] == "tracking"
    fuzzed, rejected, spy = run_tracker(ros_context, 60, 40)
    assert rejected == 60 * 40, "every malformed cloud is refused and counted"
    assert fuzzed == clean, "malformed clouds changed the track"
    warns = [c for c in spy.calls if "skipped" in c[1]]
    assert warns and len(warns) < rejected / 100, "the warnings are rate limited"
    assert "suppressed" in warns[-1][1] or len(warns) == 1


def test_tracker_survives_huge_k_and_undefined_measures(ros_context):
    trk = TrackerNode(context=ros_context)
    try:
        tracks = capture(trk.track_pub)
        for i in range(20):
            trk._on_spectra(spectra_msg(i, T0 + i / FPS))
        # a genuinely huge cloud (200k points) is decoded and used, not choked on
        big_k = 200_000
        res = SimpleNamespace(
            freqs=np.linspace(0.5, 4.0, 4), direction=np.zeros(big_k, int),
            centre=np.full((big_k, 2), 140.0), start=np.zeros((big_k, 2)),
            end=np.zeros((big_k, 2)), velocity=np.zeros((big_k, 2)), score=np.ones(big_k),
            candidates=np.arange(big_k), band_energy=np.ones(big_k),
            ratio=np.full(big_k, math.inf), similarity=np.full(big_k, math.nan),
            kick_hz=np.ones(big_k), frame_rate=10.0, image_size=(320, 240),
            amplitude=np.ones((big_k, 4)))
        trk._on_spectra(wire.encode_spectra(res, header_at(T0 + 2.0, "cam")))
        # undefined per-point measures are legal: decoded, used, nothing breaks
        for i, col in enumerate(["band_energy", "kick_hz", "ratio", "similarity"]):
            for j, val in enumerate([math.nan, math.inf, -math.inf]):
                msg = _poke(spectra_msg(21 + i, T0 + 2.1 + 0.3 * i + 0.1 * j), col, val)
                trk._on_spectra(msg)
        assert trk.bad_spectra == 0 and trk.spectra_in == 21 + 12
        for m in tracks:
            t = wire.decode_track(m)
            assert t.state in wire.TRACK_STATES
    finally:
        trk.destroy_node()


# ------------------------------------------------------------------------ servo
GARBAGE = ["nan", "NaN", "inf", "-inf", "1e308", "-1e308", "1e400", "abc", "", "0x10",
           "1,5", "\u221e", " 3 ", "None", "-0", "1e-320", "99999999999999999999"]


def track_msg(stamp, state="tracking", **over):
    vals = dict(x=600.0, y=288.0, cov_xx=4.0, cov_xy=0.0, cov_yy=4.0, vx=0.0, vy=0.0,
                confidence=0.9, kick_hz=1.5, direction=3, coasting=False,
                time_since_update=0.0, image_w=768.0, image_h=576.0, range_proxy=0.3)
    vals.update(over)
    return wire.encode_track(vals, state, header_at(stamp, "camera"))


def bad_track(rng: random.Random, stamp: float):
    kind = rng.randrange(7)
    msg = track_msg(stamp)
    st = msg.status[0]
    if kind == 0:   # garbage strings in random keys
        for kv in rng.sample(list(st.values), rng.randint(1, 5)):
            kv.value = rng.choice(GARBAGE)
    elif kind == 1:  # unknown state / no diver_track entry / several entries
        choice = rng.randrange(3)
        if choice == 0:
            st.message = rng.choice(["TRACKING", "tracking ", "found", "", "lost\0", "ok"])
        elif choice == 1:
            st.name = rng.choice(["", "diver", "tracker: tracker"])
        else:
            msg.status = [DiagnosticStatus(name="other")] * rng.randint(0, 3)
    elif kind == 2:  # keys missing, duplicated, unknown
        vals = list(st.values)
        rng.shuffle(vals)
        vals = vals[: rng.randint(0, len(vals))]
        vals += [KeyValue(key=rng.choice(wire.TRACK_KEYS + ("zz", "")),
                          value=rng.choice(GARBAGE + ["1.0", "-7"]))
                 for _ in range(rng.randint(0, 4))]
        st.values = vals
    elif kind == 3:  # absurd image size / position
        over = {rng.choice(["image_w", "image_h", "x", "y", "vx", "vy", "range_proxy",
                            "time_since_update"]): rng.choice(
            [0.0, -1.0, 1e300, -1e300, 1e-300, math.inf, math.nan])}
        msg = track_msg(stamp, **over)
    elif kind == 4:  # stamps backwards (small and big) or in the far future
        msg = track_msg(max(stamp + rng.choice([-0.3, -0.9, -5.0, -stamp, 1e6]), 0.0))
    elif kind == 5:  # all values NaN while "tracking"
        msg = track_msg(stamp, **{k: math.nan for k in wire.TRACK_KEYS})
    else:           # a state with a coasting flag that is not 0/1
        msg = track_msg(stamp, coasting=rng.choice([2.0, -1.0, math.nan]))
    return msg


def test_servo_fuzz_never_commands_nan_or_out_of_range(ros_context, executor, spin):
    srv = ServoNode(context=ros_context, parameter_overrides=[
        Parameter("enabled_at_start", value=True), Parameter("rate", value=50.0),
        Parameter("stale_timeout", value=0.3), Parameter("ramp_down_time", value=0.2)])
    io = Node("servo_fuzz_io", context=ros_context)
    heard = []
    io.create_subscription(WrenchStamped, "cmd_thrust", heard.append, 100)
    pub = io.create_publisher(DiagnosticArray, "diver/track", STREAM_QOS)
    executor.add_node(srv)
    executor.add_node(io)
    sent = capture(srv.pub)
    spy = spy_logger(srv)
    assert spin(executor, lambda: pub.get_subscription_count() > 0, 5)
    rng = random.Random(11)
    t0 = srv.get_clock().now().nanoseconds * 1e-9
    # direct calls: thousands of garbage tracks between good ones
    for i in range(300):
        srv._on_track(track_msg(t0 + 0.05 * i))
        for _ in range(12):
            srv._on_track(bad_track(rng, t0 + 0.05 * i))
        srv._on_timer()
    # and a batch over DDS with real timing
    t1 = t0 + 20.0
    for i in range(40):
        pub.publish(track_msg(t1 + 0.05 * i))
        pub.publish(bad_track(rng, t1 + 0.05 * i))
        spin(executor, lambda: False, 0.02)
    spin(executor, lambda: False, 0.3)
    assert len(sent) > 2000 and heard
    assert any(abs(c.wrench.torque.z) > 0.01 for c in sent), "the fuzz must reach active"

    def ok(c):
        v = (c.wrench.force.x, c.wrench.force.z, c.wrench.torque.y, c.wrench.torque.z)
        return all(math.isfinite(x) and -1.0 <= x <= 1.0 for x in v)
    assert all(ok(c) for c in sent)
    assert all(ok(c) for c in heard)
    assert not [c for c in spy.calls if "controller produced" in c[1]], \
        "the controller itself must never produce a bad command"
    warns = [c for c in spy.calls if "skipped" in c[1]]
    assert warns and len(warns) < srv.bad_tracks / 100, "the warnings are rate limited"
    # still servoing on good input afterwards
    t2 = srv.loop.timeline.now(srv.get_clock().now().nanoseconds * 1e-9) + 1.0
    for i in range(10):
        pub.publish(track_msg(t2 + 0.05 * i))
        spin(executor, lambda: False, 0.05)
    assert heard[-1].wrench.torque.z < -0.01


# ------------------------------------------------------------------------ log floods
def test_servo_and_tracker_logs_stay_bounded_under_a_flood(ros_context):
    """Issue 17.7: 600 track messages whose state flips every message, with outlier
    stamps and garbage between them, and 600 spectra of which most carry outlier stamps,
    write a handful of lines (one per kind of line per 2 s, each saying how many it held
    back), not one per message."""
    srv = ServoNode(context=ros_context, parameter_overrides=[
        Parameter("enabled_at_start", value=True)])
    trk = TrackerNode(context=ros_context)
    try:
        s_spy, t_spy = spy_logger(srv), spy_logger(trk)
        wall = [0.0]  # the limiters' clock, driven here: 10 ms per round, 6 s in all
        srv.log._clock = trk.log._clock = lambda: wall[0]
        rng = random.Random(5)
        t0 = srv.get_clock().now().nanoseconds * 1e-9
        for i in range(600):
            srv._on_track(track_msg(t0 + 0.01 * i, state=("tracking", "lost")[i % 2]))
            srv._on_track(track_msg(t0 + rng.choice([1e6, -500.0])))
            srv._on_track(bad_track(rng, t0 + 0.01 * i))
            srv._on_timer()
            wall[0] += 0.01
            stamp = T0 + i / FPS
            trk._on_spectra(spectra_msg(i, stamp))
            trk._on_spectra(spectra_msg(i, stamp + rng.choice([1e6, -500.0])))
            trk._on_spectra(bad_spectra(rng, spectra_msg(i, stamp)))
        srv._publish_diagnostics()
        trk._publish_diagnostics()
        periods = wall[0] / 2.0 + 2
        for spy, node in ((s_spy, srv), (t_spy, trk)):
            kinds = len(node.log.suppressed) + 1
            assert len(spy.calls) <= kinds * periods, [c[1] for c in spy.calls][:20]
            assert sum(node.log.suppressed.values()) > 500
        assert any("suppressed" in c[1] for c in s_spy.calls + t_spy.calls)
    finally:
        srv.destroy_node()
        trk.destroy_node()
