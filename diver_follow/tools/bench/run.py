"""The targets, ``run_bench`` (every part in turn, printed as it goes) and ``main``."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from .common import TARGETS, machine, say, table
from .core import core_bench, print_core, run_core_subprocess
from .latency import run_latency
from .peers import run_peers, scene_job, setup_peer_venv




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
    say(f"diver-follow bench{' --quick' if quick else ''}: {m['cpu']}, {m['cores']} cores, "
         f"{m['platform']}, Python {m['python']}, load average "
         f"{' '.join(f'{v:.1f}' for v in m['loadavg_at_start'])}")
    res: dict = {"machine": m, "quick": quick}
    res["core"] = run_core_subprocess(quick)
    print_core(res["core"])
    if peers:
        res["peers"] = run_peers(quick)
    if latency:
        say("\n   latency, nodes with their ordinary environment (BLAS/OpenCV thread pools "
             "at their defaults):")
        res["latency"] = run_latency(quick, out=out)
        say("\n   latency, the one-process follower (detector, tracker and servo on one "
             "executor):")
        res["latency_one_process"] = run_latency(quick, out=out, shape="one")
        if not quick:
            say("\n   latency again, nodes with OMP/OPENBLAS/MKL_NUM_THREADS=1 and "
                 "OPENCV_FOR_THREADS_NUM=1:")
            res["latency_one_thread_nodes"] = run_latency(quick, one_thread_nodes=True,
                                                          out=out)
    res["targets"] = check_targets(res)
    if res["targets"]:
        table("targets", ["target", "value", "goal", "met"],
               [[t["target"], t["value"], t["goal"],
                 {True: "yes", False: "NO", None: "n/a"}[t["met"]]] for t in res["targets"]])
    res["wall_s"] = time.perf_counter() - t0
    say(f"\nbench done in {res['wall_s']:.0f} s")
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
        say(f"bench peers: {note}")
        return 0 if py is not None else 1
    res = run_bench(quick="--quick" in argv, peers="--no-peers" not in argv,
                    latency="--no-latency" not in argv)
    if "--json" in argv:
        print(json.dumps(res, indent=2))
    return 0

