"""``diver-follow demo --sim``: the closed loop. The simulator renders SYNTHETIC frames
from a camera moved by the servo's thrust commands; detector, tracker, servo and sim run
as four processes over DDS. Reports how well the robot kept the diver in view.

Writes into its own folder (default ``out/demo_sim``, never the bag demo's ``out/demo``):
``sim.mp4`` (the camera frames as they came, with the track and the true boxes drawn),
``sim.png`` (the track over time and the best spectrum with the kick band),
``sim_track.csv``, the node logs, and the recording ``sim_outputs/`` of the small topics
(track, position, thrust, ground truth). Camera images and the spectra clouds are not
recorded unless ``--record-camera`` (images) is given; the spectra are counted, and the
best one is kept in memory for the plot. Every path written is printed at the end.
"""

from __future__ import annotations

import collections
import math
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import Image, PointCloud2

from diver_follow import image as im
from diver_follow import wire
from diver_follow.draw import draw_track, draw_truth
from diver_follow.nodes.common import CAMERA_QOS, STREAM_QOS
from diver_follow.tools.demo_report import (kick_band, read_messages, recorded_tracks,
                                            rows_from_tracks, thrust_summary, zeroed_line,
                                            zeroed_while_tracking)
from diver_follow.tools.nodeprocs import (CAMERA, OUTPUTS, prepare_run, spin_until,
                                          start_nodes, stop_nodes, wait_for)
from diver_follow.tools.offline import TrackRun, write_csv, write_plot
from diver_follow.tools.replay import TopicRecorder

TRUTH = "/ground_truth"
# recorded by default: everything but the spectra clouds (about 0.2 MB each)
SIM_TOPICS = {t: ty for t, ty in OUTPUTS.items() if t != "/diver/spectra"}
SIM_TOPICS[TRUTH] = "diagnostic_msgs/msg/DiagnosticArray"
FRAME_BUFFER = 30   # camera frames held while their track message is on its way
DEFAULT_OUT = "out/demo_sim"


def _key(stamp) -> int:
    return int(stamp.sec) * 1_000_000 + int(round(stamp.nanosec / 1000))


class SimWatcher:
    """In the demo process: writes the annotated video as frames arrive, counts the
    spectra and keeps the best one (for the plot). Memory is bounded: at most
    ``FRAME_BUFFER`` frames wait for their track message."""

    def __init__(self, node, video_path: Path, fps: float = 10.0):
        self.video_path = video_path
        self.fps = fps
        self.writer = None
        self.frames: collections.OrderedDict = collections.OrderedDict()
        self.tracks: dict[int, object] = {}
        self.truth: dict[int, list] = {}
        self.spectra = 0
        self.best = None       # (score, DecodedSpectra)
        self.video_frames = 0
        self.lock = threading.Lock()
        node.create_subscription(Image, CAMERA, self._on_image, CAMERA_QOS)
        node.create_subscription(DiagnosticArray, "/diver/track", self._on_track, STREAM_QOS)
        node.create_subscription(DiagnosticArray, TRUTH, self._on_truth, STREAM_QOS)
        node.create_subscription(PointCloud2, "/diver/spectra", self._on_spectra, STREAM_QOS)

    def _on_image(self, msg):
        try:
            bgr = np.ascontiguousarray(im.to_bgr(msg)).copy()
        except im.ImageFormatError:
            return
        with self.lock:
            self.frames[_key(msg.header.stamp)] = bgr
            while len(self.frames) > FRAME_BUFFER:
                self._write(*self.frames.popitem(last=False))

    def _on_track(self, msg):
        try:
            t = wire.decode_track(msg)
        except wire.WireError:
            return
        k = _key(msg.header.stamp)
        with self.lock:
            self.tracks[k] = t
            while self.frames and next(iter(self.frames)) <= k:
                self._write(*self.frames.popitem(last=False))

    def _on_truth(self, msg):
        boxes = []
        for st in msg.status:
            v = {kv.key: kv.value for kv in st.values}
            try:
                boxes.append(tuple(int(float(v[n])) for n in ("x", "y", "w", "h")))
            except (KeyError, ValueError):
                continue
        with self.lock:
            self.truth[_key(msg.header.stamp)] = boxes
            while len(self.truth) > 4 * FRAME_BUFFER:
                self.truth.pop(next(iter(self.truth)))

    def _on_spectra(self, msg):
        self.spectra += 1
        try:
            s = wire.decode_spectra(msg)
        except wire.WireError:
            return
        if len(s.candidates) == 0:
            return
        score = float(s.score[int(s.candidates[0])])
        if self.best is None or score > self.best[0]:
            self.best = (score, s)

    def _write(self, key: int, bgr: np.ndarray):
        draw_truth(bgr, self.truth.get(key))
        t = self.tracks.pop(key, None)
        if t is not None:
            cov = np.array([[t.cov_xx, t.cov_xy], [t.cov_xy, t.cov_yy]])
            draw_track(bgr, t.state, t.x, t.y, cov, f"{t.kick_hz:.2f} Hz (nodes)")
        if self.writer is None:
            h, w = bgr.shape[:2]
            self.writer = cv2.VideoWriter(str(self.video_path),
                                          cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
        self.writer.write(bgr)
        self.video_frames += 1

    def close(self):
        with self.lock:
            while self.frames:
                self._write(*self.frames.popitem(last=False))
            if self.writer is not None:
                self.writer.release()
                self.writer = None


def run_sim_demo(a) -> int:
    """``diver-follow demo --sim``: detector, tracker, servo and sim as four processes for
    ``a.duration`` sim seconds (default 30) into ``a.out``; prints the report; 0 on success."""
    out = Path(a.out or DEFAULT_OUT)
    duration = a.duration or 30.0
    env, rec_path = prepare_run(out, "sim_outputs")
    topics = dict(SIM_TOPICS, **({CAMERA: "sensor_msgs/msg/Image"}
                                 if getattr(a, "record_camera", False) else {}))
    print(f"demo --sim: closed loop on SYNTHETIC scene, {duration:g} s, output in {out}/")
    rclpy.init()
    procs, recorder, watcher = {}, None, None
    stop = threading.Event()
    try:
        recorder = TopicRecorder(rec_path, topics)
        watcher = SimWatcher(recorder, out / "sim.mp4")
        procs = start_nodes(env, out, extra={"servo": ["-p", "enabled_at_start:=true"]},
                            sim_time=False, names=("detector", "tracker", "servo", "sim"))
        ex = SingleThreadedExecutor()
        ex.add_node(recorder)
        th = threading.Thread(target=spin_until, args=(ex, stop), daemon=True)
        th.start()
        ok = wait_for(lambda: all(recorder.count_publishers(t) >= 1
                                  for t in list(SIM_TOPICS) + ["/diver/spectra"]), 60)
        if not ok:
            print(f"demo --sim: nodes did not come up; see {out}/*.log", file=sys.stderr)
            return 1
        print("demo --sim: sim, detector, tracker, servo running as 4 processes ...")
        time.sleep(duration)
    finally:
        stop.set()
        codes = stop_nodes(procs) if procs else {}
        counts = recorder.close() if recorder is not None else {}
        if watcher is not None:
            watcher.close()
        if recorder is not None:
            recorder.destroy_node()
        rclpy.try_shutdown()
    counts["/diver/spectra"] = watcher.spectra if watcher is not None else 0
    return report(out, rec_path, counts, codes, watcher)


def _bag_mib(path: Path) -> float:
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file()) / 2**20


def write_plot_and_csv(out: Path, rec_path: Path, best) -> tuple[Path, Path]:
    """``sim_track.csv`` and ``sim.png`` from the recorded tracks at the true frames'
    stamps (the sim stamps its truth like its frames) and the best spectrum seen."""
    stamps = [wire.stamp_to_sec(m.header.stamp) for _, m in read_messages(rec_path, TRUTH)]
    rows = rows_from_tracks(stamps, recorded_tracks(rec_path))
    csv_path, png = out / "sim_track.csv", out / "sim.png"
    write_csv(csv_path, rows)
    run = TrackRun(rows=rows, frames=len(rows), kick_band=kick_band(None))
    if best is not None:
        s = best[1]
        b = int(s.candidates[0])
        cand = {int(c) for c in s.candidates}
        losers = [int(i) for i in np.argsort(s.score) if int(i) not in cand]
        lose = losers[len(losers) // 2] if losers else b
        frame = int(np.argmin(np.abs(np.asarray(stamps) - s.stamp))) if stamps else 0
        run.best_frame = {"frame": frame, "score": float(s.score[b]), "freqs": s.freqs,
                          "win": s.amplitude[b], "lose": s.amplitude[lose],
                          "win_dir": int(s.direction[b]), "lose_dir": int(s.direction[lose])}
    write_plot(png, run)
    return csv_path, png


def report(out, rec_path, counts, codes, watcher=None) -> int:
    """Print the closed-loop report (counts, how well the diver stayed in view, thrust,
    what was written); 0 if the spectra, track, thrust and truth topics all carried
    messages and the servo zeroed no command while tracking, else 1."""
    print("\n=== diver-follow demo --sim ===")
    for t in list(SIM_TOPICS) + ["/diver/spectra"]:
        note = " (counted, not recorded)" if t == "/diver/spectra" else ""
        print(f"  {t}: {counts.get(t, 0)} messages{note}")
    err, inview, stamps = [], [], []
    for _, msg in read_messages(rec_path, TRUTH):
        stamps.append(wire.stamp_to_sec(msg.header.stamp))
        xs = [float(kv.value) for st in msg.status for kv in st.values if kv.key == "cx"]
        inview.append(bool(xs))
        err.append(abs(xs[0] - 384.0) if xs else math.nan)
    states = [wire.decode_track(m).state for _, m in read_messages(rec_path, "/diver/track")]
    if stamps:
        e = np.asarray(err)
        n = len(e)
        third = max(n // 3, 1)
        print(f"diver in view in {100 * np.mean(inview):.1f}% of {n} frames")

        def med(part):
            part = part[np.isfinite(part)]
            return f"{np.median(part):.0f} px" if part.size else "diver out of view"

        print(f"|horizontal image error| median, first third {med(e[:third])}, last third "
              f"{med(e[-third:])} (image centre = setpoint)")
    if states:
        print(f"tracker state 'tracking' in {100 * states.count('tracking') / len(states):.1f}%"
              f" of {len(states)} track messages")
    th = thrust_summary(rec_path)
    if th["n"]:
        print(f"thrust commands: {th['n']}, all finite: {th['all_finite']}; yaw range "
              f"[{th['yaw'][0]:+.2f}, {th['yaw'][1]:+.2f}]")
    zeroed = zeroed_while_tracking(rec_path)
    print(zeroed_line(zeroed))
    print("node exit codes: " + ", ".join(f"{n}={c}" for n, c in codes.items()))
    csv_path, png = write_plot_and_csv(Path(out), rec_path,
                                       watcher.best if watcher is not None else None)
    video = Path(out) / "sim.mp4"
    if watcher is not None and watcher.video_frames:
        print(f"annotated video: {video} ({watcher.video_frames} frames)")
    print(f"plot: {png}; track CSV: {csv_path}")
    print(f"recording: {rec_path} ({_bag_mib(rec_path):.1f} MiB); node logs: {out}/*.log")
    ok = all(counts.get(t, 0) > 0 for t in ("/diver/spectra", "/diver/track", "/cmd_thrust",
                                            TRUTH)) and zeroed == 0
    print("demo --sim: OK" if ok else "demo --sim: FAILED")
    return 0 if ok else 1
