"""``diver-follow evaluate``: score a track against ground truth.

Ground truth comes in the generator's CSV format (header ``frame,stamp,id,x,y,w,h,cx,cy,
kick_hz,direction``; a row with an empty id marks a frame with no diver) or in the
MOTChallenge format (no header, ``frame,id,x,y,w,h,...`` with 1-based frames); frames
that a MOT file does not list have no diver.

Metrics (frames are matched by index):

- ``hit_rate``: over frames with a diver, from the first acquisition on, the fraction in
  which the estimate lies inside a ground-truth box (no estimate = a miss)
- ``centre_error_px`` (mean, median, p95) and the same as a fraction of the image diagonal:
  distance from the estimate to the nearest ground-truth centre, frames with both
- ``time_to_acquire_s``: first ``tracking`` frame minus the first frame with a diver;
  ``acquire_after_window_s`` subtracts the detector's window (its first possible output),
  see ``acquire_after_window`` (the one definition ``track`` prints too)
- ``reacquire_s``: after each loss of the track while a diver is in view, the time until
  it is tracking again (mean, max, count)
- ``false_track_per_1000``: frames in the tracking state with no diver in view, per 1000
  frames with no diver
- ``fragments``: the number of separate tracking segments over the diver frames
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class EvalError(RuntimeError):
    """A track or ground-truth file that cannot be read or scored; the message says why."""
    pass


@dataclass
class GTFrame:
    """One frame's ground truth: diver boxes (x, y, w, h) and centres (x, y), px."""
    boxes: list  # [(x, y, w, h)]
    centres: list


def truth_frames(frames_truth) -> dict[int, GTFrame]:
    """Ground truth by frame index from the generator's ``FrameTruth`` objects (or a bag's
    ``/ground_truth``, ``bags.read_truth``), in list order: boxes (x, y, w, h) and centres
    (x, y), px."""
    return {i: _gt_frame(t) for i, t in enumerate(frames_truth)}


def _gt_frame(truth) -> GTFrame:
    """One frame's ``FrameTruth`` as boxes (x, y, w, h) and centres (x, y), px."""
    return GTFrame([tuple(d.box) for d in truth.divers], [tuple(d.centre) for d in truth.divers])


class MOTFrames(dict):
    """A MOTChallenge file's frames (0-based index -> GTFrame): a frame up to the last one
    listed that has no line has no diver (an empty GTFrame, made when asked for, not
    stored: a corrupt frame number of 1e9 once filled in a billion of them)."""

    def __init__(self, frames: dict, last: int):
        super().__init__(frames)
        self.last = last

    def __missing__(self, key):
        if isinstance(key, int) and 0 <= key <= self.last:
            return GTFrame([], [])
        raise KeyError(key)

    def get(self, key, default=None):
        try:
            return self[key]
        except KeyError:
            return default


def truth_by_stamp(truth_msgs, track_rows, source="the bag") -> dict[int, GTFrame]:
    """Ground truth for the frames of ``track_rows`` from a bag's ``/ground_truth``
    messages (``bags.read_truth``: each with ``stamp`` and ``truth``), matched by header
    stamp (to the microsecond), not by position: a truth or camera message missing from
    the bag would otherwise shift every later frame's truth. A frame without a truth
    message is left out (no truth for it) and said on stderr; EvalError when none
    matches."""
    import sys

    by_us = {int(round(float(m.stamp) * 1e6)): m.truth for m in truth_msgs}
    out: dict[int, GTFrame] = {}
    for r in track_rows:
        t = by_us.get(int(round(float(r["stamp"]) * 1e6)))
        if t is not None:
            out[int(r["frame"])] = _gt_frame(t)
    if track_rows and not out:
        raise EvalError(f"{source}: no /ground_truth message has the stamp of a camera frame")
    missing, unused = len(track_rows) - len(out), len(by_us) - len(out)
    if missing or unused:
        print(f"warning: {source}: {missing} camera frames have no /ground_truth message of "
              f"their stamp (not scored) and {unused} /ground_truth messages no camera frame",
              file=sys.stderr)
    return out


def read_ground_truth(path) -> dict[int, GTFrame]:
    """Ground truth by 0-based frame index from a generator CSV or a MOTChallenge file
    (see the module docstring); EvalError naming the file and line if it cannot be read."""
    p = Path(path)
    if not p.is_file():
        raise EvalError(f"{p}: ground-truth file not found")
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise EvalError(f"{p}: cannot read ({exc})") from None
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise EvalError(f"{p}: empty ground-truth file")
    first = lines[0].split(",")
    out: dict[int, GTFrame] = {}
    try:
        if first[0].strip() == "frame":
            rows = csv.DictReader(lines)
            need = {"frame", "id", "x", "y", "w", "h"}
            if not need <= set(rows.fieldnames or []):
                raise EvalError(f"{p}: header lacks {sorted(need - set(rows.fieldnames))}")
            for n, r in enumerate(rows, start=2):
                f = int(r["frame"])
                if f < 0:
                    raise EvalError(f"{p}: line {n}: frame {f} (frames count from 0)")
                g = out.setdefault(f, GTFrame([], []))
                if r["id"].strip() == "":
                    continue
                x, y, w, h = _box(p, n, (float(r[k]) for k in ("x", "y", "w", "h")))
                g.boxes.append((x, y, w, h))
                cx = float(r["cx"]) if r.get("cx") not in (None, "") else x + w / 2
                cy = float(r["cy"]) if r.get("cy") not in (None, "") else y + h / 2
                g.centres.append((cx, cy))
        else:  # MOTChallenge: frame,id,x,y,w,h,... 1-based frames
            for n, ln in enumerate(lines, start=1):
                v = ln.split(",")
                if len(v) < 6:
                    raise EvalError(f"{p}: line {n}: a MOT row needs at least 6 columns: "
                                    f"{ln!r}")
                f1 = float(v[0])
                if not (math.isfinite(f1) and f1 == int(f1) and f1 >= 1):
                    raise EvalError(f"{p}: line {n}: frame {v[0].strip()!r} (MOT frames are "
                                    "whole numbers from 1)")
                f = int(f1) - 1
                x, y, w, h = _box(p, n, (float(s) for s in v[2:6]))
                g = out.setdefault(f, GTFrame([], []))
                g.boxes.append((x, y, w, h))
                g.centres.append((x + w / 2, y + h / 2))
            out = MOTFrames(out, max(out))
    except (ValueError, KeyError) as exc:
        raise EvalError(f"{p}: malformed ground truth ({exc})") from None
    return out


def _box(path, line: int, values) -> tuple[float, float, float, float]:
    x, y, w, h = values
    if not all(math.isfinite(v) for v in (x, y, w, h)) or w <= 0 or h <= 0:
        raise EvalError(f"{path}: line {line}: box x, y, w, h = {x:g}, {y:g}, {w:g}, {h:g} "
                        "(finite, with w and h above 0)")
    return x, y, w, h


def read_track_csv(path) -> list[dict]:
    """The rows of a track CSV (``offline.CSV_COLUMNS``) as dicts of strings."""
    p = Path(path)
    if not p.is_file():
        raise EvalError(f"{p}: track CSV not found")
    try:
        with open(p, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise EvalError(f"{p}: cannot read the track CSV ({exc})") from None
    if not rows:
        raise EvalError(f"{p}: no track rows (an empty file or a header alone)")
    if not {"frame", "stamp", "state", "x", "y"} <= set(rows[0]):
        raise EvalError(f"{p}: not a diver-follow track CSV (columns {list(rows[0])})")
    for n, r in enumerate(rows, start=2):
        try:
            r["frame"] = str(int(r["frame"]))
        except (TypeError, ValueError):
            raise EvalError(f"{p}: line {n}: frame {r['frame']!r} is not a whole number") \
                from None
    return rows


def _num(s) -> float:
    try:
        return float(s) if s not in (None, "") else math.nan
    except ValueError:
        return math.nan


def acquire_after_window(stamps, tracking, window_s: float, present=None) -> float | None:
    """Seconds from the end of the detector's first full window over the diver to the
    first ``tracking`` frame with a diver: t(first tracking frame with a diver) -
    t(first frame with a diver) - ``window_s``, at least 0; None if never tracking.

    ``stamps`` (s), ``tracking`` and ``present`` (bool) are per frame; without ground
    truth (``present`` None) every frame counts as having a diver, so the time runs from
    the first frame. ``track`` and ``evaluate`` both report this number.
    """
    stamps = np.asarray(stamps, float)
    tracking = np.asarray(tracking, bool)
    present = np.ones(len(stamps), bool) if present is None else np.asarray(present, bool)
    if not present.any():
        return None
    hits = np.flatnonzero(tracking & present)
    if not hits.size:
        return None
    first = int(np.argmax(present))
    return max(float(stamps[hits[0]] - stamps[first]) - float(window_s), 0.0)


def evaluate(track_rows: list[dict], gt: dict[int, GTFrame], image_size=(768, 576),
             window_s: float = 1.5) -> dict:
    """Score ``track_rows`` against ``gt`` (frames matched by index); the metrics of the
    module docstring, in px, s and fractions (``image_size`` (w, h) px for the diagonal,
    ``window_s`` s the detector's window). Keys starting with ``_`` are series for plots."""
    if not track_rows:
        raise EvalError("no track rows to score")
    if not (len(image_size) == 2 and all(math.isfinite(v) and v >= 1 for v in image_size)):
        raise EvalError(f"image size {image_size}: need a width and a height of at least 1")
    diag = math.hypot(*image_size)
    frames = [int(r["frame"]) for r in track_rows]
    stamps = np.array([_num(r["stamp"]) for r in track_rows])
    states = [r["state"] for r in track_rows]
    xs = np.array([_num(r["x"]) for r in track_rows])
    ys = np.array([_num(r["y"]) for r in track_rows])
    present = np.array([bool(gt.get(f) and gt[f].boxes) for f in frames])
    tracking = np.array([s == "tracking" for s in states])
    inside = np.zeros(len(frames), bool)
    err = np.full(len(frames), np.nan)
    for k, f in enumerate(frames):
        g = gt.get(f)
        if not g or not g.boxes or not math.isfinite(xs[k]):
            continue
        inside[k] = any(bx <= xs[k] <= bx + bw and by <= ys[k] <= by + bh
                        for bx, by, bw, bh in g.boxes)
        err[k] = min(math.hypot(xs[k] - cx, ys[k] - cy) for cx, cy in g.centres)
    res: dict = {"frames": len(frames), "diver_frames": int(present.sum()),
                 "no_diver_frames": int((~present).sum())}
    first_diver = int(np.argmax(present)) if present.any() else None
    acq = None
    if first_diver is not None:
        hits = np.flatnonzero(tracking & present)
        acq = int(hits[0]) if hits.size else None
    if acq is not None:
        after = present.copy()
        after[:acq] = False
        res["hit_rate"] = float(inside[after].mean()) if after.any() else None
        res["time_to_acquire_s"] = float(stamps[acq] - stamps[first_diver])
        res["acquire_after_window_s"] = acquire_after_window(stamps, tracking, window_s,
                                                             present)
    else:
        res["hit_rate"] = 0.0 if present.any() else None
        res["time_to_acquire_s"] = None
        res["acquire_after_window_s"] = None
    e = err[np.isfinite(err)]
    res["centre_error_px"] = ({"mean": float(e.mean()), "median": float(np.median(e)),
                               "p95": float(np.percentile(e, 95))} if e.size else None)
    res["centre_error_frac_diag"] = ({k: v / diag for k, v in res["centre_error_px"].items()}
                                     if e.size else None)
    # re-acquisition and fragmentation over diver frames after the first acquisition
    gaps, frag, lost_at = [], 0, None
    prev = False
    for k in range(len(frames)):
        if acq is None or k < acq:
            continue
        t = bool(tracking[k] and present[k])
        if t and not prev:
            frag += 1
            if lost_at is not None:
                gaps.append(float(stamps[k] - stamps[lost_at]))
                lost_at = None
        if prev and not t and present[k]:
            lost_at = k
        prev = t
    res["fragments"] = frag
    res["reacquire_s"] = ({"count": len(gaps), "mean": float(np.mean(gaps)),
                           "max": float(np.max(gaps))} if gaps else {"count": 0})
    nd = ~present
    res["false_track_per_1000"] = (float(1000.0 * (tracking & nd).sum() / nd.sum())
                                   if nd.any() else None)
    res["_series"] = {"stamp": stamps.tolist(), "error": err.tolist(),
                      "present": present.tolist(), "tracking": tracking.tolist()}
    return res


def public(res: dict) -> dict:
    """``res`` without its private (``_``) keys."""
    return {k: v for k, v in res.items() if not k.startswith("_")}


def format_report(res: dict) -> str:
    """The metrics of ``evaluate`` as a few human-readable lines."""
    def f(v, unit="", pct=False):
        if v is None:
            return "n/a"
        return f"{100 * v:.1f}%" if pct else f"{v:.2f}{unit}"

    ce = res.get("centre_error_px") or {}
    cf = res.get("centre_error_frac_diag") or {}
    ra = res.get("reacquire_s") or {}
    lines = [
        f"frames {res['frames']} (diver {res['diver_frames']}, none {res['no_diver_frames']})",
        f"hit rate after acquisition: {f(res.get('hit_rate'), pct=True)}",
        f"centre error: mean {f(ce.get('mean'), ' px')}, median {f(ce.get('median'), ' px')}"
        f" ({f(cf.get('median'), pct=True)} of the diagonal)",
        f"time to acquire: {f(res.get('time_to_acquire_s'), ' s')} "
        f"({f(res.get('acquire_after_window_s'), ' s')} after the first full window)",
        f"re-acquisitions: {ra.get('count', 0)}"
        + (f", mean {ra['mean']:.2f} s, max {ra['max']:.2f} s" if ra.get("count") else ""),
        f"false-track frames per 1000 no-diver frames: {f(res.get('false_track_per_1000'))}",
        f"track fragments: {res['fragments']}",
    ]
    return "\n".join(lines)


def write_json(res: dict, path=None) -> str:
    """The public metrics as JSON text, also written to ``path`` if given."""
    text = json.dumps(public(res), indent=2)
    if path:
        Path(path).write_text(text + "\n")
    return text


def plot_error(res: dict, path):
    """Plot the centre error (px) over time with the diver-in-view frames shaded, to ``path``."""
    import matplotlib  # deferred: heavy, and only a plot needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = res["_series"]
    t = np.asarray(s["stamp"], float)
    t = t - t[0] if t.size else t
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.plot(t, s["error"], lw=1, label="centre error (px)")
    ax.fill_between(t, 0, 1, where=np.asarray(s["present"], bool), color="green", alpha=0.08,
                    transform=ax.get_xaxis_transform(), label="diver in view")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("error (px)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
