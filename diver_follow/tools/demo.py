"""``diver-follow demo``: the deployment shape, end to end, on the shipped bag.

Starts ``detector``, ``tracker`` and ``servo`` as three separate processes talking over
DDS (Fast DDS with the shared-memory profile in ``config/fastdds_shm.xml``), replays the
default bag on bag time (``/clock``, ``use_sim_time``) with its compressed camera stream
decompressed to ``sensor_msgs/Image`` like a live camera, records the nodes' outputs to an
MCAP bag, shuts everything down, and reports: message counts per topic, acquisition time,
hit rate against the bag's ground truth, the thrust command range, per-stage latency, and
where the annotated video and the plot are. ``--sim`` runs the closed-loop simulator
instead of a bag.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message

from diver_follow.bags import BagError
from diver_follow.stamps import stamp_to_ns
from diver_follow.tools.demo_report import analyse, zeroed_line, zeroed_while_tracking
from diver_follow.tools.nodeprocs import (CAMERA, OUTPUTS, prepare_run, spin_until,
                                          start_nodes, stop_nodes, wait_for)
from diver_follow.tools.outputs import shipped_bag
from diver_follow.tools.replay import BagPlayer, TopicRecorder, msg_class

DEFAULT_OUT = "out/demo"


def default_bag() -> Path:
    """The shipped bags/pool from the installed share directory."""
    return shipped_bag("pool")


def run_demo(a) -> int:
    """``diver-follow demo`` on ``a.bag`` (default the shipped bags/pool) into ``a.out``;
    prints the report, returns 0 when every node answered and exited cleanly, else 1."""
    bag = Path(a.bag) if a.bag else default_bag()
    out = Path(a.out or DEFAULT_OUT)
    env, rec_path = prepare_run(out, "outputs")
    print(f"demo: bag {bag} (SYNTHETIC footage), output in {out}/")
    rclpy.init()
    player = recorder = None
    procs = {}
    spin_stop = threading.Event()
    try:
        # stamp of each camera frame -> wall time it was published, for latency
        sent: dict[int, float] = {}
        arrivals: dict[str, dict[int, list[float]]] = {t: {} for t in OUTPUTS}
        player = BagPlayer(bag, rate=a.rate, clock=True, decompress=True,
                           on_image_sent=lambda m: sent.__setitem__(_stamp_ns(m),
                                                                    time.monotonic()))
        topics = dict(OUTPUTS, **({CAMERA: "sensor_msgs/msg/Image"}
                                  if getattr(a, "record_camera", False) else {}))
        recorder = TopicRecorder(rec_path, topics, on_message=_arrival_logger(arrivals))
        raw_pub = next(iter(player.raw_pubs.values()), None)
        if raw_pub is None:
            raise BagError(f"{bag}: no CompressedImage camera topic to replay as {CAMERA}")
        procs = start_nodes(env, out, extra={"servo": ["-p", "enabled_at_start:=true"]})
        ex = SingleThreadedExecutor()
        ex.add_node(recorder)
        ex.add_node(player)
        spinner = threading.Thread(target=spin_until, args=(ex, spin_stop), daemon=True)
        spinner.start()
        ok = wait_for(lambda: raw_pub.get_subscription_count() >= 1
                      and all(recorder.count_publishers(t) >= 1 for t in OUTPUTS), 60.0)
        dead = [n for n, (p, _) in procs.items() if p.poll() is not None]
        if dead or not ok:
            print(f"demo: nodes did not come up ({', '.join(dead) or 'discovery timeout'}); "
                  f"see {out}/*.log", file=sys.stderr)
            return 1
        print("demo: detector, tracker, servo running as 3 processes; replaying ...")
        t0 = time.monotonic()
        stats = player.play()
        time.sleep(1.0)  # let the last frames through the pipeline
        wall = time.monotonic() - t0
    finally:
        spin_stop.set()
        codes = stop_nodes(procs) if procs else {}
        counts = recorder.close() if recorder is not None else {}
        if player is not None:
            player.close()
        for n in (player, recorder):
            if n is not None:
                n.destroy_node()
        rclpy.try_shutdown()
    return report(bag, out, rec_path, stats, counts, codes, sent, arrivals, wall)


def _stamp_ns(msg) -> int:
    return stamp_to_ns(msg.header.stamp)


def _arrival_logger(arrivals):
    """on_message hook: the wall arrival time of each output, by its header stamp."""
    classes = {t: msg_class(ty) for t, ty in OUTPUTS.items()}

    def on_message(topic, data):
        if topic not in classes:
            return   # the camera, when it is recorded: no latency to take
        now = time.monotonic()
        try:
            m = deserialize_message(data, classes[topic])
        except Exception:  # unreadable: it was still recorded and counted
            return
        arrivals[topic].setdefault(_stamp_ns(m), []).append(now)
    return on_message


def _latency(sent, arr, after=None) -> dict | None:
    """Per frame stamp: output arrival - frame publish (ms). With ``after``, only outputs
    that arrived after that stage's output for the same frame (the servo's timer also
    stamps commands with the clock, which under sim time equals a frame stamp)."""
    lat = []
    for s, times in arr.items():
        if s not in sent:
            continue
        if after is not None:
            if s not in after:
                continue
            times = [t for t in times if t >= after[s][0]]
        if times:
            lat.append(1e3 * (times[0] - sent[s]))
    if not lat:
        return None
    lat = np.asarray(lat)
    return {"median_ms": float(np.median(lat)), "p99_ms": float(np.percentile(lat, 99)),
            "n": int(lat.size)}


def report(bag, out, rec_path, stats, counts, codes, sent, arrivals, wall) -> int:
    """Print the demo's report (counts, ``demo_report.analyse``, latency in ms, exit
    codes); 0 if the spectra, track and thrust topics all carried messages, the servo
    zeroed no command while tracking, and every node exited cleanly, else 1."""
    print("\n=== diver-follow demo ===")
    print(f"replayed {bag}: " + ", ".join(f"{t} {n}" for t, n in stats.published.items())
          + f" messages in {wall:.1f} s")
    print(f"camera frames sent as sensor_msgs/Image on {CAMERA}: {len(sent)}")
    print("messages received over DDS from the node processes (recorded to "
          f"{rec_path}):")
    for t in OUTPUTS:
        print(f"  {t}: {counts.get(t, 0)}")
    res = analyse(bag, rec_path, out)
    for line in res["lines"]:
        print(line)
    print("latency, camera frame published -> output received (wall clock, ms):")
    for t, label, after in (("/diver/spectra", "detector", None),
                            ("/diver/track", "detector+tracker", None),
                            ("/cmd_thrust", "image to thrust", arrivals["/diver/track"])):
        lt = _latency(sent, arrivals[t], after)
        if lt:
            print(f"  {label:17s} median {lt['median_ms']:.1f}  p99 {lt['p99_ms']:.1f} "
                  f"(n={lt['n']})")
    zeroed = zeroed_while_tracking(rec_path)
    print(zeroed_line(zeroed))
    print("node exit codes: " + ", ".join(f"{n}={c}" for n, c in codes.items()))
    needed = ("/diver/spectra", "/diver/track", "/cmd_thrust")  # position: only if tracked
    ok = (all(counts.get(t, 0) > 0 for t in needed) and zeroed == 0
          and all(c in (0, -2, 130) for c in codes.values()))
    print("demo: OK" if ok else "demo: FAILED (see the logs in the output folder)")
    return 0 if ok else 1


def finite(v) -> bool:
    """True for a number that is not None, NaN or infinite."""
    return v is not None and math.isfinite(v)
