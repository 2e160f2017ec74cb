"""Peers: OpenCV's appearance trackers (contrib build, in their own venv ``bench_venv()``)
and our offline pipeline on the same generated scenes: frames/s and hit rate."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

import cv2
import numpy as np

from diver_follow.footage import render_scene
from diver_follow.tools.evaluate import evaluate, truth_frames
from diver_follow.tools.offline import run_frames
from diver_follow.tools.outputs import user_cache

from .common import BENCH_VENV_ENV, PEER_SCENES, PEERS, one_core_env, pct, say, table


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
        say(f"   creating {venv} ...")
        r = subprocess.run([sys.executable, "-m", "venv", str(venv)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            return None, f"python -m venv failed: {r.stderr.strip()[-300:]}"
    say("   installing " + " ".join(f"{k}=={v}" for k, v in want.items()) + f" into {venv} ...")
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
    say(f"   peers: {note}")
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
                     pct(o["hit_rate"] or 0.0) + " after acq. at "
                     + ("never" if acq is None else f"{acq:.1f} s"),
                     pct(o["hit_rate_all"] or 0.0) + " all"])
        for n in names:
            if n in row:
                rows.append([scene, f"OpenCV {n} (GT init)", row[n]["fps"],
                             row[n]["wall_fps"], pct(row[n]["hit_rate"] or 0.0), ""])
        if "peer_error" in row:
            rows.append([scene, "peers failed", None, None, row["peer_error"][-60:], ""])
    table(f"4. peers on the same 768x576 bgr8 frames ({seconds:g} s clips at 10 fps, seed 0, "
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
