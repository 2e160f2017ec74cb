"""``diver-follow results --footage DIR``: score a folder of filmed clips.

Every sub-folder of DIR that holds a ``gt.txt`` or footage is one clip:

- footage: ``clip.<video>`` (any of ``sources.VIDEO_EXTS``) or a ``frames/`` folder of
  images (read in name order);
- ``gt.txt``: MOTChallenge boxes ``frame,id,x,y,w,h,...`` (1-based frames, pixels of the
  footage; several ids in a frame = several divers, a hit on any counts; a frame without a
  line has no diver); an empty ``gt.txt`` marks a negative clip (no diver in any frame);
- the frame rate, first found of: ``fps.txt`` (one number), an ``fps: N`` line in
  ``info.md``, the video's own rate, the ``fps`` argument (``--fps``) as a fallback for
  clips with none of these. Frame i is stamped i / fps seconds.

Each clip runs through the offline pipeline (``offline.run_frames``: the nodes' detector and
tracker objects) with the given parameters, and, in the same run, through baselines: the
paper's two modes (the same parameters with ``layout: paper`` and ``scoring: ratio`` or
``scoring: bhattacharyya``) and an always-centre tracker (the image centre as ``tracking``
in every frame). Scoring is ``evaluate.evaluate``, the synthetic table's metrics.

With ``roc``, the detector's per-place maps (``SpectraResult.maps``) of every frame with a
result, on the clips and on generated scenes, go to ``separation.RegionSampler``
(positives: places inside a ground-truth box).
"""

from __future__ import annotations

import json
import math
import re
import sys
import time
from dataclasses import dataclass, field
from dataclasses import replace as dc_replace
from pathlib import Path

import cv2

from diver_follow.footage import SCENES, render_scene
from diver_follow.pipeline import Pipeline
from diver_follow.detector import STATUS_NO_CANDIDATE, STATUS_OK
from diver_follow.tools.evaluate import EvalError, GTFrame, evaluate, public, read_ground_truth
from diver_follow.tools.separation import RegionSampler, separation
from diver_follow.tools.offline import detector_window, run_frames
from diver_follow.tools.sources import IMAGE_EXTS, VIDEO_EXTS, open_source

METHODS = ("ours", "paper_ratio", "paper_bhattacharyya", "centre")
METHOD_LABELS = {"ours": "this detector", "paper_ratio": "paper, ratio",
                 "paper_bhattacharyya": "paper, Bhattacharyya", "centre": "always centre"}
PAPER_MODES = {"paper_ratio": {"layout": "paper", "scoring": "ratio"},
               "paper_bhattacharyya": {"layout": "paper", "scoring": "bhattacharyya"}}
ROC_SCENE_SECONDS = 8.0
ROC_SCENE_SEED = 2
#: most runs per clip of ``dataset_results(starts=...)``
MAX_STARTS = 100


class DatasetError(EvalError):
    """A clip folder cannot be used; the message names the folder and the reason."""


@dataclass
class Clip:
    """One clip folder of ``discover_clips``: its footage, frame rate (fps) and where that
    rate came from, and its MOTChallenge truth."""
    name: str
    folder: Path
    source: Path                 # the video file or the frames/ folder
    fps: float                   # frames per second used for the stamps
    fps_from: str                # "fps.txt" | "info.md" | "video" | "--fps"
    gt: dict = field(default_factory=dict)   # frame (0-based) -> GTFrame; {} = negative
    every: int = 1               # keep every n-th source frame (fps is already divided)
    scale: float = 1.0           # resize factor of every frame (gt is already scaled)
    start: int = 0               # kept frames left out at the start (gt is already shifted)

    @property
    def negative(self) -> bool:
        return not any(g.boxes for g in self.gt.values())

    def frames(self):
        """``(index, stamp_s, image)`` for every kept frame, stamp = index / fps."""
        src = open_source(self.source, fps=self.fps * self.every).frames()
        if self.every == 1 and self.scale == 1.0 and not self.start:
            yield from src
            return
        for i, _, img in src:
            if i % self.every or i // self.every < self.start:
                continue
            if self.scale != 1.0:
                h, w = img.shape[:2]
                size = (max(1, int(round(w * self.scale))), max(1, int(round(h * self.scale))))
                img = cv2.resize(img, size, interpolation=cv2.INTER_AREA if self.scale < 1.0
                                 else cv2.INTER_LINEAR)
            j = i // self.every - self.start
            yield j, j / self.fps, img


def resampled(clip: Clip, every: int = 1, scale: float = 1.0) -> Clip:
    """``clip`` as a camera would have given it at ``1 / every`` of its frame rate (every
    n-th frame) and ``scale`` times its size (boxes scaled the same way): how a result
    depends on frame rate and image size, on the same footage."""
    if int(every) != every or every < 1:
        raise DatasetError(f"every: a whole number of frames >= 1, not {every!r}")
    if not (math.isfinite(scale) and 0.05 <= scale <= 8.0):
        raise DatasetError(f"scale: a factor in [0.05, 8], not {scale!r}")
    if clip.start:
        raise DatasetError("resample a clip before starting it later, not after")
    every = int(every)
    gt = {i // every: GTFrame([tuple(v * scale for v in b) for b in g.boxes],
                              [tuple(v * scale for v in c) for c in g.centres])
          for i, g in clip.gt.items() if i % every == 0}
    return Clip(clip.name, clip.folder, clip.source, clip.fps / every, clip.fps_from, gt,
                every=every, scale=float(scale))


def started(clip: Clip, k: int) -> Clip:
    """``clip`` as a camera switched on ``k`` of its frames later: the frames and boxes from
    there on, indexed and stamped from 0 again (after ``resampled``, ``k`` counts the frames
    it keeps). The same footage, begun a moment later: how much a result owes to where the
    clip happens to begin."""
    if isinstance(k, bool) or int(k) != k or k < 0:
        raise DatasetError(f"start: a whole number of frames >= 0, not {k!r}")
    k = int(k)
    gt = {i - k: g for i, g in clip.gt.items() if i >= k}
    return dc_replace(clip, gt=gt, start=clip.start + k)


def read_clip_truth(path) -> dict[int, GTFrame]:
    """A clip's ground truth (``evaluate.read_ground_truth``); an empty file is a negative
    clip and gives ``{}``."""
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"{p}: ground-truth file not found")
    try:
        if not p.read_text().strip():
            return {}
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{p}: cannot read ({exc})") from None
    return read_ground_truth(p)


#: the highest frame rate a clip may state (a camera's; 1e300 in an fps.txt is a typo)
MAX_FPS = 1000.0

_FPS_LINE = re.compile(r"^\s*[-*]?\s*fps\s*[:=]\s*([0-9]*\.?[0-9]+)\s*$", re.I | re.M)


def _positive(text: str, where: Path) -> float:
    try:
        v = float(text)
    except ValueError:
        raise DatasetError(f"{where}: frame rate {text!r} is not a number") from None
    if not (0 < v <= MAX_FPS):
        raise DatasetError(f"{where}: frame rate must be above 0 and at most {MAX_FPS:g} "
                           f"frames/s, got {text!r}")
    return v


def clip_fps(folder: Path, video: Path | None, fallback: float | None) -> tuple[float, str]:
    """(fps, where it came from) for a clip folder; see the module docstring."""
    f = folder / "fps.txt"
    if f.is_file():
        return _positive(f.read_text(errors="replace").strip(), f), "fps.txt"
    info = folder / "info.md"
    if info.is_file():
        m = _FPS_LINE.search(info.read_text(errors="replace"))
        if m:
            return _positive(m.group(1), info), "info.md"
    if video is not None:
        cap = cv2.VideoCapture(str(video))
        rate = cap.get(cv2.CAP_PROP_FPS) if cap.isOpened() else 0.0
        cap.release()
        if rate and rate > 0 and math.isfinite(rate):
            return float(rate), "video"
    if fallback is not None:
        return _positive(str(fallback), Path("--fps")), "--fps"
    raise DatasetError(f"{folder}: no frame rate (add fps.txt or an 'fps: N' line to "
                       "info.md, or pass --fps)")


def _footage(folder: Path) -> tuple[Path | None, Path | None]:
    videos = sorted(p for p in folder.glob("clip.*") if p.suffix.lower() in VIDEO_EXTS)
    frames = folder / "frames"
    if len(videos) > 1:
        raise DatasetError(f"{folder}: several clip videos ({', '.join(p.name for p in videos)})")
    if videos and frames.is_dir():
        raise DatasetError(f"{folder}: both {videos[0].name} and frames/; keep one")
    if videos:
        return videos[0], None
    if frames.is_dir():
        if not any(p.suffix.lower() in IMAGE_EXTS for p in frames.iterdir()):
            raise DatasetError(f"{frames}: no images ({', '.join(IMAGE_EXTS)})")
        return None, frames
    return None, None


def discover_clips(root, fps: float | None = None) -> list[Clip]:
    """The clip folders under ``root`` in name order (see the module docstring); raises
    ``DatasetError`` for a folder that lacks footage, ground truth or a frame rate."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: no such folder")
    clips = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        video, frames = _footage(folder)
        gt_path = folder / "gt.txt"
        if video is None and frames is None and not gt_path.is_file():
            continue                                    # not a clip folder
        if video is None and frames is None:
            raise DatasetError(f"{folder}: gt.txt but no footage (clip.mp4 or frames/)")
        if not gt_path.is_file():
            raise DatasetError(f"{folder}: footage but no gt.txt (an empty gt.txt marks a "
                               "clip without a diver)")
        rate, where = clip_fps(folder, video, fps)
        clips.append(Clip(folder.name, folder, video or frames, rate, where,
                          read_clip_truth(gt_path)))
    if not clips:
        raise DatasetError(f"{root}: no clip folders (each needs clip.mp4 or frames/, and "
                           "gt.txt)")
    return clips


# ----------------------------------------------------------------------- running
def _centre_rows(frames) -> tuple[list[dict], tuple[int, int]]:
    rows, size = [], (0, 0)
    for i, stamp, img in frames:
        h, w = img.shape[:2]
        size = (w, h)
        rows.append({"frame": i, "stamp": f"{stamp:.6f}", "state": "tracking",
                     "x": f"{w / 2:.2f}", "y": f"{h / 2:.2f}", "confidence": "1.000",
                     "direction": ""})
    return rows, size


def run_method(frames, method: str, params=None, sampler=None, truth=None):
    """Track ``frames`` (an iterable of ``(index, stamp, image)``) with one method.

    Returns (track rows as ``offline.run_frames`` writes them, (width, height), detector
    status counts). With ``sampler`` (a ``RegionSampler``) and ``truth`` (frame ->
    GTFrame), the detector's maps of every frame are added to the sampler."""
    if method == "centre":
        rows, size = _centre_rows(frames)
        return rows, size, {}
    if method not in ("ours", *PAPER_MODES):
        raise ValueError(f"unknown method {method!r}")
    pipe = Pipeline(params_file=params, detector_overrides=PAPER_MODES.get(method))
    if sampler is not None:
        if pipe.detector_config.scoring != "map":
            raise DatasetError(f"--roc needs the detector's maps, which only scoring: map "
                               f"makes (the parameters give {pipe.detector_config.scoring!r})")
        pipe.detector.keep_maps = True
    size = [0, 0]
    status: dict[str, int] = {}

    def step(i, img, out):
        size[:] = img.shape[1], img.shape[0]
        if out.spectra is None:
            return
        status[out.spectra.status] = status.get(out.spectra.status, 0) + 1
        if sampler is not None and out.spectra.maps is not None:
            g = truth.get(i) if truth else None
            sampler.add(out.spectra.maps, g.boxes if g else [], (size[0], size[1]))

    run = run_frames(frames, pipeline=pipe, on_step=step)
    return run.rows, (size[0], size[1]), status


def score_clip(clip: Clip, params=None, methods=METHODS, sampler=None, log=None) -> dict:
    """{method: evaluate() metrics (public keys) + ``detector_status``} for one clip."""
    window = detector_window(params)
    out = {}
    for m in methods:
        t0 = time.perf_counter()
        rows, size, status = run_method(clip.frames(), m, params,
                                        sampler if m == "ours" else None, clip.gt)
        res = public(evaluate(rows, clip.gt, image_size=size, window_s=window))
        res["detector_status"] = status
        res["image_size"] = list(size)
        out[m] = res
        if log:
            log(f"{clip.name}{f' (from frame {clip.start})' if clip.start else ''}: "
                f"{METHOD_LABELS[m]}: {len(rows)} frames, "
                f"{time.perf_counter() - t0:.1f} s")
    return out


def dataset_results(root, params=None, fps=None, roc: bool = False,
                    scene_seconds: float = ROC_SCENE_SECONDS, log=None, every: int = 1,
                    scale: float = 1.0, starts: int = 1) -> dict:
    """Score every clip in ``root`` with every method; with ``roc`` also the separation
    of the final score and its cues on the clips and on generated scenes; ``every`` and
    ``scale`` resample every clip first (``resampled``). With ``starts`` K > 1 every clip
    is also scored started 1 .. K-1 frames later (``started``), under the clip's
    ``"starts"`` (one ``score_clip`` result each, in order; a start that leaves no frame, or
    no diver in a diver clip, ends the list)."""
    if isinstance(starts, bool) or int(starts) != starts or not 1 <= starts <= MAX_STARTS:
        raise DatasetError(f"starts: a whole number of runs in [1, {MAX_STARTS}], not "
                           f"{starts!r}")
    starts = int(starts)
    t0 = time.perf_counter()
    clips = [resampled(c, every, scale) for c in discover_clips(root, fps)]
    clips_s = RegionSampler() if roc else None
    res: dict = {"footage": str(root), "params": str(params) if params else None,
                 "every": int(every), "scale": float(scale), "starts": starts,
                 "clips": {}}
    for c in clips:
        res["clips"][c.name] = {"fps": c.fps, "fps_from": c.fps_from,
                                "negative": c.negative,
                                "methods": score_clip(c, params, sampler=clips_s, log=log)}
        if starts > 1:
            res["clips"][c.name]["starts"] = later_starts(c, starts, params, log)
    if roc:
        gen = sample_scenes(params, scene_seconds, log=log)
        res["separation"] = separation({"clips": clips_s, "generated": gen})
        res["_samplers"] = {"clips": clips_s, "generated": gen}
    res["seconds"] = time.perf_counter() - t0
    return res


def later_starts(clip: Clip, starts: int, params=None, log=None) -> list[dict]:
    """``score_clip`` of ``clip`` started 1 .. ``starts`` - 1 frames later, while the
    start leaves frames (and, for a diver clip, a diver)."""
    out = []
    for k in range(1, starts):
        s = started(clip, k)
        if s.negative != clip.negative:
            break
        r = score_clip(s, params, log=log)
        if not next(iter(r.values()))["frames"]:
            break
        out.append(r)
    return out


def sample_scenes(params=None, seconds: float = ROC_SCENE_SECONDS, seed: int = ROC_SCENE_SEED,
                  scenes=None, log=None) -> RegionSampler:
    """The detector's maps on every generated scene type (SYNTHETIC, ``seed``,
    ``seconds`` long, 10 fps), sampled against the generator's truth."""
    sampler = RegionSampler()
    for name in scenes or SCENES:
        truth: dict[int, GTFrame] = {}

        def frames(name=name, truth=truth):
            for f in render_scene(name, seed=seed, fps=10.0, duration=seconds):
                truth[f.index] = GTFrame([tuple(d.box) for d in f.truth.divers],
                                         [tuple(d.centre) for d in f.truth.divers])
                yield f.index, f.stamp, f.image

        t0 = time.perf_counter()
        run_method(frames(), "ours", params, sampler, truth)
        if log:
            log(f"scene {name} (SYNTHETIC, seed {seed}): {len(truth)} frames, "
                f"{time.perf_counter() - t0:.1f} s")
    return sampler


# ------------------------------------------------------------------- reporting
def _cell(v, pct=False, unit=""):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{100 * v:.1f}%" if pct else f"{v:.2f}{unit}"


def _num(v, digits=3):
    return "n/a" if v is None else f"{v:.{digits}g}" if abs(v) < 1e-2 else f"{v:.{digits}f}"


def _resampling(res: dict) -> str:
    every, scale = res.get("every", 1), res.get("scale", 1.0)
    if every == 1 and scale == 1.0:
        return ""
    return (f" Every clip resampled: 1 frame in {every} kept (the fps column is the rate "
            f"that leaves), frames resized x{scale:g}, boxes with them.")


def _span(values, pct=False, unit="") -> str:
    """'min / median / max' of ``values`` (None = never), with how many were None."""
    got = sorted(v for v in values if v is not None)
    never = len(values) - len(got)
    if not got:
        return "never" if values else "n/a"
    mid = got[len(got) // 2] if len(got) % 2 else 0.5 * (got[len(got) // 2 - 1]
                                                         + got[len(got) // 2])
    text = " / ".join(_cell(v, pct, unit) for v in (got[0], mid, got[-1]))
    return text + (f"; never in {never}" if never else "")


def _spread_table(res: dict) -> list[str]:
    """The start-offset table of ``dataset_results(starts=K)``: per clip and method the
    spread over the runs (start 0 and each later start)."""
    if not any(c.get("starts") for c in res["clips"].values()):
        return []
    out = ["", f"Start-offset spread: each clip also started 1 to {res['starts'] - 1} frames "
           "later (the same footage, begun a moment later; start 0 is the table above). "
           "Per method, min / median / max over the runs; a diver clip never acquired "
           "counts as a 0 % hit rate, and 'never' as no acquisition time.", "",
           "| clip | method | runs | hit rate | acquire after window | false-track /1000 |",
           "|---|---|---|---|---|---|"]
    for name, c in res["clips"].items():
        runs = [c["methods"], *c.get("starts", [])]
        neg = c["negative"]
        for m in c["methods"]:
            rs = [r[m] for r in runs if m in r]
            hit = [r.get("hit_rate") for r in rs]
            acq = [r.get("acquire_after_window_s") for r in rs]
            ft = [r.get("false_track_per_1000") for r in rs]
            out.append(f"| {name}{' (negative)' if neg else ''} | {METHOD_LABELS.get(m, m)} | "
                       f"{len(rs)} | {'n/a' if neg else _span(hit, pct=True)} | "
                       f"{'n/a' if neg else _span(acq, unit=' s')} | "
                       f"{_span(ft) if any(v is not None for v in ft) else 'n/a'} |")
    return out


def format_markdown(res: dict) -> str:
    """The clip table (and, with a separation, its AUC and threshold tables)."""
    out = [f"Real footage: `{res['footage']}`"
           + (f", parameters `{res['params']}`" if res.get("params") else ", default "
              "parameters") + ". Baselines: the paper's modes are the same parameters "
           "with `layout: paper` and `scoring: ratio` / `bhattacharyya`; always centre "
           "reports the image centre as tracking in every frame."
           + _resampling(res), "",
           "| clip | fps | method | frames | hit rate | centre error median | acquire after "
           "window | re-acq. | false-track /1000 | fragments |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    notes = []
    for name, c in res["clips"].items():
        label = name + (" (negative)" if c["negative"] else "")
        fps = f"{c['fps']:.2f} ({c['fps_from']})"
        for m, r in c["methods"].items():
            ce = (r.get("centre_error_px") or {}).get("median")
            ra = r.get("reacquire_s") or {}
            out.append(f"| {label} | {fps} | {METHOD_LABELS.get(m, m)} | {r['frames']} | "
                       f"{_cell(r.get('hit_rate'), pct=True)} | {_cell(ce, unit=' px')} | "
                       f"{_cell(r.get('acquire_after_window_s'), unit=' s')} | "
                       f"{ra.get('count', 0)} | {_cell(r.get('false_track_per_1000'))} | "
                       f"{r['fragments']} |")
            odd = {s: n for s, n in (r.get("detector_status") or {}).items()
                   if s not in (STATUS_OK, STATUS_NO_CANDIDATE)}
            for s, n in odd.items():
                notes.append(f"- {name}, {METHOD_LABELS.get(m, m)}: {n} frames with "
                             f"detector status \"{s}\"")
    if notes:
        out += ["", *notes]
    out += _spread_table(res)
    sep = res.get("separation")
    if sep:
        groups = list(next(iter(sep["per_place"].values())))
        out += ["", "Separation (AUC of the rule score >= t; per place: map places inside a "
                "ground-truth box against places outside every box; per frame: the frame's "
                "largest final score against whether it has a diver; clips = the clip folders "
                "above, generated = every SYNTHETIC scene type, seed 2):", "",
                "| map | " + " | ".join(f"AUC {g}" for g in groups) + " |",
                "|---|" + "---|" * len(groups)]
        for key, d in sep["per_place"].items():
            out.append(f"| {key} (per place) | "
                       + " | ".join(_num(d[g]["auc"]) for g in groups) + " |")
        d = sep["per_frame"]["score"]
        out.append("| score (per frame) | " + " | ".join(_num(d[g]["auc"]) for g in groups)
                   + " |")
        out += ["", "Final-score thresholds (lowest t with at most the given false-positive "
                "rate; '<' = below one negative, t is then just above the largest):", "",
                "| footage | kind | FPR | threshold | TPR | negatives |",
                "|---|---|---|---|---|---|"]
        for g, th in sep["thresholds"].items():
            for kind in ("per_place", "per_frame"):
                for t in th[kind]:
                    out.append(f"| {g} | {kind.replace('_', ' ')} | "
                               f"{'' if t['resolved'] else '<'}{t['fpr_target']:g} | "
                               f"{_num(t['threshold'])} | {_cell(t['tpr'], pct=True)} | "
                               f"{t['n_neg']} |")
    out += ["", f"Run time {res['seconds']:.0f} s."]
    return "\n".join(out)


def to_json(res: dict) -> str:
    """``dataset_results``' result as JSON, without its private (``_``) keys."""
    return json.dumps({k: v for k, v in res.items() if not k.startswith("_")}, indent=2)


def stderr_log(msg: str) -> None:
    """A progress line on stderr (the ``log`` of ``dataset_results`` from the CLI)."""
    print(msg, file=sys.stderr, flush=True)
