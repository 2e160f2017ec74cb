"""What the demo prints: the nodes' recorded outputs scored against the bag's ground truth,
plus the annotated video and the plot built from those recorded outputs (not recomputed)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from diver_follow import wire
from diver_follow.bags import iter_images, open_bag, read_truth
from diver_follow.draw import draw_track, draw_truth
from diver_follow.image import to_bgr8
from diver_follow.params import build_config
from diver_follow.pipeline import core_values, load_node_params
from diver_follow.detector import DETECTOR_PARAMS, DetectorConfig
from diver_follow.tools.evaluate import evaluate, format_report, truth_frames
from diver_follow.tools.offline import TrackRun, detector_window, write_csv, write_plot


def read_messages(path, topic):
    """(bag time ns, rosbags message) of one topic of a recorded bag."""
    with open_bag(path, allow_empty=True) as bag:
        if topic not in bag.topics:
            return
        for _, _, ts, msg in bag.messages([topic]):
            yield ts, msg


def _ns(stamp_sec: float) -> int:
    """A stamp in seconds as a matching key. Float seconds near 1.7e9 only hold about
    0.25 us, so keys are whole microseconds (exact), not nanoseconds."""
    return int(round(stamp_sec * 1e6))


def recorded_tracks(rec_path) -> dict[int, wire.TrackMessage]:
    """Header stamp (ns) -> the first track message the tracker sent for that frame."""
    out = {}
    for _, msg in read_messages(rec_path, "/diver/track"):
        try:
            t = wire.decode_track(msg)
        except wire.WireError:
            continue
        out.setdefault(_ns(t.stamp), t)
    return out


def rows_from_tracks(frame_stamps: list[float], tracks: dict[int, wire.TrackMessage]):
    """Track-CSV rows (``offline.CSV_COLUMNS``), one per frame stamp (s), from the
    recorded track messages keyed like ``recorded_tracks``; a frame without one is
    ``searching``."""
    rows = []
    for i, s in enumerate(frame_stamps):
        t = tracks.get(_ns(s))
        has = t is not None and t.state != "searching" and math.isfinite(t.x)
        rows.append({
            "frame": i, "stamp": f"{s:.6f}", "state": t.state if t else "searching",
            "x": f"{t.x:.2f}" if has else "", "y": f"{t.y:.2f}" if has else "",
            "confidence": f"{t.confidence:.3f}" if has else "",
            "direction": t.direction if has and t.direction >= 0 else ""})
    return rows


def best_spectra(rec_path):
    """The recorded spectra message whose best candidate scored highest (decoded), or None."""
    best = None
    for _, msg in read_messages(rec_path, "/diver/spectra"):
        try:
            s = wire.decode_spectra(msg)
        except wire.WireError:
            continue
        if len(s.candidates) == 0:
            continue
        b = int(s.candidates[0])
        if best is None or float(s.score[b]) > best[0]:
            best = (float(s.score[b]), s)
    return None if best is None else best[1]


def thrust_summary(rec_path) -> dict:
    """Over the recorded /cmd_thrust: {n, all_finite, surge/heave/pitch/yaw: (min, max)}
    (normalised units)."""
    vals = {"surge": [], "heave": [], "pitch": [], "yaw": []}
    for _, msg in read_messages(rec_path, "/cmd_thrust"):
        w = msg.wrench
        for k, v in (("surge", w.force.x), ("heave", w.force.z), ("pitch", w.torque.y),
                     ("yaw", w.torque.z)):
            vals[k].append(float(v))
    out = {}
    for k, v in vals.items():
        a = np.asarray(v)
        out[k] = (float(a.min()), float(a.max()), int(np.count_nonzero(a))) if a.size else None
    out["n"] = len(vals["yaw"])
    out["all_finite"] = bool(all(np.all(np.isfinite(v)) for v in vals.values()))
    return out


def zeroed_while_tracking(rec_path) -> int | None:
    """The servo's ``commands_zeroed_while_tracking`` counter at the end of the recording
    (its last /diagnostics report): commands an enabled servo did not servo on while it
    held a fresh ``tracking`` estimate. None when the recording has no servo report."""
    last = None
    for _, msg in read_messages(rec_path, "/diagnostics"):
        for st in msg.status:
            if st.name.split(":")[0].strip() != "servo":
                continue
            for kv in st.values:
                if kv.key == "commands_zeroed_while_tracking":
                    try:
                        last = int(kv.value)
                    except ValueError:
                        pass
    return last


def zeroed_line(n: int | None) -> str:
    return "commands zeroed while tracking: " + ("unknown (no servo diagnostics recorded)"
                                                  if n is None else str(n))


def analyse(bag, rec_path, out_dir) -> dict:
    """Score the recording ``rec_path`` against ``bag``'s ground truth and write
    ``track.csv``, ``demo.png`` and ``demo.mp4`` into ``out_dir``; returns {lines (the
    report), metrics (``evaluate.evaluate``), thrust (``thrust_summary``)}."""
    out_dir = Path(out_dir)
    truth = read_truth(bag)          # footage Frames: .stamp, .truth
    frame_stamps = [f.stamp for f in truth]
    tracks = recorded_tracks(rec_path)
    rows = rows_from_tracks(frame_stamps, tracks)
    gt = truth_frames([f.truth for f in truth])
    res = evaluate(rows, gt, window_s=detector_window(None))
    t0 = frame_stamps[0] if frame_stamps else 0.0
    acq = next((float(r["stamp"]) - t0 for r in rows if r["state"] == "tracking"), None)
    lines = ["acquired at " + (f"t = {acq:.2f} s (bag time from the first frame)"
                               if acq is not None else "never")]
    lines += format_report(res).splitlines()
    th = thrust_summary(rec_path)
    if th["n"]:
        rng = ", ".join(f"{k} [{v[0]:+.2f}, {v[1]:+.2f}]" for k, v in th.items()
                        if isinstance(v, tuple))
        lines.append(f"thrust commands: {th['n']}, all finite: {th['all_finite']}; range {rng}")
    write_csv(out_dir / "track.csv", rows)
    run = TrackRun(rows=rows, frames=len(rows), kick_band=kick_band(None))
    s = best_spectra(rec_path)
    if s is not None:
        b = int(s.candidates[0])
        cand = set(int(c) for c in s.candidates)
        losers = [int(i) for i in np.argsort(s.score) if int(i) not in cand]
        lose = losers[len(losers) // 2] if losers else b
        run.best_frame = {"frame": _frame_of(frame_stamps, s.stamp), "score": float(s.score[b]),
                          "freqs": s.freqs, "win": s.amplitude[b], "lose": s.amplitude[lose],
                          "win_dir": int(s.direction[b]), "lose_dir": int(s.direction[lose])}
    write_plot(out_dir / "demo.png", run)
    _video(bag, tracks, out_dir / "demo.mp4",
           {_ns(f.stamp): [tuple(d.box) for d in f.truth.divers] for f in truth})
    lines.append(f"annotated video: {out_dir / 'demo.mp4'}")
    lines.append(f"plot: {out_dir / 'demo.png'}; track CSV: {out_dir / 'track.csv'}")
    return {"lines": lines, "metrics": res, "thrust": th}


def _frame_of(stamps, s):
    if not stamps:
        return 0
    return int(np.argmin(np.abs(np.asarray(stamps) - s)))


def kick_band(params) -> tuple[float, float]:
    """(low, high) Hz of the detector's kick band under the parameter file ``params``."""
    cfg = build_config(DetectorConfig, DETECTOR_PARAMS,
                       core_values(load_node_params(params, "detector"), DETECTOR_PARAMS))
    return cfg.band_lo_hz, cfg.band_hi_hz


def _video(bag, tracks, path, truth=None):
    """The bag's frames with the recorded track and (``truth``: stamp key -> boxes) the
    true boxes drawn, as mp4."""
    writer = None
    try:
        for stamp, img, _ in iter_images(bag):
            canvas = to_bgr8(img)
            draw_truth(canvas, (truth or {}).get(_ns(stamp)))
            t = tracks.get(_ns(stamp))
            if t is not None:
                cov = np.array([[t.cov_xx, t.cov_xy], [t.cov_xy, t.cov_yy]])
                draw_track(canvas, t.state, t.x, t.y, cov, f"{t.kick_hz:.2f} Hz (nodes)")
            if writer is None:
                h, w = canvas.shape[:2]
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10.0,
                                         (w, h))
            writer.write(canvas)
    finally:
        if writer is not None:
            writer.release()
