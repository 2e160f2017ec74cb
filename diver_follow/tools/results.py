"""``diver-follow results``: the README's results table. Every bag in ``bags/`` (seed 1)
and every scene type the generator makes, rendered afresh with seed 2 (footage the bags do
not contain), run through the offline pipeline (the nodes' detector and tracker code) and
scored."""

from __future__ import annotations

import json
import math
from pathlib import Path

from diver_follow.bags import iter_images, read_truth
from diver_follow.footage import SCENES, render_scene
from diver_follow.pipeline import share_file
from diver_follow.tools.evaluate import evaluate, truth_by_stamp, truth_frames
from diver_follow.tools.offline import detector_window, run_frames


def score_bag(bag: Path, params=None) -> dict:
    """``evaluate.evaluate`` of the offline pipeline on a bag against its /ground_truth."""
    truth = read_truth(bag)
    frames = ((i, s, img) for i, (s, img, _) in enumerate(iter_images(bag)))
    run = run_frames(frames, params=params)
    return evaluate(run.rows, truth_by_stamp(truth, run.rows, str(bag)),
                    window_s=detector_window(params))


def score_scene(name: str, seconds: float, seed: int = 2, fps: float = 10.0,
                params=None) -> dict:
    """``evaluate.evaluate`` of the offline pipeline on a freshly rendered SYNTHETIC scene
    (``seconds`` long at ``fps``, ``seed``) against the generator's truth."""
    truth = []

    def frames():
        for f in render_scene(name, seed=seed, fps=fps, duration=seconds):
            truth.append(f.truth)
            yield f.index, f.stamp, f.image

    run = run_frames(frames(), params=params)
    return evaluate(run.rows, truth_frames(truth), window_s=detector_window(params))


def _cell(v, pct=False, unit=""):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{100 * v:.1f}%" if pct else f"{v:.2f}{unit}"


def results_table(seconds: float = 20.0, as_json: bool = False, params=None) -> str:
    """Every shipped bag and every scene type scored: a Markdown table, or JSON with
    ``as_json``."""
    rows = []
    for bag in sorted(p for p in share_file("bags").iterdir() if p.is_dir()):
        rows.append((f"bag {bag.name}", score_bag(bag, params)))
    for name in SCENES:
        rows.append((f"scene {name}", score_scene(name, seconds, params=params)))
    if as_json:
        return json.dumps({k: {a: b for a, b in v.items() if not a.startswith("_")}
                           for k, v in rows}, indent=2)
    out = ["| footage (SYNTHETIC) | frames | hit rate | centre error median | acquire after "
           "window | re-acq. | false-track /1000 | fragments |",
           "|---|---|---|---|---|---|---|---|"]
    for name, r in rows:
        ce = (r.get("centre_error_px") or {}).get("median")
        ra = r.get("reacquire_s") or {}
        out.append(f"| {name} | {r['frames']} | {_cell(r.get('hit_rate'), pct=True)} | "
                   f"{_cell(ce, unit=' px')} | {_cell(r.get('acquire_after_window_s'), unit=' s')}"
                   f" | {ra.get('count', 0)} | {_cell(r.get('false_track_per_1000'))} | "
                   f"{r['fragments']} |")
    return "\n".join(out)
