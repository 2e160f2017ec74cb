"""``diver-follow demo --sim``: the closed loop. The simulator renders SYNTHETIC frames
from a camera moved by the servo's thrust commands; detector, tracker, servo and sim run
as four processes over DDS. Reports how well the robot kept the diver in view."""

from __future__ import annotations

import math
import sys
import threading
import time
from pathlib import Path

import numpy as np

from diver_follow.demo import OUTPUTS, _spin, prepare_run, start_nodes, stop_nodes, wait_for

SIM_TOPICS = dict(OUTPUTS, **{"/ground_truth": "diagnostic_msgs/msg/DiagnosticArray"})


def run_sim_demo(a) -> int:
    out = Path(a.out)
    duration = a.duration or 30.0
    env, rec_path = prepare_run(out, "sim_outputs")
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from diver_follow.replay import TopicRecorder

    print(f"demo --sim: closed loop on SYNTHETIC scene, {duration:g} s, output in {out}/")
    rclpy.init()
    procs, recorder = {}, None
    stop = threading.Event()
    try:
        recorder = TopicRecorder(rec_path, SIM_TOPICS)
        procs = start_nodes(env, out, extra={"servo": ["-p", "enabled_at_start:=true"]},
                            sim_time=False, names=("detector", "tracker", "servo", "sim"))
        ex = SingleThreadedExecutor()
        ex.add_node(recorder)
        th = threading.Thread(target=_spin, args=(ex, stop), daemon=True)
        th.start()
        ok = wait_for(lambda: all(recorder.count_publishers(t) >= 1 for t in SIM_TOPICS), 60)
        if not ok:
            print(f"demo --sim: nodes did not come up; see {out}/*.log", file=sys.stderr)
            return 1
        print("demo --sim: sim, detector, tracker, servo running as 4 processes ...")
        time.sleep(duration)
    finally:
        stop.set()
        codes = stop_nodes(procs) if procs else {}
        counts = recorder.close() if recorder is not None else {}
        if recorder is not None:
            recorder.destroy_node()
        rclpy.try_shutdown()
    return report(rec_path, counts, codes)


def report(rec_path, counts, codes) -> int:
    from diver_follow import wire
    from diver_follow.demo_report import read_messages, thrust_summary

    print("\n=== diver-follow demo --sim ===")
    for t in SIM_TOPICS:
        print(f"  {t}: {counts.get(t, 0)} messages")
    err, inview, stamps = [], [], []
    for _, msg in read_messages(rec_path, "/ground_truth"):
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
    print("node exit codes: " + ", ".join(f"{n}={c}" for n, c in codes.items()))
    ok = all(counts.get(t, 0) > 0 for t in ("/diver/spectra", "/diver/track", "/cmd_thrust",
                                            "/ground_truth"))
    print("demo --sim: OK" if ok else "demo --sim: FAILED")
    return 0 if ok else 1
