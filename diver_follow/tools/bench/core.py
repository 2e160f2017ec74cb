"""Per-stage cost of the detector core, the tracker and the servo, and the floor (reading
and reducing the frame), measured in a one-core child process (``run_core_subprocess``)."""

from __future__ import annotations

import cProfile
import json
import math
import os
import pstats
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from diver_follow import image as im
from diver_follow import wire
from diver_follow.control import Estimate, ServoController, default_config
from diver_follow.footage import render_scene
from diver_follow.image import to_luminance
from diver_follow.pipeline import candidates_from_spectra
from diver_follow.detector import DetectorConfig, DirectionalDetector
from diver_follow.tracking import Candidate, DiverTracker

from .common import (ENCODINGS, QUICK_SIZES, SIZES, STAGES, THREAD_VARS, one_core_env, say,
                     table)


def _proc_kb(key: str) -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return float(line.split()[1])
    except OSError:
        pass
    return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def _reset_peak() -> None:
    try:
        with open("/proc/self/clear_refs", "w") as fh:  # "5" resets VmHWM (Linux)
            fh.write("5")
    except OSError:
        pass


class _Msg:
    """A sensor_msgs/Image-shaped object (what ``image.to_luminance`` reads)."""

    __slots__ = ("height", "width", "encoding", "is_bigendian", "step", "data")

    def __init__(self, img, encoding: str):
        self.height, self.width = img.shape[:2]
        self.encoding = encoding
        self.is_bigendian = 0
        self.step = img.strides[0]
        self.data = img.tobytes()


def render_frames(size, n: int, scene: str = "pool_across", fps: float = 10.0):
    """``n`` generated frames of ``scene`` rendered at ``fps`` (seed 0)."""
    return [f.image for f in render_scene(scene, seed=0, fps=fps, duration=n / fps,
                                          size=tuple(size))]


def _messages(bgr_frames, encoding: str):
    if encoding == "mono8":
        return [_Msg(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY), "mono8") for f in bgr_frames]
    return [_Msg(f, "bgr8") for f in bgr_frames]


def _stats(samples) -> dict:
    a = np.asarray(samples, float) * 1e3
    return {"mean_ms": float(a.mean()), "median_ms": float(np.median(a)),
            "p99_ms": float(np.percentile(a, 99))}


def measure_pipeline(msgs, cfg=None, frames: int = 100, fps: float = 10.0,
                     skip: int = 5) -> dict:
    """Feed messages (looped) through to_luminance -> detector -> candidates -> tracker ->
    servo; median ms per stage over ``frames`` frames after the first full window."""
    det = DirectionalDetector(cfg or DetectorConfig())
    trk = DiverTracker()
    servo = ServoController(default_config(enabled_at_start=True))
    w, h = msgs[0].width, msgs[0].height
    keys = STAGES + ("candidates", "tracker", "servo")
    acc = {k: [] for k in keys}
    core, ncand = [], []
    pc, cpu = time.perf_counter, time.process_time
    core_cpu, total_cpu, total_wall = [], [], []
    extra: list[str] = []
    _reset_peak()
    rss0 = _proc_kb("VmRSS")
    i = got = 0
    limit = 50 * (frames + skip) + 2000
    while got < frames + skip and i < limit:
        msg = msgs[i % len(msgs)]
        stamp = 100.0 + i / fps
        i += 1
        c0, t0 = cpu(), pc()
        lum = to_luminance(msg)
        t1 = pc()
        r = det.process(lum, stamp)
        t2, c2 = pc(), cpu()
        if r is None:
            continue
        cands = candidates_from_spectra(r)
        t3 = pc()
        est = trk.step(stamp, cands, image_size=(w, h))
        t4 = pc()
        vx, vy = (float(v) for v in np.asarray(est.velocity, float)[:2])
        servo.update(stamp + 0.002, Estimate(stamp=stamp, state=est.state, x=est.x, y=est.y,
                                             image_w=w, image_h=h, vx=vx, vy=vy))
        t5, c5 = pc(), cpu()
        got += 1
        if got <= skip:
            continue
        acc["to_luminance"].append(t1 - t0)
        for k, v in det.timing.items():
            if k == "total":
                continue
            if k not in acc:             # a stage the detector added since
                acc[k], extra = [0.0] * len(core), extra + [k]
            acc[k].append(v)
        acc["candidates"].append(t3 - t2)
        acc["tracker"].append(t4 - t3)
        acc["servo"].append(t5 - t4)
        core.append(t2 - t0)
        core_cpu.append(c2 - c0)
        total_cpu.append(c5 - c0)
        total_wall.append(t5 - t0)
        ncand.append(len(cands))
    if not core:
        raise RuntimeError("the detector produced no result (window never filled)")
    # medians: robust to other processes sharing the machine (the mean is kept too)
    # Frames/s on one core from the process CPU time (what the frame costs one core even
    # when other processes preempt us); wall-clock medians beside it.
    stages = {k: float(np.median(v)) * 1e3 for k, v in acc.items()}
    core_ms = float(np.median(core_cpu)) * 1e3
    total_ms = float(np.median(total_cpu)) * 1e3
    ops = det.operators()
    return {"stages_ms": stages, "extra_stages": extra,
            "core_ms": core_ms, "core_fps": 1e3 / core_ms,
            "core_wall_ms": float(np.median(core)) * 1e3,
            "core_wall_mean_ms": float(np.mean(core)) * 1e3,
            "core_wall_p99_ms": float(np.percentile(core, 99)) * 1e3,
            "total_ms": total_ms, "total_fps": 1e3 / total_ms,
            "total_wall_ms": float(np.median(total_wall)) * 1e3,
            "operators": int(ops["direction"].size) if ops else 0,
            "work_size": list(getattr(det._geo, "work_size", (0, 0))),
            "candidates_mean": float(np.mean(ncand)), "frames": len(core),
            "peak_rss_mb": _proc_kb("VmHWM") / 1024.0,
            "base_rss_mb": rss0 / 1024.0,
            "peak_over_base_mb": max(_proc_kb("VmHWM") - rss0, 0.0) / 1024.0,
            "rss_growth_mb": max(_proc_kb("VmRSS") - rss0, 0.0) / 1024.0}


def measure_floor(msgs, work_width: int, frames: int = 100) -> dict:
    """What no implementation can skip: the frame's bytes as an array, colour -> grey,
    cv2.resize(INTER_AREA) to the working size (process CPU time, medians; wall beside)."""
    w, h = msgs[0].width, msgs[0].height
    ww = int(work_width)
    wh = max(1, int(round(h * ww / w)))
    t_read, t_col, t_red, t_wall, t_tot = [], [], [], [], []
    cpu, wall = time.process_time, time.perf_counter
    for i in range(frames + 5):
        m = msgs[i % len(msgs)]
        w0 = wall()
        t0 = cpu()
        ch = 3 if m.encoding == "bgr8" else 1
        arr = np.frombuffer(m.data, np.uint8).reshape(h, w, ch) if ch == 3 else \
            np.frombuffer(m.data, np.uint8).reshape(h, w)
        t1 = cpu()
        gray = cv2.cvtColor(arr, cv2.COLOR_BGR2GRAY) if ch == 3 else arr
        t2 = cpu()
        cv2.resize(gray, (ww, wh), interpolation=cv2.INTER_AREA)
        t3 = cpu()
        w3 = wall()
        if i >= 5:
            t_wall.append(w3 - w0)
            t_tot.append(t3 - t0)
            t_read.append(t1 - t0)
            t_col.append(t2 - t1)
            t_red.append(t3 - t2)
    parts = {"read_ms": float(np.median(t_read)) * 1e3,
             "colour_ms": float(np.median(t_col)) * 1e3,
             "resize_ms": float(np.median(t_red)) * 1e3}
    parts["floor_ms"] = float(np.median(t_tot)) * 1e3
    parts["floor_wall_ms"] = float(np.median(t_wall)) * 1e3
    parts["work_size"] = [ww, wh]
    return parts


def measure_tracker_servo(steps: int = 300, n_cand: int = 3) -> dict:
    """``DiverTracker.step`` with ``n_cand`` candidates (one a consistent diver, the rest
    clutter) and ``ServoController.update`` on a tracking estimate, isolated."""
    rng = np.random.default_rng(0)
    freqs = np.arange(1, 11) * 0.5
    spec = np.exp(-0.5 * ((freqs - 1.5) / 0.4) ** 2) + 0.05
    trk = DiverTracker()
    servo = ServoController(default_config(enabled_at_start=True))
    tt, ts = [], []
    pc = time.perf_counter
    for i in range(steps + 20):
        t = 100.0 + i / 10.0
        cands = [Candidate(x=300 + 40 * math.sin(0.2 * t), y=280 + 3 * rng.standard_normal(),
                           score=8.0, direction=1, velocity=(1.0, 0.0), kick_hz=1.5,
                           spectrum=spec, freqs=freqs)]
        cands += [Candidate(x=float(rng.uniform(0, 768)), y=float(rng.uniform(0, 576)),
                            score=3.5, direction=int(rng.integers(0, 17)), kick_hz=1.2,
                            spectrum=spec[::-1].copy(), freqs=freqs)
                  for _ in range(n_cand - 1)]
        t0 = pc()
        est = trk.step(t, cands, image_size=(768, 576))
        t1 = pc()
        servo.update(t + 0.002, Estimate(stamp=t, state=est.state, x=est.x, y=est.y,
                                         image_w=768, image_h=576))
        t2 = pc()
        if i >= 20:
            tt.append(t1 - t0)
            ts.append(t2 - t1)
    return {"candidates": n_cand, "tracker": _stats(tt), "servo": _stats(ts),
            "final_state": trk.state}


def measure_wire(bgr_frames, frames: int = 50) -> dict | None:
    """What a node adds around the core, per message (rclpy serialisation of the Image,
    ``image.luminance_of`` on the deserialised message, ``wire.encode_spectra`` +
    serialisation, deserialisation + ``wire.decode_spectra`` in the tracker)."""
    try:  # deferred and optional: the core bench runs without ROS
        from rclpy.serialization import deserialize_message, serialize_message
        from sensor_msgs.msg import Image, PointCloud2
        from std_msgs.msg import Header
    except ImportError as exc:
        return {"error": f"rclpy not importable: {exc}"}
    msgs = [im.numpy_to_image(f, "bgr8", msg=Image()) for f in bgr_frames]
    raw = [serialize_message(m) for m in msgs]
    dec = [deserialize_message(r, Image) for r in raw]
    det = DirectionalDetector()
    res = None
    for i in range(200):
        res = det.process(cv2.cvtColor(bgr_frames[i % len(bgr_frames)], cv2.COLOR_BGR2GRAY),
                          100.0 + i / 10.0) or res
        if res is not None and i > 40:
            break
    pc2 = wire.encode_spectra(res, Header())
    praw = serialize_message(pc2)
    pdec = deserialize_message(praw, PointCloud2)
    n = len(msgs)
    jobs = {
        "Image serialize (publisher)": lambda i: serialize_message(msgs[i % n]),
        "Image deserialize (detector node)": lambda i: deserialize_message(raw[i % n], Image),
        "image.luminance_of (rclpy Image)": lambda i: im.luminance_of(dec[i % n]),
        "wire.encode_spectra": lambda i: wire.encode_spectra(res, Header()),
        "PointCloud2 serialize": lambda i: serialize_message(pc2),
        "PointCloud2 deserialize (tracker node)": lambda i: deserialize_message(praw,
                                                                                PointCloud2),
        "wire.decode_spectra": lambda i: wire.decode_spectra(pdec),
    }
    out = {}
    for name, fn in jobs.items():
        ts = []
        for i in range(frames + 3):
            t0 = time.perf_counter()
            fn(i)
            ts.append(time.perf_counter() - t0)
        out[name] = float(np.median(ts[3:])) * 1e3
    out["spectra_bytes"] = len(praw)
    out["image_bytes"] = len(raw[0])
    return out


def profile_detector(msgs, frames: int = 40, top: int = 10) -> dict:
    """cProfile of to_luminance + DirectionalDetector.process: the functions with the most
    own time, ms per frame (profiler overhead included)."""
    det = DirectionalDetector()
    i = 0
    while det.process(to_luminance(msgs[i % len(msgs)]), 100.0 + i / 10.0) is None:
        i += 1
    prof = cProfile.Profile()
    prof.enable()
    for j in range(frames):
        det.process(to_luminance(msgs[(i + j) % len(msgs)]), 100.0 + (i + j + 1) / 10.0)
    prof.disable()
    st = pstats.Stats(prof)

    def name(key):
        fname, _, func = key
        return f"{Path(fname).name}:{func}" if fname != "~" else func

    def ours(key):
        path = key[0].replace("\\", "/")
        return "/diver_follow/detector/" in path or path.endswith("/diver_follow/image.py")

    def via_of(key):
        for _ in range(4):      # up through numpy's wrappers to our function
            callers = st.stats.get(key, (0, 0, 0, 0, {}))[4]
            if not callers:
                return None
            key = max(callers.items(), key=lambda kv: kv[1][3])[0]
            if ours(key):
                return key
        return key

    rows = []
    for key, (_, ncalls, tt, ct, _callers) in st.stats.items():
        via = via_of(key)
        rows.append({"function": name(key), "via": name(via) if via else "",
                     "own_ms": 1e3 * tt / frames, "cum_ms": 1e3 * ct / frames,
                     "calls": ncalls / frames,
                     "ours": ours(key)})
    own = sorted(rows, key=lambda r: -r["own_ms"])[:top]
    cum = sorted((r for r in rows if r["ours"]), key=lambda r: -r["cum_ms"])[:top]
    return {"own": own, "cum": cum}


def core_bench(quick: bool = False) -> dict:
    """Items 1-3 (run inside the one-core subprocess)."""
    cv2.setNumThreads(1)
    sizes = QUICK_SIZES if quick else SIZES
    n_render, n_meas = (24, 30) if quick else (60, 150)
    t0 = time.perf_counter()
    frames = {s: render_frames(s, n_render) for s in sizes}
    out: dict = {"frames_rendered": n_render, "frames_measured": n_meas,
                 "render_s": time.perf_counter() - t0, "threads": {
                     "cv2": cv2.getNumThreads(), **{k: os.environ.get(k) for k in THREAD_VARS}},
                 "per_size": []}
    base = DetectorConfig()
    for s in sizes:
        for enc in ENCODINGS:
            msgs = _messages(frames[s], enc)
            p = measure_pipeline(msgs, base, frames=n_meas)
            f = measure_floor(msgs, base.work_width, frames=n_meas)
            p.update({"size": f"{s[0]}x{s[1]}", "encoding": enc, "floor": f,
                      "floor_ratio": p["core_ms"] / f["floor_ms"]})
            out["per_size"].append(p)
    ref = (768, 576) if (768, 576) in frames else sizes[-1]
    msgs = _messages(frames[ref], "bgr8")
    if quick:
        variants = [("default", {}), ("num_angles", {"num_angles": 4}),
                    ("window_s", {"window_s": 1.0})]
    else:
        variants = [("default", {})]
        variants += [("num_angles", {"num_angles": v}) for v in (4, 16)]
        variants += [("anchors", {"anchors_x": ax, "anchors_y": ay})
                     for ax, ay in ((6, 5), (24, 18))]
        variants += [("window_s", {"window_s": v}) for v in (1.0, 4.0)]
        variants += [("work_width", {"work_width": v}) for v in (96, 384)]
    out["scaling_size"] = f"{ref[0]}x{ref[1]} bgr8"
    out["scaling"] = []
    for name, over in variants:
        cfg = DetectorConfig(**{**base.__dict__, **over})
        cfg.check()
        p = measure_pipeline(msgs, cfg, frames=max(20, n_meas // 2))
        p.update({"vary": name, "value": ", ".join(f"{k}={v}" for k, v in over.items())
                  or "defaults"})
        out["scaling"].append(p)
    out["tracker_servo"] = measure_tracker_servo(steps=60 if quick else 300)
    out["wire"] = measure_wire(frames[ref], frames=15 if quick else 60)
    out["profile"] = profile_detector(msgs, frames=10 if quick else 60)
    out["peak_rss_mb"] = _proc_kb("VmHWM") / 1024.0
    out["max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def print_core(c: dict) -> None:
    """Print tables 1-3 (and 1b-1d) of ``core_bench``'s result."""
    extra = sorted({k for p in c["per_size"] for k in p.get("extra_stages", ())})
    stages = list(STAGES) + extra
    rows = []
    for p in c["per_size"]:
        st = p["stages_ms"]
        rows.append([p["size"], p["encoding"], p["operators"]] + [st.get(k) for k in stages]
                    + [p["core_wall_ms"], p["core_ms"], p["core_fps"], st["candidates"],
                       st["tracker"], st["servo"], p["total_fps"], p["peak_rss_mb"],
                       p["peak_over_base_mb"]])
    table(f"1. per-stage cost, ms/frame, one thread (medians of {c['frames_measured']} frames "
           "after the first full window; pool_across frames, 10 fps stamps). Stages: wall "
           "clock (the detector's own timing); core = to_luminance + DirectionalDetector.process"
           ", wall and process CPU time; f/s from CPU time; all = core + candidates + tracker"
           " + servo", ["size", "enc", "K"] + [s[:8] for s in stages]
           + ["core wall", "core cpu", "core f/s", "cands", "tracker", "servo", "all f/s",
              "peakRSS MB", "+MB"], rows)
    say("   peakRSS = the benchmark process's peak while running that row (all rendered "
         "frames resident); +MB = peak above the RSS before the detector was created")
    rows = [[p["size"], p["encoding"], "x".join(map(str, p["floor"]["work_size"])),
             p["floor"]["read_ms"], p["floor"]["colour_ms"], p["floor"]["resize_ms"],
             p["floor"]["floor_ms"], 1e3 / p["floor"]["floor_ms"], p["core_ms"],
             p["floor_ratio"]] for p in c["per_size"]]
    table("2. floor: read + colour->grey + cv2.resize(INTER_AREA) to the working size, "
           "ms/frame CPU", ["size", "enc", "work", "read", "colour", "resize", "floor",
                            "floor f/s", "detector", "det/floor"], rows)
    rows = [[p["vary"], p["value"], p["operators"]] + [p["stages_ms"][k] for k in STAGES[2:]]
            + [p["core_wall_ms"], p["core_ms"], p["core_fps"]] for p in c["scaling"]]
    table(f"3. scaling at {c['scaling_size']} (one thread, ms/frame; stages wall, core wall "
           "and CPU)", ["vary", "value", "K", *STAGES[2:], "core wall", "core cpu",
                        "core f/s"], rows)
    ts = c["tracker_servo"]
    say(f"\n   isolated: DiverTracker.step ({ts['candidates']} candidates, "
         f"{ts['final_state']}) mean {ts['tracker']['mean_ms']:.3f} ms, p99 "
         f"{ts['tracker']['p99_ms']:.3f} ms; ServoController.update mean "
         f"{ts['servo']['mean_ms']:.3f} ms, p99 {ts['servo']['p99_ms']:.3f} ms")
    w = c.get("wire") or {}
    if "error" in w:
        say(f"   node overhead: {w['error']}")
    elif w:
        table(f"1b. per message around the core ({c['scaling_size']}; Image "
               f"{w['image_bytes']} B, spectra {w['spectra_bytes']} B), ms",
               ["step", "ms"], [[k, v] for k, v in w.items() if not k.endswith("_bytes")])
    table("1c. profile of to_luminance + DirectionalDetector.process at "
           f"{c['scaling_size']} (cProfile, ms per frame, profiler overhead included): "
           "most own time", ["function", "called from", "own ms", "cum ms", "calls/frame"],
           [[r["function"], r["via"], r["own_ms"], r["cum_ms"], r["calls"]]
            for r in c["profile"]["own"]])
    table("1d. the same, detector package / image.py functions by cumulative time",
           ["function", "cum ms", "own ms", "calls/frame"],
           [[r["function"], r["cum_ms"], r["own_ms"], r["calls"]]
            for r in c["profile"]["cum"]])
    say(f"   peak RSS of the benchmark process {c['max_rss_mb']:.0f} MB (rendered frames "
         "included)")


def run_core_subprocess(quick: bool) -> dict:
    """``core_bench`` in a one-core child process (``one_core_env``); its result."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "core.json"
        cmd = [sys.executable, "-m", "diver_follow.tools.bench", "--core", str(out)]
        if quick:
            cmd.append("--quick")
        subprocess.run(cmd, env=one_core_env(), check=True)
        return json.loads(out.read_text())
