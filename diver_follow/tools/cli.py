"""diver-follow: find, track and follow a scuba diver by its flipper kick.

``main(argv)`` parses one subcommand and returns its exit status: 0 done, 2 a user error
(one line on stderr), 130 interrupted. The offline subcommands (track, evaluate, results,
synth, reference, params) never import rclpy; demo, replay, record, soak and bench's
latency run do."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from pathlib import Path

from diver_follow import footage
from diver_follow.bags import BagError, read_truth
from diver_follow.config_tables import check_file, render_markdown, render_yaml
from diver_follow.image import luminance
from diver_follow.params import ParamError, build_config
from diver_follow.pipeline import core_values, load_node_params
from diver_follow.detector import (DETECTOR_PARAMS, DetectorConfig, build_reference,
                                  save_reference)
from diver_follow.tools import dataset, kickrate, separation
from diver_follow.tools.bench import run_bench, setup_peer_venv
from diver_follow.tools.evaluate import (EvalError, evaluate, format_report, plot_error,
                                         read_ground_truth, read_track_csv, truth_by_stamp,
                                         write_json)
from diver_follow.tools.offline import detector_window, run_track
from diver_follow.tools.results import results_table
from diver_follow.tools.sources import SourceError, open_source, truth_candidates, truth_file
from diver_follow.tools.synth_out import write_synth


def _positive(text: str) -> float:
    """argparse type: a finite number above 0 (a rate, a duration, a frame rate)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return v


def _non_negative(text: str) -> float:
    """argparse type: a finite number of at least 0 (an offset)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"must be a number of at least 0, got {text!r}")
    return v


def _roi(text: str):
    try:
        x, y, w, h = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--roi wants x,y,w,h in pixels, got {text!r}")
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError("--roi width and height must be positive")
    return x, y, w, h


def _size(text: str):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size wants WxH, got {text!r}")
    return w, h


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="diver-follow", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")

    s = sub.add_parser("demo", help="the three nodes over DDS on the shipped bag (or --sim)")
    s.add_argument("--bag", default=None, help="bag to replay (default: the shipped "
                   "bags/pool, from the installed share directory)")
    s.add_argument("--sim", action="store_true", help="closed-loop simulator instead of a bag")
    s.add_argument("--out", default=None, help="folder for the recording, video, plot "
                   "(default out/demo, with --sim out/demo_sim)")
    s.add_argument("--record-camera", action="store_true",
                   help="also record the camera images (large; off by default)")
    s.add_argument("--duration", type=_positive, default=None, help="sim seconds (with --sim)")
    s.add_argument("--rate", type=_positive, default=1.0, help="replay rate factor")

    s = sub.add_parser("track", help="detector + tracker on a bag, video or image folder")
    s.add_argument("source")
    s.add_argument("--out", default=None, help="track CSV (default: <source name>.track.csv)")
    s.add_argument("--params", default=None, help="parameter YAML (the nodes' format)")
    s.add_argument("--fps", type=_positive, default=None, help="frame rate for video/images")
    s.add_argument("--topic", default=None, help="camera topic in a bag (default: found)")
    s.add_argument("--video", default=None, help="write annotated footage (.mp4)")
    s.add_argument("--plot", default=None, help="write the track/spectra plot (.png)")
    s.add_argument("--no-progress", action="store_true")

    s = sub.add_parser("evaluate", help="score a track (CSV, or footage to track) against "
                       "ground truth")
    s.add_argument("source", help="a track CSV, or footage (bag/video/images) to track first")
    s.add_argument("--gt", default=None, help="ground-truth CSV (generator or MOTChallenge); "
                   "default: the bag's /ground_truth topic")
    s.add_argument("--params", default=None)
    s.add_argument("--fps", type=_positive, default=None)
    s.add_argument("--image-size", type=_size, default=None, help="WxH (for a track CSV)")
    s.add_argument("--json", action="store_true", help="print JSON")
    s.add_argument("--plot", default=None, help="error-over-time plot (.png)")

    s = sub.add_parser("results", help="evaluate every shipped bag and generated scene type "
                       "(the README's results table), or with --footage a folder of clips")
    s.add_argument("--seconds", type=_positive, default=20.0, help="generated scene length")
    s.add_argument("--json", action="store_true", help="print JSON instead of Markdown")
    s.add_argument("--params", default=None, help="parameter YAML (the nodes' format)")
    s.add_argument("--footage", default=None, metavar="DIR",
                   help="score every clip folder in DIR (clip.mp4 or frames/, gt.txt in "
                   "MOTChallenge format, empty = no diver) with this detector and the "
                   "baselines (the paper's two modes, an always-centre tracker)")
    s.add_argument("--fps", type=_positive, default=None,
                   help="with --footage: frame rate for clips that state none (no fps.txt, "
                   "no 'fps: N' in info.md, not in the video)")
    s.add_argument("--out", default=None, metavar="OUT.md", help="also write the Markdown "
                   "table to this file")
    s.add_argument("--roc", default=None, metavar="ROC.png",
                   help="with --footage: plot score distributions and ROC curves per cue "
                   "(clips and generated scenes) and add AUCs and thresholds to the table")
    s.add_argument("--roc-seconds", type=_positive, default=8.0,
                   help="length of each generated scene in the ROC (s)")
    s.add_argument("--every", type=int, default=1, metavar="N",
                   help="with --footage: keep every N-th frame of each clip (its frame rate / "
                   "N): how the result depends on the camera's frame rate")
    s.add_argument("--scale", type=_positive, default=1.0, metavar="F",
                   help="with --footage: resize every frame (and box) by F: how the result "
                   "depends on the image size")
    s.add_argument("--starts", type=int, default=1, metavar="K",
                   help="with --footage: also run every clip started 1 .. K-1 frames later "
                   "and add the spread (min / median / max) of each metric over the K runs: "
                   "how much a number owes to where the clip begins")

    s = sub.add_parser("kick-rate", help="measure each annotated diver's kick frequency in "
                       "a folder of clips (box-following crops, spectrum over its 1/f fit)")
    s.add_argument("--footage", required=True, metavar="DIR", help="clip folders as for "
                   "results --footage")
    s.add_argument("--window", type=_positive, default=6.0, help="analysis window (s)")
    s.add_argument("--json", action="store_true", help="print JSON")

    s = sub.add_parser("synth", help="generate SYNTHETIC dive footage with ground truth")
    s.add_argument("--list", action="store_true", help="list scene types")
    s.add_argument("--scene", default="pool_across")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--fps", type=_positive, default=10.0)
    s.add_argument("--duration", type=_positive, default=None, help="seconds")
    s.add_argument("--out", default=None, help="bag folder, .mp4, or image folder (with "
                   "--images)")
    s.add_argument("--images", action="store_true", help="write PNG frames to --out")
    s.add_argument("--default-bags", default=None, metavar="DIR",
                   help="regenerate the committed bags into DIR")

    s = sub.add_parser("reference", help="build a reference kick spectrum from footage")
    s.add_argument("source")
    s.add_argument("--roi", type=_roi, required=True, help="x,y,w,h of the diver's fins")
    s.add_argument("--out", default="reference_spectrum.yaml")
    s.add_argument("--fps", type=_positive, default=None)
    s.add_argument("--topic", default=None)
    s.add_argument("--params", default=None)

    s = sub.add_parser("replay", help="publish a bag's topics with their timing and /clock")
    s.add_argument("bag")
    s.add_argument("--rate", type=_positive, default=1.0)
    s.add_argument("--start", type=_non_negative, default=0.0, help="start offset (s)")
    s.add_argument("--loop", action="store_true")
    s.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    s.add_argument("--topics", nargs="*", default=None)
    s.add_argument("--decompress", action="store_true",
                   help="also publish CompressedImage topics as sensor_msgs/Image on "
                   "<topic without /compressed>")

    s = sub.add_parser("record", help="record topics to an MCAP bag until Ctrl-C")
    s.add_argument("out")
    s.add_argument("--topics", nargs="+", required=True)
    s.add_argument("--duration", type=_positive, default=None)

    s = sub.add_parser("bench", help="benchmarks: per-stage cost, floor, peers, latency")
    s.add_argument("--json", action="store_true")
    s.add_argument("--quick", action="store_true", help="fewer frames and sizes")
    s.add_argument("--no-peers", action="store_true")
    s.add_argument("--peers-setup", action="store_true",
                   help="create or update the peers' OpenCV-contrib venv in the user cache "
                   "(pip, needs the network), then exit; without it the peers are skipped")
    s.add_argument("--no-latency", action="store_true")
    s.add_argument("--out", default=None, help="folder for the node logs (default out/bench)")

    s = sub.add_parser("soak", help="long replay through the nodes: memory, queues, drops")
    s.add_argument("--bag-seconds", type=_positive, default=3600.0)
    s.add_argument("--bag", default=None, help="bag to loop (default: the shipped bags/pool)")
    s.add_argument("--json", action="store_true")

    s = sub.add_parser("params", help="print the parameter tables as ROS 2 YAML")
    s.add_argument("--check", default=None, metavar="YAML",
                   help="validate a parameter file instead")
    s.add_argument("--markdown", action="store_true",
                   help="print docs/parameters.md (every key's meaning, unit, range) instead")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(COMMANDS[args.cmd](args) or 0)
    except (SourceError, BagError, EvalError, ParamError, OSError, ValueError) as exc:
        # ours, a path that cannot be read or written (a folder, no permission,
        # /dev/null/x), or a value no option check caught: one line, not a traceback
        print(f"diver-follow {args.cmd}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"diver-follow {args.cmd}: interrupted", file=sys.stderr)
        return 130


# ---------------------------------------------------------------------------- commands
def cmd_track(a):
    out = a.out or f"{Path(a.source).name.rstrip('/')}.track.csv"
    run = run_track(a.source, out, params=a.params, fps=a.fps, topic=a.topic, video=a.video,
                    plot=a.plot, progress=None if not a.no_progress else False)
    s = run.summary()
    acq = s["time_to_first_acquisition_s"]
    print(f"frames: {s['frames']}  speed: {s['processing_fps']:.0f} frames/s")
    if s["duplicate_frames"]:
        print(f"warning: {s['duplicate_frames']} frames repeated the stamp of the frame "
              "before them and were not used (a bag recorded with one stamp?)",
              file=sys.stderr)
    print("first acquisition: " + (f"{acq:.2f} s after the first full window"
                                   if acq is not None else "never"))
    print(f"tracking: {100 * s['fraction_tracking']:.1f}% of frames")
    print(f"track CSV: {out}" + (f"\nvideo: {a.video}" if a.video else "")
          + (f"\nplot: {a.plot}" if a.plot else ""))
    return 0


def _gt_for(source: str, gt_path):
    """The ground-truth file for footage that is no bag: ``--gt``, else the first of
    ``sources.truth_candidates`` that exists (a bag's own truth: ``truth_by_stamp``)."""
    if gt_path:
        return gt_path
    p = Path(source)
    src = open_source(p)
    found = truth_file(src)
    if found is None:
        raise EvalError(f"--gt is needed: no ground truth found for {p} (looked for "
                        f"{', '.join(str(c) for c in truth_candidates(src))})")
    return found


def cmd_evaluate(a):
    size = a.image_size
    window = detector_window(a.params)
    gt = None
    if a.source.endswith(".csv"):
        rows = read_track_csv(a.source)
        if a.gt is None:
            raise EvalError("--gt is needed with a track CSV")
        gt_path = a.gt
    else:
        # footage's truth file is looked for before the (long) tracking run; a bag's own
        # truth after it, so that a broken bag is reported as footage first
        is_bag = open_source(a.source, fps=a.fps).kind == "bag"
        gt_path = a.gt if is_bag else _gt_for(a.source, a.gt)
        run = run_track(a.source, None, params=a.params, fps=a.fps, progress=False)
        rows = run.rows
        size = size or run.image_size
        if gt_path is None:   # a bag's own /ground_truth, matched to its frames by stamp
            gt = truth_by_stamp(read_truth(Path(a.source)), rows, a.source)
    if gt is None:
        gt = read_ground_truth(gt_path)
    res = evaluate(rows, gt, image_size=size or (768, 576), window_s=window)
    if a.plot:
        plot_error(res, a.plot)
    print(write_json(res) if a.json else format_report(res))
    return 0


def cmd_results(a):
    if a.footage is None:
        if (a.roc or a.fps is not None or a.out or a.every != 1 or a.scale != 1.0
                or a.starts != 1):
            raise SystemExit("diver-follow results: --roc, --fps, --out, --every, --scale "
                             "and --starts need --footage DIR")
        print(results_table(seconds=a.seconds, as_json=a.json, params=a.params))
        return 0
    res = dataset.dataset_results(a.footage, params=a.params, fps=a.fps, roc=bool(a.roc),
                                  scene_seconds=a.roc_seconds, log=dataset.stderr_log,
                                  every=a.every, scale=a.scale, starts=a.starts)
    if a.roc:
        separation.plot_separation(res["_samplers"], a.roc)
    md = dataset.format_markdown(res)
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(md + "\n")
    print(dataset.to_json(res) if a.json else md)
    return 0


def cmd_kick_rate(a):
    print(kickrate.report(a.footage, window_s=a.window, as_json=a.json))
    return 0


def cmd_synth(a):
    if a.list:
        for name, spec in footage.SCENES.items():
            print(f"{name}: {getattr(spec, 'description', '')}")
        return 0
    if a.default_bags:
        footage.make_default_bags(a.default_bags)
        print(f"wrote the default bags to {a.default_bags}")
        return 0
    if not a.out:
        raise SystemExit("diver-follow synth: --out is needed (bag folder, .mp4 or --images)")
    n = write_synth(a.scene, a.seed, a.fps, a.duration, a.out, images=a.images)
    print(f"wrote {n} SYNTHETIC frames of scene {a.scene!r} (seed {a.seed}) to {a.out}")
    return 0


def cmd_reference(a):
    cfg = build_config(DetectorConfig, DETECTOR_PARAMS,
                       core_values(load_node_params(a.params, "detector"), DETECTOR_PARAMS))
    src = open_source(a.source, fps=a.fps, topic=a.topic)
    frames, stamps = [], []
    for _, stamp, img in src.frames():
        frames.append(luminance(img))
        stamps.append(stamp)
    freqs, amp = build_reference(frames, stamps, a.roi, cfg)
    save_reference(a.out, freqs, amp, {"source": str(a.source), "roi": list(a.roi)})
    print(f"reference spectrum from {len(frames)} frames written to {a.out}")
    return 0


def cmd_replay(a):
    from diver_follow.tools.replay import replay_main  # deferred: imports rclpy

    return replay_main(a)


def cmd_record(a):
    from diver_follow.tools.replay import record_main  # deferred: imports rclpy

    return record_main(a)


def cmd_demo(a):
    if a.sim:
        from diver_follow.tools.simdemo import run_sim_demo  # deferred: imports rclpy

        return run_sim_demo(a)
    from diver_follow.tools.demo import run_demo  # deferred: imports rclpy

    return run_demo(a)


def cmd_bench(a):
    if a.peers_setup:
        py, note = setup_peer_venv()
        print(f"bench peers: {note}")
        return 0 if py is not None else 1

    # with --json the tables go to stderr, so stdout is the JSON alone
    with contextlib.redirect_stdout(sys.stderr) if a.json else contextlib.nullcontext():
        res = run_bench(quick=a.quick, peers=not a.no_peers, latency=not a.no_latency,
                        out=a.out)
    if a.json:
        print(json.dumps(res, indent=2))
    return 0


def cmd_soak(a):
    from diver_follow.tools.soak import run_soak  # deferred: imports rclpy

    res = run_soak(bag_seconds=a.bag_seconds, bag=a.bag)
    if a.json:
        print(json.dumps(res, indent=2))
    return 0


def cmd_params(a):
    if a.check:
        check_file(a.check)
        print(f"{a.check}: every key valid")
        return 0
    sys.stdout.write(render_markdown() if a.markdown else render_yaml())
    return 0


COMMANDS = {"track": cmd_track, "evaluate": cmd_evaluate, "results": cmd_results,
            "synth": cmd_synth, "reference": cmd_reference, "replay": cmd_replay,
            "record": cmd_record, "demo": cmd_demo, "bench": cmd_bench, "soak": cmd_soak,
            "params": cmd_params, "kick-rate": cmd_kick_rate}


if __name__ == "__main__":
    raise SystemExit(main())
