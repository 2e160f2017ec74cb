"""``diver-follow soak``: a long replay through the three nodes, watching for slow failures.

The frames of a bag (default: the shipped ``bags/pool``, SYNTHETIC footage) are decoded
once and published as ``sensor_msgs/Image`` (mono8) on ``image``, looping, with stamps
continued across loops so the bag timeline never repeats, through DDS into real
``detector``, ``tracker`` and ``servo`` nodes that share one executor with the publisher
in this process. A frame is published whenever fewer than two are in flight (one in the
detector's worker, at most one queued), i.e. as fast as the machine sustains without
dropping, until ``bag_seconds`` of bag time have been sent.

Reported (printed and returned): frames published/processed, bag and wall seconds,
resident memory (VmRSS) at start and end and its growth, ``/diagnostics`` messages
received vs expected (each node publishes one a second), the message counts of every
stream, the longest detector queue seen, and the drop/reject counters.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import cv2
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, PointCloud2

from diver_follow import image as im
from diver_follow import wire
from diver_follow.bags import BagError, iter_images
from diver_follow.nodes.common import CAMERA_QOS, COMMAND_QOS, STREAM_QOS, header_at
from diver_follow.nodes.detector import DetectorNode
from diver_follow.nodes.servo import ServoNode
from diver_follow.nodes.tracker import TrackerNode
from diver_follow.tools.outputs import shipped_bag


def rss_kib() -> int:
    """Resident set size of this process (VmRSS, KiB); 0 where /proc is unavailable."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def _load_frames(bag: Path):
    frames, stamps = [], []
    for stamp, img, _enc in iter_images(bag):
        frames.append(img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
        stamps.append(stamp)
    return frames, stamps


def run_soak(bag_seconds: float = 3600.0, bag: str | Path | None = None,
             print_report: bool = True, max_wall_s: float | None = None) -> dict:
    """Replay ``bag`` (default: the shipped ``bags/pool``, ``outputs.shipped_bag``) for
    ``bag_seconds`` of bag time; see above. Writes no file."""
    if not (bag_seconds > 0 and math.isfinite(bag_seconds)):
        raise BagError(f"--bag-seconds must be a positive number, got {bag_seconds}")
    bag = Path(bag) if bag else shipped_bag("pool")
    if not bag.exists():
        raise BagError(f"no such bag: {bag}")
    frames, stamps = _load_frames(bag)
    if len(frames) < 2:
        raise BagError(f"{bag}: needs at least two camera frames to loop")
    period = (stamps[-1] - stamps[0]) / (len(stamps) - 1)
    loop_len = stamps[-1] - stamps[0] + period

    ctx = Context()
    rclpy.init(context=ctx, args=[])
    ex = SingleThreadedExecutor(context=ctx)
    det = trk = srv = io = None
    counts = {"spectra": 0, "track": 0, "cmd_thrust": 0, "diagnostics": 0}
    diag_by_node: dict[str, int] = {}
    bad = {"cmd_non_finite_or_out_of_range": 0, "track_states": {}}
    try:
        det = DetectorNode(context=ctx, parameter_overrides=[Parameter("queue_depth", value=2)])
        trk = TrackerNode(context=ctx)
        srv = ServoNode(context=ctx, parameter_overrides=[
            Parameter("enabled_at_start", value=True)])
        io = Node("soak_io", context=ctx)
        pub = io.create_publisher(Image, "image", CAMERA_QOS)

        def on_spectra(_m):
            counts["spectra"] += 1

        def on_track(m):
            counts["track"] += 1
            try:
                st = wire.decode_track(m).state
            except wire.WireError:
                st = "malformed"
            bad["track_states"][st] = bad["track_states"].get(st, 0) + 1

        def on_cmd(m):
            counts["cmd_thrust"] += 1
            v = (m.wrench.force.x, m.wrench.force.z, m.wrench.torque.y, m.wrench.torque.z)
            if not all(math.isfinite(x) and -1.0 <= x <= 1.0 for x in v):
                bad["cmd_non_finite_or_out_of_range"] += 1

        def on_diag(m):
            counts["diagnostics"] += 1
            for st in m.status:
                node = st.hardware_id or st.name.split(":")[0]
                diag_by_node[node] = diag_by_node.get(node, 0) + 1

        io.create_subscription(PointCloud2, "diver/spectra", on_spectra, STREAM_QOS)
        io.create_subscription(DiagnosticArray, "diver/track", on_track, STREAM_QOS)
        io.create_subscription(WrenchStamped, "cmd_thrust", on_cmd, COMMAND_QOS)
        io.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
        for n in (det, trk, srv, io):
            ex.add_node(n)
        end = time.monotonic() + 10.0
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)

        done = [0]
        inner = det.process

        def counted(msg):  # the worker thread calls det.process: count completions
            try:
                return inner(msg)
            finally:
                done[0] += 1

        det.process = counted
        rss0 = rss_kib()
        wall0 = time.monotonic()
        n_frames = int(math.ceil(bag_seconds / period))
        sent = 0
        max_queue = 0
        base = 1000.0
        last_pub = time.monotonic()
        lost = 0
        while sent < n_frames:
            if max_wall_s is not None and time.monotonic() - wall0 > max_wall_s:
                break
            max_queue = max(max_queue, len(det._queue))
            # one in the worker, at most one queued; and this process's own consumers
            # (the tracker, the counters here) no more than 2 spectra behind: the derived
            # streams keep the newest 5 (STREAM_QOS), so a harness that outpaced its own
            # executor under CPU load would count the overwritten ones as lost
            # (if they never catch up, a second later the gap is booked as lost and the
            # next frame goes: a real loss still shows in the counts)
            behind = det.frames_done - counts["spectra"] - lost > 2
            if behind and time.monotonic() - last_pub >= 1.0:
                lost, behind = det.frames_done - counts["spectra"], False
            if not behind and sent - done[0] - det.dropped < 2:
                k = sent % len(frames)
                loop = sent // len(frames)
                stamp = base + loop * loop_len + (stamps[k] - stamps[0])
                pub.publish(im.numpy_to_image(frames[k], "mono8",
                                              header=header_at(stamp, "camera")))
                sent += 1
                last_pub = time.monotonic()
            ex.spin_once(timeout_sec=0.002)
        # drain: let the last frames through the chain
        done_by = time.monotonic() + 5.0
        while time.monotonic() < done_by and (done[0] + det.dropped < sent
                                              or counts["track"] < counts["spectra"]):
            ex.spin_once(timeout_sec=0.01)
        for _ in range(50):
            ex.spin_once(timeout_sec=0.01)
        wall = time.monotonic() - wall0
        rss1 = rss_kib()
        expected_diag = 3 * int(wall)
        res = {
            "bag": str(bag),
            "frames_published": sent,
            "frames_processed": det.frames_done,
            "frames_bootstrapping": (sent - det.frames_done - det.dropped - det.rejected
                                     - det.unadopted),
            "bag_seconds": round(sent * period, 3),
            "wall_seconds": round(wall, 3),
            "frames_per_wall_second": round(sent / max(wall, 1e-9), 2),
            "rss_start_kib": rss0,
            "rss_end_kib": rss1,
            "rss_growth_kib": rss1 - rss0,
            "diagnostics_received": counts["diagnostics"],
            "diagnostics_expected": expected_diag,
            "diagnostics_by_node": diag_by_node,
            "messages": dict(counts),
            "track_states": bad["track_states"],
            "max_queue_length": max_queue,
            "queue_depth": det.node_params.config.queue_depth,
            "frames_dropped_queue_full": det.dropped,
            "frames_rejected_malformed": det.rejected,
            "frames_rejected_unadopted": det.unadopted,
            "spectra_rejected": trk.bad_spectra,
            "track_messages_rejected": srv.bad_tracks,
            "cmd_non_finite_or_out_of_range": bad["cmd_non_finite_or_out_of_range"],
        }
    finally:
        for n in (io, srv, trk, det):
            if n is not None:
                ex.remove_node(n)
                n.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)
    if print_report:
        print(format_report(res))
    return res


def format_report(res: dict) -> str:
    """``run_soak``'s result as the printed report (memory in MiB)."""
    mib = 1 / 1024
    return "\n".join([
        f"soak on {res['bag']} (SYNTHETIC footage, looped)",
        f"  frames: {res['frames_published']} published, {res['frames_processed']} processed "
        f"({res['frames_bootstrapping']} while bootstrapping)",
        f"  bag time: {res['bag_seconds']:.1f} s in {res['wall_seconds']:.1f} s wall "
        f"({res['frames_per_wall_second']:.1f} frames/s)",
        f"  memory (VmRSS): {res['rss_start_kib'] * mib:.1f} MiB -> "
        f"{res['rss_end_kib'] * mib:.1f} MiB (growth {res['rss_growth_kib'] * mib:+.1f} MiB)",
        f"  /diagnostics: {res['diagnostics_received']} received, ~{res['diagnostics_expected']}"
        f" expected ({res['diagnostics_by_node']})",
        f"  streams: {res['messages']}, track states {res['track_states']}",
        f"  detector queue: max {res['max_queue_length']} of {res['queue_depth']}, dropped "
        f"{res['frames_dropped_queue_full']}, rejected {res['frames_rejected_malformed']}; "
        f"spectra rejected {res['spectra_rejected']}, track rejected "
        f"{res['track_messages_rejected']}; bad commands {res['cmd_non_finite_or_out_of_range']}",
    ])
