"""Shared pieces of ``diver-follow bench``: the settings, the one-core environment of the
measuring children, the machine description and the table printer."""

from __future__ import annotations

import math
import os
import platform
from pathlib import Path




ROOT = Path(__file__).resolve().parents[3]
BENCH_VENV_ENV = "DIVER_FOLLOW_BENCH_VENV"
SIZES = ((320, 240), (640, 480), (768, 576), (1280, 720))
QUICK_SIZES = ((320, 240), (768, 576))
ENCODINGS = ("mono8", "bgr8")
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
               "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "BLIS_NUM_THREADS")
PEER_SCENES = ("pool_across", "ocean_diagonal", "two_divers")
PEERS = ("MOSSE", "KCF", "CSRT", "MIL")
STAGES = ("to_luminance", "convert", "reduce", "rise", "gather", "fft", "score", "hold")
TARGETS = {"detector_fps": 500.0, "floor_ratio": 4.0, "kcf_speedup": 10.0,
           "csrt_speedup": 30.0,
           # image to thrust at 30 fps (ms), per shape: one process / three processes
           "latency": {"one": (5.0, 10.0), "three": (12.0, 20.0)}}


def say(text: str = "") -> None:
    print(text, flush=True)


def table(title: str, header: list[str], rows: list[list]) -> None:
    cells = [[fmt(c) for c in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h)
              for i, h in enumerate(header)]
    say(f"\n{title}")
    say("  " + "  ".join(h.rjust(w) for h, w in zip(header, widths)))
    for r in cells:
        say("  " + "  ".join(c.rjust(w) for c, w in zip(r, widths)))


def fmt(v) -> str:
    if isinstance(v, float):
        if not math.isfinite(v):
            return "n/a"
        return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}" if abs(v) < 1000 else f"{v:.0f}"
    return "n/a" if v is None else str(v)


def pct(v) -> str:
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
