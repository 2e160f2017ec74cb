"""``diver-follow bench``: what the pipeline costs, against the floor and against peers.

One run measures and prints, as it goes:

1. per-stage cost of the detector core (``image.to_luminance`` on a sensor_msgs/Image-shaped
   object, validation, reduction + Gaussian sampling, trajectory gather, DFT, scoring), the
   candidate conversion, ``DiverTracker.step`` and ``ServoController.update`` at 320x240,
   640x480, 768x576 and 1280x720 for mono8 and bgr8, frames/s on ONE core and peak RSS;
2. the floor: reading the frame and reducing it to the detector's working size (colour
   conversion + ``cv2.resize(INTER_AREA)``) and the ratio detector / floor;
3. how the cost grows with ``num_angles``, ``anchors_x`` x ``anchors_y``, ``window_s`` and
   ``work_width``;
4. peers: OpenCV's KCF, CSRT and MIL (contrib build, in a separate venv, ``bench_venv()``,
   made only by ``diver-follow bench --peers-setup``; without it they are skipped)
   initialised on the ground-truth box, on the same generated scenes as our offline
   pipeline: frames/s and hit rate;
5. end-to-end latency through the three DDS node processes, camera publish -> thrust.

Items 1-3 run in a subprocess with every BLAS/OpenMP pool and OpenCV at one thread (the
variables have to be set before numpy loads). Frames are rendered once up front by
``diver_follow.footage.render_scene`` and are not timed. ``run_bench`` returns everything
as a JSON-able dict (``diver-follow bench --json``).
"""

from __future__ import annotations

import cProfile
import importlib
import json
import math
import os
import platform
import pstats
import resource
import struct
import subprocess
import sys
import tempfile
import threading
import time
from importlib import metadata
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
from diver_follow.tools.evaluate import evaluate, truth_frames
from diver_follow.tools.nodeprocs import CAMERA, ros_env, start_nodes, stop_nodes, wait_for
from diver_follow.tools.offline import run_frames
from diver_follow.tools.outputs import out_dir, user_cache
from diver_follow.tracking import Candidate, DiverTracker

ROOT = Path(__file__).resolve().parents[2]
BENCH_VENV_ENV = "DIVER_FOLLOW_BENCH_VENV"
SIZES = ((320, 240), (640, 480), (768, 576), (1280, 720))
QUICK_SIZES = ((320, 240), (768, 576))
ENCODINGS = ("mono8", "bgr8")
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
               "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "BLIS_NUM_THREADS")
PEER_SCENES = ("pool_across", "ocean_diagonal", "two_divers")
PEERS = ("MOSSE", "KCF", "CSRT", "MIL")
STAGES = ("to_luminance", "convert", "reduce", "gather", "fft", "score")
TARGETS = {"detector_fps": 500.0, "floor_ratio": 4.0, "kcf_speedup": 10.0,
           "csrt_speedup": 30.0,
           # image to thrust at 30 fps (ms), per shape: one process / three processes
           "latency": {"one": (5.0, 10.0), "three": (12.0, 20.0)}}


def _say(text: str = "") -> None:
    print(text, flush=True)


def _table(title: str, header: list[str], rows: list[list]) -> None:
    cells = [[_fmt(c) for c in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h)
              for i, h in enumerate(header)]
    _say(f"\n{title}")
    _say("  " + "  ".join(h.rjust(w) for h, w in zip(header, widths)))
    for r in cells:
        _say("  " + "  ".join(c.rjust(w) for c, w in zip(r, widths)))


def _fmt(v) -> str:
    if isinstance(v, float):
        if not math.isfinite(v):
            return "n/a"
        return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}" if abs(v) < 1000 else f"{v:.0f}"
    return "n/a" if v is None else str(v)


def _pct(v) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{100 * v:.1f}%"


def one_core_env(env: dict | None = None) -> dict:
    """``env`` (default this process's) with every BLAS/OpenMP pool at one thread and
    the source tree first on ``PYTHONPATH``: the environment of the measuring children."""
    env = dict(os.environ if env is None else env)
    for k in THREAD_VARS:
        env[k] = "1"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def machine() -> dict:
    """CPU model, core count, platform, Python version and the 1/5/15-min load average."""
    model = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = list(os.getloadavg())
    except OSError:
        load = []
    return {"platform": platform.platform(), "python": platform.python_version(),
            "cpu": model, "cores": os.cpu_count() or 0, "loadavg_at_start": load}


# ------------------------------------------------------------------- in-process helpers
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


def _frames(size, n: int, scene: str = "pool_across"):
    return [f.image for f in render_scene(scene, seed=0, fps=10.0, duration=n / 10.0,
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
    msgs = []
    for f in bgr_frames:
        m = Image()
        m.height, m.width = f.shape[:2]
        m.encoding, m.step = "bgr8", f.shape[1] * 3
        m.data = f.tobytes()
        msgs.append(m)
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
    frames = {s: _frames(s, n_render) for s in sizes}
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
    _table(f"1. per-stage cost, ms/frame, one thread (medians of {c['frames_measured']} frames "
           "after the first full window; pool_across frames, 10 fps stamps). Stages: wall "
           "clock (the detector's own timing); core = to_luminance + DirectionalDetector.process"
           ", wall and process CPU time; f/s from CPU time; all = core + candidates + tracker"
           " + servo", ["size", "enc", "K"] + [s[:8] for s in stages]
           + ["core wall", "core cpu", "core f/s", "cands", "tracker", "servo", "all f/s",
              "peakRSS MB", "+MB"], rows)
    _say("   peakRSS = the benchmark process's peak while running that row (all rendered "
         "frames resident); +MB = peak above the RSS before the detector was created")
    rows = [[p["size"], p["encoding"], "x".join(map(str, p["floor"]["work_size"])),
             p["floor"]["read_ms"], p["floor"]["colour_ms"], p["floor"]["resize_ms"],
             p["floor"]["floor_ms"], 1e3 / p["floor"]["floor_ms"], p["core_ms"],
             p["floor_ratio"]] for p in c["per_size"]]
    _table("2. floor: read + colour->grey + cv2.resize(INTER_AREA) to the working size, "
           "ms/frame CPU", ["size", "enc", "work", "read", "colour", "resize", "floor",
                            "floor f/s", "detector", "det/floor"], rows)
    rows = [[p["vary"], p["value"], p["operators"]] + [p["stages_ms"][k] for k in STAGES[2:]]
            + [p["core_wall_ms"], p["core_ms"], p["core_fps"]] for p in c["scaling"]]
    _table(f"3. scaling at {c['scaling_size']} (one thread, ms/frame; stages wall, core wall "
           "and CPU)", ["vary", "value", "K", "reduce", "gather", "fft", "score", "core wall",
                        "core cpu", "core f/s"], rows)
    ts = c["tracker_servo"]
    _say(f"\n   isolated: DiverTracker.step ({ts['candidates']} candidates, "
         f"{ts['final_state']}) mean {ts['tracker']['mean_ms']:.3f} ms, p99 "
         f"{ts['tracker']['p99_ms']:.3f} ms; ServoController.update mean "
         f"{ts['servo']['mean_ms']:.3f} ms, p99 {ts['servo']['p99_ms']:.3f} ms")
    w = c.get("wire") or {}
    if "error" in w:
        _say(f"   node overhead: {w['error']}")
    elif w:
        _table(f"1b. per message around the core ({c['scaling_size']}; Image "
               f"{w['image_bytes']} B, spectra {w['spectra_bytes']} B), ms",
               ["step", "ms"], [[k, v] for k, v in w.items() if not k.endswith("_bytes")])
    _table("1c. profile of to_luminance + DirectionalDetector.process at "
           f"{c['scaling_size']} (cProfile, ms per frame, profiler overhead included): "
           "most own time", ["function", "called from", "own ms", "cum ms", "calls/frame"],
           [[r["function"], r["via"], r["own_ms"], r["cum_ms"], r["calls"]]
            for r in c["profile"]["own"]])
    _table("1d. the same, detector package / image.py functions by cumulative time",
           ["function", "cum ms", "own ms", "calls/frame"],
           [[r["function"], r["cum_ms"], r["own_ms"], r["calls"]]
            for r in c["profile"]["cum"]])
    _say(f"   peak RSS of the benchmark process {c['max_rss_mb']:.0f} MB (rendered frames "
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


# ------------------------------------------------------------------------------ peers
PEER_SCRIPT = r'''
import json, sys, time
import numpy as np
import cv2

cv2.setNumThreads(1)


def make(name):
    for f in (getattr(cv2, "Tracker%s_create" % name, None),
              getattr(getattr(cv2, "Tracker" + name, None), "create", None),
              getattr(getattr(cv2, "legacy", None), "Tracker%s_create" % name, None)):
        if f is not None:
            return f()
    raise RuntimeError("no cv2 tracker " + name)


d = np.load(sys.argv[1])
frames, boxes, i0 = d["frames"], d["boxes"], int(d["init"])
out = {"opencv": cv2.__version__}
for name in sys.argv[2].split(","):
    trk = make(name)
    x, y, w, h = (int(v) for v in boxes[i0][0])
    t0 = time.perf_counter()
    trk.init(frames[i0], (x, y, w, h))
    t_init = time.perf_counter() - t0
    times, wall, hits, n = [], [], 0, 0
    for i in range(i0 + 1, len(frames)):
        t0, c0 = time.perf_counter(), time.process_time()
        ok, bb = trk.update(frames[i])
        times.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
        gt = boxes[i][boxes[i][:, 2] > 0]
        if len(gt) == 0:
            continue
        n += 1
        if ok:
            cx, cy = bb[0] + bb[2] / 2.0, bb[1] + bb[3] / 2.0
            hits += any(bx <= cx <= bx + bw and by <= cy <= by + bh for bx, by, bw, bh in gt)
    out[name] = {"fps": len(times) / sum(times), "ms": 1e3 * sum(times) / len(times),
                 "wall_fps": len(wall) / sum(wall),
                 "init_ms": 1e3 * t_init, "hit_rate": hits / n if n else None,
                 "frames": n}
print(json.dumps(out))
'''


def _dist_version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def bench_venv() -> Path:
    """The peers' venv (opencv-contrib): ``$DIVER_FOLLOW_BENCH_VENV``, else
    ``~/.cache/diver_follow/venv-bench`` (``outputs.user_cache``); never in the checkout
    or an installed package."""
    return Path(os.environ.get(BENCH_VENV_ENV) or user_cache("venv-bench"))


_CONTRIB = "opencv-contrib-python-headless"


def _peer_wants() -> dict[str, str] | None:
    """The peers' pins: numpy and opencv-contrib-python-headless at the main venv's numpy
    and OpenCV versions (None: no pip-installed OpenCV to match)."""
    cv_ver = (_dist_version("opencv-python-headless") or _dist_version("opencv-python")
              or _dist_version("opencv-contrib-python-headless"))
    if cv_ver is None:
        return None
    return {"numpy": np.__version__, _CONTRIB: cv_ver}


def _venv_matches(py: Path, want: dict[str, str]) -> bool:
    check = ("import json; from importlib import metadata as m; print(json.dumps({n: "
             "m.version(n) for n in %r}))" % list(want))
    if not py.exists():
        return False
    r = subprocess.run([str(py), "-c", check], capture_output=True, text=True)
    return r.returncode == 0 and json.loads(r.stdout) == want


def peer_python() -> tuple[Path | None, str]:
    """The python of the peers' venv (``bench_venv()``) if it holds ``_peer_wants()``;
    else (None, why and how to set it up). Creates nothing."""
    venv = bench_venv()
    want = _peer_wants()
    if want is None:
        return None, "no pip-installed OpenCV in the main venv: cannot pick the contrib version"
    py = venv / "bin" / "python"
    if _venv_matches(py, want):
        return py, f"opencv-contrib-python-headless {want[_CONTRIB]} in {venv}"
    state = "is not set up" if not py.exists() else "does not match this venv's versions"
    return None, (f"skipped: the peers' venv {venv} {state}; run "
                  "'diver-follow bench --peers-setup' once (needs the network)")


def setup_peer_venv() -> tuple[Path | None, str]:
    """Create or update the peers' venv (``bench_venv()``) with ``_peer_wants()`` (pip,
    network). The explicit opt-in step behind ``diver-follow bench --peers-setup``;
    returns (python or None, note)."""
    venv = bench_venv()
    want = _peer_wants()
    if want is None:
        return None, "no pip-installed OpenCV in the main venv: cannot pick the contrib version"
    py = venv / "bin" / "python"
    note = f"opencv-contrib-python-headless {want[_CONTRIB]} in {venv}"
    if _venv_matches(py, want):
        return py, note
    if not py.exists():
        _say(f"   creating {venv} ...")
        r = subprocess.run([sys.executable, "-m", "venv", str(venv)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            return None, f"python -m venv failed: {r.stderr.strip()[-300:]}"
    _say("   installing " + " ".join(f"{k}=={v}" for k, v in want.items()) + f" into {venv} ...")
    r = subprocess.run([str(py), "-m", "pip", "install", "-q",
                        *(f"{k}=={v}" for k, v in want.items())],
                       capture_output=True, text=True)
    if r.returncode != 0:
        return None, (f"pip install into {venv} failed (no network?): "
                      + (r.stderr.strip().splitlines() or ["?"])[-1])
    return py, note


def _ours(frames) -> dict:
    gt = truth_frames([f.truth for f in frames])
    c0 = time.process_time()
    run = run_frames(((f.index, f.stamp, f.image) for f in frames))
    cpu_s = time.process_time() - c0
    res = evaluate(run.rows, gt)
    inside, present = [], []
    for r in run.rows:
        g = gt.get(int(r["frame"]))
        if not g or not g.boxes:
            continue
        x = float(r["x"]) if r["x"] != "" else math.nan
        y = float(r["y"]) if r["y"] != "" else math.nan
        present.append(True)
        inside.append(math.isfinite(x) and any(bx <= x <= bx + bw and by <= y <= by + bh
                                               for bx, by, bw, bh in g.boxes))
    return {"fps": run.frames / cpu_s, "wall_fps": run.fps, "hit_rate": res.get("hit_rate"),
            "hit_rate_all": float(np.mean(inside)) if inside else None,
            "acquire_s": res.get("time_to_acquire_s"), "frames": len(present)}


def scene_job(scene: str, seconds: float, out_dir: Path) -> dict:
    """Render one scene, run our offline pipeline on it, write the frames and true boxes
    to ``out_dir/frames.npz`` for the peers (run in the one-core subprocess)."""
    cv2.setNumThreads(1)
    frames = list(render_scene(scene, seed=0, fps=10.0, duration=seconds))
    row: dict = {"ours": _ours(frames)}
    i0 = next((k for k, f in enumerate(frames) if f.truth.divers), None)
    m = max(1, max(len(f.truth.divers) for f in frames))
    boxes = np.zeros((len(frames), m, 4), np.int32)
    for k, f in enumerate(frames):
        for j, d in enumerate(f.truth.divers):
            boxes[k, j] = d.box
    row["init_frame"] = i0
    if i0 is not None:
        np.savez(Path(out_dir) / "frames.npz", frames=np.stack([f.image for f in frames]),
                 boxes=boxes, init=i0)
    return row


def run_peers(quick: bool = False, names=PEERS) -> dict:
    """Item 4: per ``PEER_SCENES`` scene, our offline pipeline and (if ``peer_python()``
    finds the peers' venv) OpenCV's ``names`` trackers on the same frames; prints the table,
    returns {note, seconds, scenes: {scene: row}, summary}. Creates no venv."""
    py, note = peer_python()
    _say(f"   peers: {note}")
    seconds = 6.0 if quick else 15.0
    out: dict = {"note": note, "seconds": seconds, "scenes": {}}
    for scene in PEER_SCENES:
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            subprocess.run([sys.executable, "-m", "diver_follow.tools.bench", "--scene", scene,
                            str(seconds), str(tmp)], env=one_core_env(), check=True)
            row = json.loads((tmp / "scene.json").read_text())
            npz = tmp / "frames.npz"
            if py is None:
                pass
            elif not npz.exists():
                row["peer_error"] = "no diver in the clip"
            else:
                script = tmp / "peers.py"
                script.write_text(PEER_SCRIPT)
                # the peer script needs only its own venv's cv2 and numpy: no PYTHONPATH
                # (an installed diver_follow's site-packages there would shadow the
                # contrib build's cv2 with the main venv's, which has no trackers)
                env = one_core_env()
                env.pop("PYTHONPATH", None)
                r = subprocess.run([str(py), str(script), str(npz), ",".join(names)],
                                   capture_output=True, text=True, env=env)
                if r.returncode == 0:
                    row.update(json.loads(r.stdout.strip().splitlines()[-1]))
                else:
                    row["peer_error"] = r.stderr.strip()[-400:]
        out["scenes"][scene] = row
    rows = []
    for scene, row in out["scenes"].items():
        o = row["ours"]
        acq = o["acquire_s"]
        rows.append([scene, "ours (offline pipeline)", o["fps"], o["wall_fps"],
                     _pct(o["hit_rate"] or 0.0) + " after acq. at "
                     + ("never" if acq is None else f"{acq:.1f} s"),
                     _pct(o["hit_rate_all"] or 0.0) + " all"])
        for n in names:
            if n in row:
                rows.append([scene, f"OpenCV {n} (GT init)", row[n]["fps"],
                             row[n]["wall_fps"], _pct(row[n]["hit_rate"] or 0.0), ""])
        if "peer_error" in row:
            rows.append([scene, "peers failed", None, None, row["peer_error"][-60:], ""])
    _table(f"4. peers on the same 768x576 bgr8 frames ({seconds:g} s clips at 10 fps, seed 0, "
           "one thread; hit = box centre / estimate inside a ground-truth box, frames with a "
           "diver; peers start on the first frame's true box)",
           ["scene", "tracker", "f/s (CPU)", "f/s (wall)", "hit rate", ""], rows)
    # aggregate: frame-weighted hit rate, harmonic-mean speed
    agg: dict = {}
    for key in ("ours",) + tuple(names):
        rs = [r[key] for r in out["scenes"].values() if key in r]
        if not rs:
            continue
        agg[key] = {"fps": len(rs) / sum(1.0 / r["fps"] for r in rs),
                    "hit_rate": float(np.mean([r["hit_rate"] or 0.0 for r in rs]))}
        if key == "ours":
            agg[key]["hit_rate_all"] = float(np.mean([r["hit_rate_all"] or 0.0 for r in rs]))
    out["summary"] = agg
    return out


# ---------------------------------------------------------------------------- latency
def _stamp_of_cdr(data: bytes) -> int:
    """Header stamp (ns) of a serialized message whose first field is std_msgs/Header."""
    sec, nsec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
    return sec * 10**9 + nsec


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
    imgs = _frames((768, 576), 40)
    log_dir = out_dir("bench", out)
    _say(f"   node logs: {log_dir}/")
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
        msgs = []
        for frame in imgs:
            m = Image()
            m.height, m.width = frame.shape[:2]
            m.encoding, m.is_bigendian, m.step = "bgr8", 0, frame.shape[1] * 3
            m.data = frame.tobytes()
            m.header.frame_id = "camera"
            msgs.append(m)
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
            _say(f"   latency: {out['error']}")
            return out
        for rate in rates:
            for box in arrivals.values():
                box.clear()
            diag.clear()
            sent: dict[int, int] = {}
            period = 1.0 / rate
            n = int(round(seconds * rate))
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
                m.header.stamp.sec, m.header.stamp.nanosec = ns // 10**9, ns % 10**9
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
    _table("5. end-to-end latency, 768x576 bgr8 Image published here -> message with that "
           f"header stamp received here, through {where} over Fast DDS (SHM), wall "
           "ms" + (" [1-thread nodes]" if one_thread_nodes else ""),
           ["fps", "path", "median", "p99", "max", "n", "sent"], rows)
    _say("   stages from DDS source timestamps: detector = spectra written - image published, "
         "tracker/servo = own output written - input's writing; delivery = command received "
         "here - written; callback = this process's callback - reception. 'minus core' "
         "subtracts the detector's own core_ms_median (/diagnostics).")
    for rate, r in out["rates"].items():
        _say(f"   {rate} fps, CPU time per camera frame in each node process (utime+stime): "
             + ", ".join(f"{k} {v:.2f} ms" for k, v in r["node_cpu_ms_per_frame"].items()))
        for name, kv in sorted(r.get("node_diagnostics", {}).items()):
            keep = {k: v for k, v in kv.items() if "ms" in k or "drop" in k or "rate" in k}
            if keep:
                _say(f"   {rate} fps, /diagnostics {name}: "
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


# ---------------------------------------------------------------------------- targets
def check_targets(res: dict) -> list[dict]:
    """The ``TARGETS`` met or not by ``res``: [{target, value, goal, met}] (met None when
    the value is missing)."""
    out = []

    def add(name, value, target, ok):
        out.append({"target": name, "value": value, "goal": target,
                    "met": None if value is None else bool(ok)})

    core = res.get("core") or {}
    ref = next((p for p in core.get("per_size", ()) if p["size"] == "768x576"
                and p["encoding"] == "bgr8"), None)
    if ref:
        add("detector core 768x576 bgr8, frames/s (one core)", ref["core_fps"],
            f">= {TARGETS['detector_fps']:g}", ref["core_fps"] >= TARGETS["detector_fps"])
        wf = 1e3 / ref["core_wall_ms"]
        add("  the same from wall-clock time (shared machine)", wf,
            f">= {TARGETS['detector_fps']:g}", wf >= TARGETS["detector_fps"])
        add("detector / floor (768x576 bgr8)", ref["floor_ratio"],
            f"<= {TARGETS['floor_ratio']:g}", ref["floor_ratio"] <= TARGETS["floor_ratio"])
    summ = (res.get("peers") or {}).get("summary") or {}
    ours = summ.get("ours")
    for peer, key in (("KCF", "kcf_speedup"), ("CSRT", "csrt_speedup")):
        if ours and peer in summ:
            sp = ours["fps"] / summ[peer]["fps"]
            add(f"speed vs {peer} (offline pipeline f/s / {peer} f/s)", sp,
                f">= {TARGETS[key]:g}x", sp >= TARGETS[key])
            add(f"hit rate vs {peer} (ours after acq. - {peer})",
                ours["hit_rate"] - summ[peer]["hit_rate"], ">= 0",
                ours["hit_rate"] >= summ[peer]["hit_rate"])
    if ref and "MOSSE" in summ:
        add("detector core f/s / MOSSE f/s (same machine, same run)",
            ref["core_fps"] / summ["MOSSE"]["fps"], ">= 1",
            ref["core_fps"] >= summ["MOSSE"]["fps"])
    for key, label in (("latency", ", 3 processes"), ("latency_one_process", ", 1 process"),
                       ("latency_one_thread_nodes", ", 3 processes, 1-thread nodes")):
        run = res.get(key) or {}
        lat = (run.get("rates") or {}).get("30", {}).get("topics", {})
        thr = lat.get("/cmd_thrust")
        if thr:
            med, p99 = TARGETS["latency"][run.get("shape", "three")]
            add(f"image to thrust median ms @30 fps{label}", thr["median_ms"], f"<= {med:g}",
                thr["median_ms"] <= med)
            add(f"image to thrust p99 ms @30 fps{label}", thr["p99_ms"], f"<= {p99:g}",
                thr["p99_ms"] <= p99)
    return out


def run_bench(quick: bool = False, peers: bool = True, latency: bool = True,
              out=None) -> dict:
    """Run the benchmark (printing tables as it goes); return the results as a dict.
    The latency runs' node logs go to ``out`` (default ``./out/bench``)."""
    t0 = time.perf_counter()
    m = machine()
    _say(f"diver-follow bench{' --quick' if quick else ''}: {m['cpu']}, {m['cores']} cores, "
         f"{m['platform']}, Python {m['python']}, load average "
         f"{' '.join(f'{v:.1f}' for v in m['loadavg_at_start'])}")
    res: dict = {"machine": m, "quick": quick}
    res["core"] = run_core_subprocess(quick)
    print_core(res["core"])
    if peers:
        res["peers"] = run_peers(quick)
    if latency:
        _say("\n   latency, nodes with their ordinary environment (BLAS/OpenCV thread pools "
             "at their defaults):")
        res["latency"] = run_latency(quick, out=out)
        _say("\n   latency, the one-process follower (detector, tracker and servo on one "
             "executor):")
        res["latency_one_process"] = run_latency(quick, out=out, shape="one")
        if not quick:
            _say("\n   latency again, nodes with OMP/OPENBLAS/MKL_NUM_THREADS=1 and "
                 "OPENCV_FOR_THREADS_NUM=1:")
            res["latency_one_thread_nodes"] = run_latency(quick, one_thread_nodes=True,
                                                          out=out)
    res["targets"] = check_targets(res)
    if res["targets"]:
        _table("targets", ["target", "value", "goal", "met"],
               [[t["target"], t["value"], t["goal"],
                 {True: "yes", False: "NO", None: "n/a"}[t["met"]]] for t in res["targets"]])
    res["wall_s"] = time.perf_counter() - t0
    _say(f"\nbench done in {res['wall_s']:.0f} s")
    return res


def main(argv: list[str] | None = None) -> int:
    """``python -m diver_follow.tools.bench [--quick] [--json] [--no-peers] [--no-latency]
    [--peers-setup]``; ``--core`` and ``--scene`` are ``run_bench``'s own children."""
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--core":           # the one-core children of run_bench
        Path(argv[1]).write_text(json.dumps(core_bench(quick="--quick" in argv)))
        return 0
    if argv and argv[0] == "--scene":
        row = scene_job(argv[1], float(argv[2]), Path(argv[3]))
        Path(argv[3], "scene.json").write_text(json.dumps(row))
        return 0
    if "--peers-setup" in argv:
        py, note = setup_peer_venv()
        _say(f"bench peers: {note}")
        return 0 if py is not None else 1
    res = run_bench(quick="--quick" in argv, peers="--no-peers" not in argv,
                    latency="--no-latency" not in argv)
    if "--json" in argv:
        print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
