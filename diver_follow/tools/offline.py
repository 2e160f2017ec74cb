"""``diver-follow track``: the detector and tracker on recorded footage, without DDS.

Writes the track as CSV with exactly the columns ``frame,stamp,state,x,y,confidence,
direction``; optionally an annotated video and a plot in the style of the paper's
Fig. 6/7 (track over time, and the spectra of the winning and a losing direction).
"""

from __future__ import annotations

import csv
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from diver_follow.bags import BagError, open_bag
from diver_follow.image import luminance, to_bgr8
from diver_follow.draw import draw_spectra, draw_track, draw_truth
from diver_follow.params import build_config
from diver_follow.pipeline import Pipeline, core_values, load_node_params
from diver_follow.detector import DETECTOR_PARAMS, DetectorConfig
from diver_follow.tools.evaluate import acquire_after_window
from diver_follow.tools.sources import boxes_for, open_source, truth_boxes

CSV_COLUMNS = ("frame", "stamp", "state", "x", "y", "confidence", "direction")


@dataclass
class TrackRun:
    """What ``run_frames`` produced: CSV rows, frame count, wall seconds, the first full
    window's and first acquisition's stamps (s), the best spectra for the plot, the
    detector's window (s) and kick band (Hz)."""
    rows: list = field(default_factory=list)
    frames: int = 0
    seconds: float = 0.0
    first_window_stamp: float | None = None
    first_acquired_stamp: float | None = None
    best_frame: dict | None = None   # spectra snapshot for the plot
    first_stamp: float | None = None
    window_s: float = 1.5            # the detector's window (s) in this run
    kick_band: tuple | None = None   # (low, high) Hz of the detector's kick band
    image_size: tuple | None = None  # (w, h) px of the first frame
    duplicate_frames: int = 0        # frames repeating the previous stamp (not used)

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0

    def summary(self) -> dict:
        tracking = sum(1 for r in self.rows if r["state"] == "tracking")
        acq = acquire_after_window([float(r["stamp"]) for r in self.rows],
                                   [r["state"] == "tracking" for r in self.rows],
                                   self.window_s)
        return {"frames": self.frames,
                "duplicate_frames": self.duplicate_frames,
                "time_to_first_acquisition_s": acq,
                "fraction_tracking": tracking / self.frames if self.frames else 0.0,
                "processing_fps": self.fps}


class Progress:
    """A small progress line on stderr (only when stderr is a terminal, or forced)."""

    def __init__(self, total: int | None, enabled: bool | None = None):
        self.total = total
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._last = 0.0

    def update(self, n: int, extra: str = ""):
        if not self.enabled:
            return
        t = time.monotonic()
        if t - self._last < 0.2 and (self.total is None or n < self.total):
            return
        self._last = t
        if self.total:
            frac = min(n / self.total, 1.0)
            bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
            sys.stderr.write(f"\r[{bar}] {n}/{self.total} {extra}")
        else:
            sys.stderr.write(f"\r{n} frames {extra}")
        sys.stderr.flush()

    def close(self):
        if self.enabled:
            sys.stderr.write("\n")


def detector_window(params=None) -> float:
    """The detector's window (s) under the parameter YAML ``params`` (None: the shipped
    defaults): its first output comes that long after the first frame."""
    vals = core_values(load_node_params(params, "detector"), DETECTOR_PARAMS)
    return build_config(DetectorConfig, DETECTOR_PARAMS, vals).window_s


def _fmt(v: float) -> str:
    return "" if v is None or not math.isfinite(v) else f"{v:.2f}"


def run_track(source_path, out_csv=None, params=None, fps=None, topic=None, video=None,
              plot=None, progress=None, limit=None) -> TrackRun:
    """``run_frames`` on footage (a bag, video or image folder, ``sources.open_source``);
    writes the track CSV, video and plot where paths are given (each checked before the
    run: a folder, or a place no file can be made, is an OSError naming it); returns the
    run."""
    for path, what in ((out_csv, "track CSV"), (video, "video"), (plot, "plot")):
        if path is not None:
            check_writable(path, what)
    src = open_source(source_path, fps=fps, topic=topic)
    total = None
    if src.kind == "bag":
        try:
            with open_bag(src.path) as bag:
                total = bag.counts.get(bag.camera_topic(topic))
        except BagError:
            total = None  # the same error is raised, with its message, when reading frames
    truth = None
    if video is not None:
        truth = truth_boxes(src)
    run = run_frames(src.frames(), params=params, video=video, video_fps=src.fps or 10.0,
                     progress=Progress(total, progress), limit=limit, truth=truth)
    if out_csv is not None:
        write_csv(out_csv, run.rows)
    if plot is not None:
        write_plot(plot, run)
    return run


def run_frames(frames, params=None, video=None, video_fps=10.0, progress=None,
               limit=None, truth=None, pipeline: Pipeline | None = None,
               on_step=None) -> TrackRun:
    """The offline loop over ``(index, stamp, image)``: the same detector and tracker
    objects the nodes run, one call each per frame. ``pipeline`` replaces the one built
    from ``params``; ``on_step(index, image, StepOutput)`` is called after every frame.
    With ``video``, annotated frames are written there, with the true boxes of ``truth``
    (``sources.truth_boxes``) if given."""
    pipe = pipeline if pipeline is not None else Pipeline(params_file=params)
    cfg = pipe.detector_config
    run = TrackRun(window_s=cfg.window_s, kick_band=(cfg.band_lo_hz, cfg.band_hi_hz))
    writer = None
    bar = progress or Progress(None, False)
    t0 = time.perf_counter()
    try:
        for i, stamp, img in frames:
            if limit is not None and i >= limit:
                break
            out = pipe.step(luminance(img), stamp)
            est = out.estimate
            run.frames += 1
            if run.first_stamp is None:
                run.first_stamp = stamp
                run.image_size = (int(img.shape[1]), int(img.shape[0]))
            if out.spectra is not None and run.first_window_stamp is None:
                run.first_window_stamp = stamp
            if est.state == "tracking" and run.first_acquired_stamp is None:
                run.first_acquired_stamp = stamp
            has = est.state != "searching" and math.isfinite(est.x)
            run.rows.append({
                "frame": i, "stamp": f"{stamp:.6f}", "state": est.state,
                "x": _fmt(est.x) if has else "", "y": _fmt(est.y) if has else "",
                "confidence": f"{est.confidence:.3f}" if has else "",
                "direction": est.direction if has and est.direction >= 0 else ""})
            if out.spectra is not None:
                _keep_best(run, out.spectra, i)
            if on_step is not None:
                on_step(i, img, out)
            if video is not None:
                writer = _write_video_frame(writer, video, img, out, video_fps,
                                            boxes_for(truth, i, stamp))
            bar.update(run.frames, f"{est.state}")
    finally:
        bar.close()
        if writer is not None:
            writer.release()
    run.seconds = time.perf_counter() - t0
    run.duplicate_frames = pipe.detector.duplicate_frames
    return run


def check_writable(path, what: str = "output") -> None:
    """OSError naming ``path`` unless a file can be written there (its folders are made)."""
    p = Path(path)
    if p.is_dir():
        raise IsADirectoryError(f"{p}: is a folder; the {what} is written to a file")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OSError(f"{p}: the {what} cannot be written there "
                      f"({exc.strerror or exc})") from None
    if not os.access(p.parent, os.W_OK):
        raise PermissionError(f"{p}: the {what} cannot be written there (no permission)")


def write_csv(path, rows):
    """Write track rows with exactly ``CSV_COLUMNS`` to ``path`` (folders created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        w.writeheader()
        w.writerows(rows)


def _keep_best(run: TrackRun, spectra, frame: int):
    if len(spectra.candidates) == 0:
        return
    best = int(spectra.candidates[0])
    score = float(spectra.score[best])
    if run.best_frame is not None and score <= run.best_frame["score"]:
        return
    cand = set(int(c) for c in spectra.candidates)
    losers = [i for i in np.argsort(spectra.score) if int(i) not in cand]
    lose = int(losers[len(losers) // 2]) if losers else best
    run.best_frame = {"frame": frame, "score": score, "freqs": np.array(spectra.freqs),
                      "win": np.array(spectra.amplitude[best]),
                      "lose": np.array(spectra.amplitude[lose]),
                      "win_dir": int(spectra.direction[best]),
                      "lose_dir": int(spectra.direction[lose])}


def _write_video_frame(writer, path, img, out, fps, boxes=None):
    canvas = to_bgr8(img)
    draw_truth(canvas, boxes)
    if out.spectra is not None:
        draw_spectra(canvas, out.spectra, max_lines=150)
    est = out.estimate
    draw_track(canvas, est.state, est.x, est.y, np.asarray(est.cov),
               f"{est.kick_hz:.2f} Hz" if math.isfinite(est.kick_hz) else "")
    if writer is None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        h, w = canvas.shape[:2]
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps),
                                 (w, h))
        if not writer.isOpened():
            raise OSError(f"{path}: OpenCV cannot write this video")
    writer.write(canvas)
    return writer


def write_plot(path, run: TrackRun):
    """``track_figure(run)`` saved as an image at ``path``."""
    import matplotlib.pyplot as plt  # deferred: heavy, and only a plot needs it

    fig = track_figure(run)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def track_figure(run: TrackRun):
    """The track over time (left) and the amplitude spectra of the best frame's winning
    and a losing direction with the kick band shaded (right), as a matplotlib figure."""
    import matplotlib  # deferred: heavy, and only a plot needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([float(r["stamp"]) for r in run.rows]) if run.rows else np.zeros(0)
    t = t - t[0] if t.size else t  # seconds from the first frame (bag stamps are ~1.7e9)
    x = np.array([float(r["x"]) if r["x"] != "" else np.nan for r in run.rows])
    y = np.array([float(r["y"]) if r["y"] != "" else np.nan for r in run.rows])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    ax = axes[0]
    ax.plot(t, x, label="x (px)")
    ax.plot(t, y, label="y (px)")
    states = [r["state"] for r in run.rows]
    for s, c in (("lost", "orange"), ("searching", "grey")):
        m = np.array([st == s for st in states])
        if m.any():
            ax.fill_between(t, 0, 1, where=m, color=c, alpha=0.15,
                            transform=ax.get_xaxis_transform(), label=s)
    ax.set_xlabel("time from the first frame (s)")
    ax.set_ylabel("image position (px)")
    ax.set_title("tracked diver position")
    ax.legend(loc="best", fontsize=8)
    ax = axes[1]
    bf = run.best_frame
    if run.kick_band is not None:
        lo, hi = run.kick_band
        ax.axvspan(lo, hi, color="gold", alpha=0.25, label=f"kick band {lo:g}-{hi:g} Hz")
    if bf is not None:
        w = 0.4 * (bf["freqs"][1] - bf["freqs"][0]) if bf["freqs"].size > 1 else 0.1
        ax.bar(bf["freqs"] - w / 2, bf["win"], width=w, color="green",
               label=f"winning direction {bf['win_dir']}")
        ax.bar(bf["freqs"] + w / 2, bf["lose"], width=w, color="red",
               label=f"a losing direction {bf['lose_dir']}")
        ax.set_title(f"amplitude spectra at frame {bf['frame']} (DC and mirror removed)")
        ax.legend(fontsize=8)
    else:
        ax.set_title("no detection: no spectra to show")
        if run.kick_band is not None:
            ax.legend(fontsize=8)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("amplitude")
    fig.tight_layout()
    return fig
