"""Detector and tracker nodes on real rclpy (one private context, one executor):
frames in on `image`, spectra out with the frames' stamps, track out with the spectra's
stamps; a malformed Image is logged and skipped; silence turns the track lost."""

import math

import numpy as np
import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Image, PointCloud2  # noqa: E402

from diver_follow import image as im  # noqa: E402
from diver_follow import wire  # noqa: E402
from diver_follow.nodes.common import CAMERA_QOS, STREAM_QOS, header_at  # noqa: E402
from diver_follow.nodes.detector import DetectorNode  # noqa: E402
from diver_follow.nodes.tracker import TrackerNode  # noqa: E402

W, H, FPS = 320, 240, 10.0


def kicking_frame(k: int, fps: float = FPS, hz: float = 1.5, rng=None) -> np.ndarray:
    """Grey water with noise and a textured patch whose brightness swings at `hz`,
    drifting slowly right (a stand-in for a diver's fins)."""
    rng = rng or np.random.default_rng(k)
    img = np.full((H, W), 90, np.float32) + rng.normal(0, 3, (H, W)).astype(np.float32)
    t = k / fps
    cx, cy = 110 + 8 * t, 130
    yy, xx = np.mgrid[0:H, 0:W]
    blob = np.exp(-(((xx - cx) / 22.0) ** 2 + ((yy - cy) / 16.0) ** 2))
    img += (60 * math.sin(2 * math.pi * hz * t)) * blob.astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


class Rig:
    def __init__(self, ctx, executor, detector_params=None, tracker_params=None):
        dp = [Parameter(k, value=v) for k, v in (detector_params or {}).items()]
        dp.append(Parameter("queue_depth", value=50))
        tp = [Parameter(k, value=v) for k, v in (tracker_params or {}).items()]
        self.det = DetectorNode(context=ctx, parameter_overrides=dp)
        self.trk = TrackerNode(context=ctx, parameter_overrides=tp)
        self.io = Node("pipeline_test_io", context=ctx)
        self.img_pub = self.io.create_publisher(Image, "image", CAMERA_QOS)
        self.spectra, self.tracks, self.positions = [], [], []
        self.io.create_subscription(PointCloud2, "diver/spectra", self.spectra.append,
                                    STREAM_QOS)
        self.io.create_subscription(DiagnosticArray, "diver/track", self.tracks.append,
                                    STREAM_QOS)
        self.io.create_subscription(PointStamped, "diver/position", self.positions.append,
                                    STREAM_QOS)
        for n in (self.det, self.trk, self.io):
            executor.add_node(n)
        self.ex = executor

    def send(self, k, lum=None, stamp=None):
        lum = kicking_frame(k) if lum is None else lum
        stamp = 1000.0 + k / FPS if stamp is None else stamp
        self.img_pub.publish(im.numpy_to_image(lum, "mono8", header=header_at(stamp, "cam")))


def test_frames_in_spectra_and_track_out_with_stamps(ros_context, executor, spin):
    rig = Rig(ros_context, executor)
    assert spin(executor, lambda: rig.img_pub.get_subscription_count() > 0, 5)
    n = 60
    for k in range(n):
        rig.send(k)
        spin(executor, lambda: False, 0.02)
    assert spin(executor, lambda: rig.det.frames_done >= n - 25 and
                len(rig.spectra) >= rig.det.frames_done, 20)
    sent = {round(1000.0 + k / FPS, 6) for k in range(n)}
    stamps = [round(wire.stamp_to_sec(m.header.stamp), 6) for m in rig.spectra]
    assert stamps and set(stamps) <= sent and stamps == sorted(stamps)
    assert all(m.header.frame_id == "cam" for m in rig.spectra)
    # bootstrap: nothing before the first window is full
    window = rig.det.core_params.config.window_s
    assert min(stamps) >= 1000.0 + window - 2 / FPS
    s = wire.decode_spectra(rig.spectra[-1])
    assert s.image_size == (W, H) and s.amplitude.shape[0] == s.direction.size
    # wait for the answer to every spectra message, not for as many tracks as spectra:
    # the tracker's timer also publishes (predict-only, at other stamps) when spectra
    # are late, so a count can be reached while the last spectra are still in flight

    def track_stamps():
        return {round(wire.stamp_to_sec(m.header.stamp), 6) for m in rig.tracks}
    assert spin(executor, lambda: set(stamps) <= track_stamps(), 5), \
        sorted(set(stamps) - track_stamps())
    last = wire.decode_track(rig.tracks[-1])
    assert last.state == "tracking", last
    truth_x = 110 + 8 * (n - 1) / FPS
    assert abs(last.x - truth_x) < 40 and abs(last.y - 130) < 40
    assert rig.positions and all(math.isfinite(p.point.x) for p in rig.positions)


def test_malformed_image_is_skipped_and_node_keeps_going(ros_context, executor, spin):
    rig = Rig(ros_context, executor)
    assert spin(executor, lambda: rig.img_pub.get_subscription_count() > 0, 5)
    bad = Image(height=H, width=W, encoding="mono8", step=W, data=b"\0" * 10)
    bad.header = header_at(999.0, "cam")
    rig.img_pub.publish(bad)
    weird = im.numpy_to_image(kicking_frame(0), "mono8", header=header_at(999.5, "cam"))
    weird.encoding = "bayer_xyz8"
    rig.img_pub.publish(weird)
    assert spin(executor, lambda: rig.det.rejected >= 2, 5)
    for k in range(30):
        rig.send(k)
        spin(executor, lambda: False, 0.02)
    assert spin(executor, lambda: rig.det.frames_done >= 5, 10)
    assert all(wire.stamp_to_sec(m.header.stamp) >= 1000.0 for m in rig.spectra)


def test_silence_turns_the_track_lost_then_searching(ros_context, executor, spin):
    rig = Rig(ros_context, executor, tracker_params={
        "predict_timeout": 0.2, "lost_timeout": 0.5, "forget_timeout": 1.0,
        "publish_rate": 50.0})
    assert spin(executor, lambda: rig.img_pub.get_subscription_count() > 0, 5)
    for k in range(50):
        rig.send(k)
        spin(executor, lambda: False, 0.02)
    assert spin(executor, lambda: rig.trk.last is not None
                and rig.trk.last.state == "tracking", 10)
    spin(executor, lambda: False, 0.3)
    states = [wire.decode_track(m).state for m in rig.tracks]
    assert spin(executor, lambda: rig.trk.last.state == "lost", 2.0), states[-5:]
    assert spin(executor, lambda: rig.trk.last.state == "searching", 3.0)


def test_tracker_publish_rate_is_live(ros_context, executor):
    rig = Rig(ros_context, executor)
    r = rig.trk.set_parameters([Parameter("publish_rate", value=5.0)])[0]
    assert r.successful and abs(rig.trk.timer.timer_period_ns - 2e8) < 1
    r = rig.trk.set_parameters([Parameter("publish_rate", value=0.0)])[0]
    assert not r.successful and "publish_rate" in r.reason


def test_tracker_timer_sleeps_while_spectra_flow(ros_context, executor, spin):
    """The predict-only timer restarts on every spectra message: while they come faster
    than publish_rate it never fires (each executor wake-up costs CPU), and once they stop
    it keeps the estimate coming."""
    rig = Rig(ros_context, executor, tracker_params={"publish_rate": 2.0})
    seen = []                      # spectra received when the timer fired
    rig.trk._on_timer = lambda: seen.append(rig.trk.spectra_in)
    r = rig.trk.set_parameters([Parameter("publish_rate", value=1.0)])[0]  # 1 s period
    assert r.successful
    assert spin(executor, lambda: rig.img_pub.get_subscription_count() > 0, 5)
    for k in range(90):            # about 30 ms apart, spectra from the 20th frame on
        rig.send(k)
        spin(executor, lambda: False, 0.03)
    assert spin(executor, lambda: rig.det.frames_done >= 60, 20)

    def settled():             # the detector idle, its queue empty, every result taken
        with rig.det._cv:
            idle = not rig.det._busy and not rig.det._queue
        return idle and rig.trk.spectra_in == rig.det.frames_done
    assert spin(executor, settled, 10)
    n = rig.trk.spectra_in
    assert spin(executor, lambda: seen and seen[-1] == n, 3), seen
    # no tick between the first and the last spectra message
    assert all(v == 0 or v == n for v in seen), seen


def test_the_prediction_timer_never_waits_past_predict_timeout():
    """The tracker's predict-only timer waits twice the spectra's smoothed interval before
    predicting, but never past ``predict_timeout`` (nor 1.5 timer periods when that is
    shorter), so one long pause in the stream cannot keep it silent; a clock gone back
    is not (the node then waits for the next spectra instead of re-sending the last
    estimate)."""
    from diver_follow.nodes.tracker import prediction_due

    period, pt = 0.05, 0.5
    assert not prediction_due(0.05, period, 0.1, pt)         # 10 Hz spectra, on time
    assert prediction_due(0.2, period, 0.1, pt)              # two intervals: predict
    assert not prediction_due(0.06, period, None, pt)        # the first: 1.5 periods
    assert prediction_due(0.08, period, None, pt)
    assert not prediction_due(0.45, period, 2.37, pt)        # a pause left 2.37 s in it:
    assert prediction_due(0.5, period, 2.37, pt)             # still due at predict_timeout
    assert prediction_due(0.08, period, 2.37, 0.0)           # ... or 1.5 periods
    assert not prediction_due(-60.0, period, 0.1, pt)        # clock back: the node's
    assert not prediction_due(math.nan, period, 0.1, pt)     # own rule


def test_an_unexpected_error_in_spectra_skips_them_and_the_node_goes_on(
        ros_context, executor, spin, monkeypatch):
    """Any exception while handling one spectra message skips it, counted and logged; the
    tracker node keeps taking the next ones."""
    trk = TrackerNode(context=ros_context)
    try:
        real = wire.decode_spectra
        calls = []

        def flaky(msg):
            calls.append(1)
            if len(calls) % 2:
                raise RuntimeError("decoder bug")
            return real(msg)
        monkeypatch.setattr(wire, "decode_spectra", flaky)
        msg = PointCloud2()
        for _ in range(6):
            trk._on_spectra(msg)
        assert trk.callback_errors == 3 and trk.bad_spectra == 3
    finally:
        trk.destroy_node()
