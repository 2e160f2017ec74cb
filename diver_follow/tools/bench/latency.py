"""Image-to-thrust latency through the node processes, both shapes: three processes
(detector, tracker, servo) and the one-process follower."""

from __future__ import annotations

import importlib
import math
import os
import struct
import threading
import time
from pathlib import Path

import numpy as np

from diver_follow.footage import render_scene
from diver_follow.image import numpy_to_image
from diver_follow.stamps import NS_PER_S, ns_to_stamp
from diver_follow.tools.nodeprocs import CAMERA, ros_env, start_nodes, stop_nodes, wait_for
from diver_follow.tools.outputs import out_dir

from .common import one_core_env, say, table


def _stamp_of_cdr(data: bytes) -> int:
    """Header stamp (ns) of a serialized message whose first field is std_msgs/Header."""
    sec, nsec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
    return sec * NS_PER_S + nsec


SHAPES = {"three": ("detector", "tracker", "servo"), "one": ("follower",)}


def run_latency(quick: bool = False, rates=(10.0, 30.0), seconds: float | None = None,
                domain_id: int = 77, one_thread_nodes: bool = False, out=None,
                shape: str = "three") -> dict:
    """Camera publish -> /diver/spectra, /diver/track, /cmd_thrust through the node
    processes (``shape`` three: one process per node; one: the ``follower``, all three on
    one executor), wall clock (``time.time_ns``, one clock for this process and DDS).

    Per output message three times are kept: DDS's source timestamp (when the node wrote
    it), DDS's reception timestamp here, and when this process's callback ran. From them:
    ``topics`` (camera publish -> callback here, the headline numbers), ``topics_dds``
    (camera publish -> DDS reception here, without this process's own executor) and
    ``stage`` (each node's share: detector = spectra written - camera publish, tracker =
    track written - spectra written, servo = command written - track written, then
    delivery = command received - written, callback = callback - received). The detector's
    core time (its /diagnostics ``core_ms_median``) is reported beside, and subtracted in
    ``minus_core``. The node logs go to ``out`` (default ``./out/bench``)."""
    seconds = seconds or (6.0 if quick else 15.0)
    env = ros_env()
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if one_thread_nodes:
        env = one_core_env(env)
        env["OPENCV_FOR_THREADS_NUM"] = "1"
    for k in ("RMW_IMPLEMENTATION", "FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_DOMAIN_ID",
              "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        os.environ[k] = env[k]
    # deferred: rclpy fixes the RMW from os.environ (set just above) when first imported,
    # and the rest of the bench runs without ROS
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    topics = {"/diver/spectra": "sensor_msgs.msg.PointCloud2",
              "/diver/track": "diagnostic_msgs.msg.DiagnosticArray",
              "/cmd_thrust": "geometry_msgs.msg.WrenchStamped"}
    log_dir = out_dir("bench", out)
    say(f"   node logs: {log_dir}/")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    procs = {}
    stop = threading.Event()
    out: dict = {"size": "768x576", "encoding": "bgr8", "seconds": seconds, "shape": shape,
                 "domain_id": domain_id, "logs": str(log_dir), "rates": {}}
    ex = None
    try:
        node = rclpy.create_node("diver_follow_bench", context=ctx)
        pub = node.create_publisher(Image, CAMERA, QoSProfile(
            depth=5, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE))
        # stamp (ns) -> (DDS source timestamp, DDS reception timestamp, callback), ns
        arrivals: dict[str, dict[int, tuple[int, int, int]]] = {t: {} for t in topics}
        sub_qos = QoSProfile(depth=50, history=HistoryPolicy.KEEP_LAST,
                             reliability=ReliabilityPolicy.BEST_EFFORT)

        def hook(topic):
            box = arrivals[topic]

            def cb(data, info):
                now = time.time_ns()
                box.setdefault(_stamp_of_cdr(data), (int(info["source_timestamp"]),
                                                     int(info["received_timestamp"]), now))
            return cb

        diag: dict[str, dict] = {}

        def on_diag(msg):
            for st in msg.status:
                diag[st.name.split(":")[-1].strip()] = {kv.key: kv.value for kv in st.values}
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
        for t, ty in topics.items():
            mod, cls = ty.rsplit(".", 1)
            node.create_subscription(getattr(importlib.import_module(mod), cls), t, hook(t),
                                     sub_qos, raw=True)
        procs = start_nodes(env, log_dir, sim_time=False, names=SHAPES[shape],
                            extra={"servo": ["-p", "enabled_at_start:=true"],
                                   "follower": ["-p", "servo:enabled_at_start:=true"]})
        # (not the EventsExecutor: rclpy 7.1.6's fails on callbacks taking MessageInfo)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)

        def spin():
            while not stop.is_set() and ctx.ok():
                ex.spin_once(timeout_sec=0.05)
        th = threading.Thread(target=spin, daemon=True)
        th.start()
        ok = wait_for(lambda: pub.get_subscription_count() >= 1
                      and all(node.count_publishers(t) >= 1 for t in topics), 60.0)
        dead = [n for n, (p, _) in procs.items() if p.poll() is not None]
        if dead or not ok:
            out["error"] = (f"nodes did not come up ({', '.join(dead) or 'discovery timeout'})"
                            f"; see {log_dir}/*.log")
            say(f"   latency: {out['error']}")
            return out
        for rate in rates:
            for box in arrivals.values():
                box.clear()
            diag.clear()
            sent: dict[int, int] = {}
            period = 1.0 / rate
            n = int(round(seconds * rate))
            msgs = None                     # the previous rate's stream, before the next
            msgs = _camera_messages(Image, rate)
            cpu0 = {name: _cpu_s(p.pid) for name, (p, _) in procs.items()}
            t_next = time.perf_counter()
            for i in range(n):
                while True:
                    d = t_next - time.perf_counter()
                    if d <= 0:
                        break
                    time.sleep(min(d, 0.002) if d > 0.0025 else 0)
                t_next += period
                m = msgs[i % len(msgs)]
                ns = time.time_ns()
                m.header.stamp.sec, m.header.stamp.nanosec = ns_to_stamp(ns)
                sent[ns] = ns
                pub.publish(m)
            cpu1 = {name: _cpu_s(p.pid) for name, (p, _) in procs.items()}
            time.sleep(1.5)
            r = out["rates"][f"{rate:g}"] = _latency_stats(sent, arrivals, rate)
            r["node_cpu_ms_per_frame"] = {
                name: 1e3 * (cpu1[name] - cpu0[name]) / n for name, (p, _) in procs.items()}
            r["node_diagnostics"] = {k: dict(v) for k, v in diag.items()}
            core = _float(diag.get("detector", {}).get("core_ms_median"))
            r["detector_core_ms_median"] = core
            if core is not None:
                r["minus_core"] = {t: {k: s[k] - core for k in ("median_ms", "p99_ms")}
                                   for t, s in r["topics"].items()}
            time.sleep(2.5)  # > window_s: the detector starts afresh at the next rate
    finally:
        stop.set()
        codes = stop_nodes(procs) if procs else {}
        out["exit_codes"] = codes
        try:
            rclpy.shutdown(context=ctx)
        except Exception:
            pass
        if ex is not None:
            try:
                ex.shutdown()
            except Exception:
                pass
    _print_latency(out, one_thread_nodes)
    return out


#: the camera stream of the latency runs: this many seconds of a generated scene at the
#: publish rate, played forward then backward (the diver never jumps at the loop)
LOOP_S = 4.0


def _camera_messages(image_cls, rate: float) -> list:
    """sensor_msgs/Image messages of ``LOOP_S`` s of pool_across rendered at ``rate`` fps
    (the kick at its true frequency at every rate), as a forward-backward loop; each frame
    is kept only as its message's bytes."""
    n = max(2, int(round(LOOP_S * rate)))
    msgs = []
    for fr in render_scene("pool_across", seed=0, fps=rate, duration=n / rate,
                           size=(768, 576)):
        m = numpy_to_image(fr.image, "bgr8", msg=image_cls())
        m.header.frame_id = "camera"
        msgs.append(m)
    return msgs + msgs[-2:0:-1]


def _float(v) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _print_latency(out: dict, one_thread_nodes: bool = False) -> None:
    rows = []
    for rate, r in out["rates"].items():
        for t, label in (("/diver/spectra", "detector"), ("/diver/track", "+ tracker"),
                         ("/cmd_thrust", "image to thrust")):
            s = r["topics"].get(t)
            if s:
                rows.append([rate, label, s["median_ms"], s["p99_ms"], s["max_ms"], s["n"],
                             r["sent"]])
        s = r["topics_dds"].get("/cmd_thrust")
        if s:
            rows.append([rate, "  same, DDS reception", s["median_ms"], s["p99_ms"],
                         s["max_ms"], s["n"], ""])
        mc = (r.get("minus_core") or {}).get("/cmd_thrust")
        if mc:
            rows.append([rate, "  same, minus core", mc["median_ms"], mc["p99_ms"], "", "",
                         ""])
        for k, s in r["stage"].items():
            rows.append([rate, f"  stage {k}", s["median_ms"], s["p99_ms"], s["max_ms"],
                         s["n"], ""])
    where = ("the follower (3 nodes, 1 process)" if out.get("shape") == "one"
             else "3 node processes")
    table("5. end-to-end latency, 768x576 bgr8 Image published here -> message with that "
           f"header stamp received here, through {where} over Fast DDS (SHM), wall "
           "ms" + (" [1-thread nodes]" if one_thread_nodes else ""),
           ["fps", "path", "median", "p99", "max", "n", "sent"], rows)
    say("   stages from DDS source timestamps: detector = spectra written - image published, "
         "tracker/servo = own output written - input's writing; delivery = command received "
         "here - written; callback = this process's callback - reception. 'minus core' "
         "subtracts the detector's own core_ms_median (/diagnostics).")
    for rate, r in out["rates"].items():
        say(f"   {rate} fps, CPU time per camera frame in each node process (utime+stime): "
             + ", ".join(f"{k} {v:.2f} ms" for k, v in r["node_cpu_ms_per_frame"].items()))
        for name, kv in sorted(r.get("node_diagnostics", {}).items()):
            keep = {k: v for k, v in kv.items() if "ms" in k or "drop" in k or "rate" in k}
            if keep:
                say(f"   {rate} fps, /diagnostics {name}: "
                     + ", ".join(f"{k}={v}" for k, v in keep.items()))


def _cpu_s(pid: int) -> float:
    """utime + stime of a process (s), from /proc (NaN if unreadable)."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return math.nan


def _latency_stats(sent: dict[int, int], arrivals: dict[str, dict[int, tuple]],
                   rate: float) -> dict:
    """``sent``: stamp -> publish time (ns); ``arrivals``: topic -> stamp -> (DDS source
    timestamp, DDS reception timestamp, callback time), ns. See ``run_latency``."""
    def st(values):
        a = np.asarray(values, float)
        return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
                "max_ms": float(a.max()), "n": int(a.size)}

    res: dict = {"rate": rate, "sent": len(sent), "topics": {}, "topics_dds": {}, "stage": {}}
    for t, arr in arrivals.items():
        lat = [1e-6 * (arr[s][2] - sent[s]) for s in arr if s in sent]
        if lat:
            res["topics"][t] = st(lat)
            res["topics_dds"][t] = st([1e-6 * (arr[s][1] - sent[s]) for s in arr if s in sent])
    spectra, track, cmd = (arrivals.get(t, {}) for t in
                           ("/diver/spectra", "/diver/track", "/cmd_thrust"))
    parts = {
        "detector": [(spectra[s][0] - sent[s]) for s in spectra if s in sent],
        "tracker": [(track[s][0] - spectra[s][0]) for s in track if s in spectra and s in sent],
        "servo": [(cmd[s][0] - track[s][0]) for s in cmd if s in track and s in sent],
        "delivery": [(cmd[s][1] - cmd[s][0]) for s in cmd if s in sent],
        "callback": [(cmd[s][2] - cmd[s][1]) for s in cmd if s in sent],
    }
    for name, d in parts.items():
        if d:
            res["stage"][name] = st([1e-6 * v for v in d])
    return res
