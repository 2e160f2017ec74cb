"""The user's tool: synth -> track (video, image folder, bag) -> evaluate, clear errors,
and the nodes on a bag giving the same track as `diver-follow track` on that bag."""

import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from diver_follow.tools.offline import CSV_COLUMNS, run_track

ROOT = Path(__file__).resolve().parent.parent


def cli(*args, check=True):
    r = subprocess.run([sys.executable, "-m", "diver_follow.tools.cli", *map(str, args)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    if check:
        assert r.returncode == 0, r.stdout + r.stderr
    return r


def read_rows(path):
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        return header, list(reader)


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    d = tmp_path_factory.mktemp("footage")
    cli("synth", "--scene", "pool_away", "--duration", "4", "--out", d / "clip.mp4")
    cli("synth", "--scene", "pool_away", "--duration", "4", "--images", "--out", d / "imgs")
    cli("synth", "--scene", "pool_away", "--duration", "4", "--out", d / "bag")
    return d


@pytest.mark.parametrize("source,extra", [("clip.mp4", []), ("imgs", ["--fps", "10"]),
                                          ("bag", [])])
def test_track_writes_the_csv_columns(footage, tmp_path, source, extra):
    out = tmp_path / "t.csv"
    r = cli("track", footage / source, "--out", out, "--no-progress", *extra)
    assert "frames: 40" in r.stdout and "first acquisition" in r.stdout
    header, rows = read_rows(out)
    assert tuple(header) == CSV_COLUMNS
    assert len(rows) == 40
    for row in rows:
        assert row[2] in ("searching", "tracking", "lost")
        if row[2] == "searching":
            assert row[3] == row[4] == ""


def test_evaluate_generator_and_mot_ground_truth(footage, tmp_path):
    out = tmp_path / "t.csv"
    cli("track", footage / "clip.mp4", "--out", out, "--no-progress")
    r = cli("evaluate", out, "--gt", footage / "clip.gt.csv", "--json")
    import json

    res = json.loads(r.stdout)
    assert res["frames"] == 40 and res["diver_frames"] == 40
    # the same truth in MOTChallenge form (1-based frames, no header)
    gt_rows = list(csv.DictReader(open(footage / "clip.gt.csv")))
    mot = tmp_path / "gt.txt"
    mot.write_text("".join(f"{int(g['frame']) + 1},{g['id']},{g['x']},{g['y']},{g['w']},"
                           f"{g['h']},1,-1,-1,-1\n" for g in gt_rows if g["id"]))
    r2 = cli("evaluate", out, "--gt", mot, "--json")
    assert json.loads(r2.stdout)["diver_frames"] == 40
    assert json.loads(r2.stdout)["hit_rate"] == res["hit_rate"]
    # evaluate straight from a bag uses the bag's own ground truth
    r3 = cli("evaluate", footage / "bag", "--json")
    assert json.loads(r3.stdout)["diver_frames"] == 40


def test_evaluate_scores_a_perfect_and_a_wrong_track(tmp_path):
    from diver_follow.tools.evaluate import GTFrame, evaluate

    gt = {i: GTFrame([(100, 100, 50, 50)], [(125, 125)]) for i in range(20)}
    gt.update({i: GTFrame([], []) for i in range(20, 30)})
    good = [{"frame": i, "stamp": str(i / 10), "state": "tracking" if i >= 5 else "searching",
             "x": "125" if i >= 5 else "", "y": "125" if i >= 5 else ""} for i in range(30)]
    res = evaluate(good, gt, window_s=0.0)
    assert res["hit_rate"] == 1.0 and res["time_to_acquire_s"] == pytest.approx(0.5)
    assert res["false_track_per_1000"] == 1000.0  # tracking on the 10 no-diver frames
    bad = [dict(r, x="400" if r["x"] else "", y="400" if r["y"] else "") for r in good]
    assert evaluate(bad, gt)["hit_rate"] == 0.0


@pytest.mark.parametrize("args,needle", [
    (["track", "/no/such/thing"], "no such file"),
    (["evaluate", "/no/such.csv", "--gt", "/no/gt.csv"], "not found"),
    (["track", "package.xml"], "not a rosbag2 folder"),
])
def test_wrong_paths_give_one_clear_line(args, needle):
    r = cli(*args, check=False)
    assert r.returncode == 2
    assert needle in r.stderr and "Traceback" not in r.stderr


def test_unreadable_video_is_a_clear_error(tmp_path):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"\0garbage" * 100)
    r = cli("track", bad, check=False)
    assert r.returncode == 2 and "Traceback" not in r.stderr and str(bad) in r.stderr


def test_params_prints_the_yaml():
    r = cli("params")
    assert r.stdout == (ROOT / "config" / "diver_follow.yaml").read_text()


def _blob_bag(path, n=45, fps=10.0):
    """A bag of a simple kicking blob (so that the track is non-trivial)."""
    from diver_follow.bags import write_scene_bag
    from diver_follow.footage import Frame, FrameTruth

    sys.path.insert(0, str(ROOT / "test"))
    from test_node_pipeline import kicking_frame

    import cv2

    frames = [Frame(k, k / fps, cv2.cvtColor(kicking_frame(k), cv2.COLOR_GRAY2BGR),
                    FrameTruth()) for k in range(n)]
    write_scene_bag(path, frames, compressed=False, scene="test_blob", seed=0)


def test_nodes_on_a_bag_give_the_same_track_as_track(tmp_path, ros_context, executor, spin):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Image

    from diver_follow import image as im
    from diver_follow import wire
    from diver_follow.bags import iter_images
    from diver_follow.nodes.common import CAMERA_QOS, STREAM_QOS, header_at
    from diver_follow.nodes.detector import DetectorNode
    from diver_follow.nodes.tracker import TrackerNode

    bag = tmp_path / "blob"
    _blob_bag(bag)
    offline = run_track(bag, progress=False).rows
    det = DetectorNode(context=ros_context,
                       parameter_overrides=[Parameter("queue_depth", value=100)])
    trk = TrackerNode(context=ros_context)
    io = Node("equiv_io", context=ros_context)
    pub = io.create_publisher(Image, "image", CAMERA_QOS)
    tracks = {}
    io.create_subscription(DiagnosticArray, "diver/track",
                           lambda m: tracks.setdefault(round(wire.stamp_to_sec(
                               m.header.stamp), 6), wire.decode_track(m)), STREAM_QOS)
    for n in (det, trk, io):
        executor.add_node(n)
    assert spin(executor, lambda: pub.get_subscription_count() > 0, 5)
    for stamp, img, _ in iter_images(bag):
        lum = img if img.ndim == 2 else img[:, :, 0]
        before = det.frames_done + det.rejected
        pub.publish(im.numpy_to_image(np.ascontiguousarray(lum), "mono8",
                                      header=header_at(stamp, "camera")))
        # one frame at a time, as the offline loop does
        spin(executor, lambda: det.frames_done + det.rejected > before
             or det.last_status.startswith("bootstrapping"), 5)
        spin(executor, lambda: round(stamp, 6) in tracks or det.frames_done == 0, 5)
    compared = 0
    for row in offline:
        t = tracks.get(round(float(row["stamp"]), 6))
        if t is None:
            assert row["state"] == "searching"  # bootstrapping: the nodes say nothing yet
            continue
        assert t.state == row["state"], (row, t)
        if row["x"]:
            assert t.x == pytest.approx(float(row["x"]), abs=0.01)
            assert t.y == pytest.approx(float(row["y"]), abs=0.01)
        compared += 1
    assert compared > 10 and any(r["state"] == "tracking" for r in offline)


def test_reference_from_footage_loads_into_the_detector(footage, tmp_path):
    from diver_follow.detector import DirectionalDetector, load_reference

    g = next(r for r in csv.DictReader(open(footage / "clip.gt.csv")) if r["id"])
    roi = ",".join(str(int(float(g[k]))) for k in ("x", "y", "w", "h"))
    out = tmp_path / "ref.yaml"
    r = cli("reference", footage / "clip.mp4", "--roi", roi, "--out", out)
    assert "reference spectrum" in r.stdout
    ref = load_reference(out)
    assert len(ref.freqs) == len(ref.amplitude) > 2
    assert all(f > 0 for f in ref.freqs) and max(ref.amplitude) > 0
    DirectionalDetector(reference=ref)  # accepted by the detector
    r = cli("reference", footage / "clip.mp4", "--roi", "1,2,3", check=False)
    assert r.returncode == 2 and "x,y,w,h" in r.stderr


def _bad_inputs(footage, tmp):
    """(args, what the one error line must say) for hostile inputs to the tools."""
    track = tmp / "t.csv"
    cli("track", footage / "clip.mp4", "--out", track, "--no-progress")
    (tmp / "typo.yaml").write_text("detector:\n  ros__parameters:\n    windw_s: 2.0\n")
    (tmp / "node.yaml").write_text("detecter:\n  ros__parameters:\n    window_s: 2.0\n")
    (tmp / "nan.txt").write_text("1,1,nan,10,50,50,1,-1,-1,-1\n")
    (tmp / "negw.txt").write_text("1,1,10,10,-5,50,1,-1,-1,-1\n")
    (tmp / "frame0.txt").write_text("0,1,10,10,50,50,1,-1,-1,-1\n")
    (tmp / "empty.csv").write_text(",".join(CSV_COLUMNS) + "\n")
    (tmp / "badframe.csv").write_text(",".join(CSV_COLUMNS) + "\nx,0.0,searching,,,,\n")
    (tmp / "outdir").mkdir()
    mot = tmp / "ok.txt"
    mot.write_text("1,1,10,10,50,50,1,-1,-1,-1\n")
    return [
        (["track", footage / "clip.mp4", "--params", tmp / "typo.yaml"], "windw_s"),
        (["track", footage / "clip.mp4", "--params", tmp / "node.yaml"], "detecter"),
        (["evaluate", track, "--gt", tmp / "nan.txt"], "line 1"),
        (["evaluate", track, "--gt", tmp / "negw.txt"], "w and h above 0"),
        (["evaluate", track, "--gt", tmp / "frame0.txt"], "from 1"),
        (["evaluate", tmp / "empty.csv", "--gt", mot], "no track rows"),
        (["evaluate", tmp / "badframe.csv", "--gt", mot], "line 2"),
        (["evaluate", track, "--gt", mot, "--image-size", "0x0"], "image size"),
        (["track", footage / "clip.mp4", "--out", tmp / "outdir", "--no-progress"],
         "outdir"),
        (["track", footage / "clip.mp4", "--out", "/dev/null/x.csv", "--no-progress"],
         "/dev/null/x.csv"),
    ]


def test_hostile_inputs_give_one_clear_line(footage, tmp_path):
    """Each bad input (a params file with a misspelt key or node block, ground truth with
    a NaN or negative box or a frame 0 in MOT form, an empty or malformed track CSV, an
    image size of 0, an output path that is a folder or cannot exist) stops the tool with
    exit status 2 and one line that names what is wrong, never a traceback (several ran
    on the defaults with status 0, or raised)."""
    for args, needle in _bad_inputs(footage, tmp_path):
        r = cli(*args, check=False)
        assert r.returncode == 2 and "Traceback" not in r.stderr, (args, r.stderr[-800:])
        assert needle in r.stderr, (args, r.stderr[-800:])


def test_a_corrupt_frame_number_in_mot_truth_costs_nothing(footage, tmp_path):
    """A MOT frame number of 999999999 (a corrupt line) is read as that frame, without
    filling in the billion frames before it (that ran out of memory); the frames between
    have no diver."""
    from diver_follow.tools.evaluate import read_ground_truth

    p = tmp_path / "gt.txt"
    p.write_text("1,1,10,10,50,50,1,-1,-1,-1\n999999999,1,10,10,50,50,1,-1,-1,-1\n")
    gt = read_ground_truth(p)
    assert len(gt) == 2 and gt[0].boxes and gt[999999998].boxes
    assert gt[5].boxes == [] and gt.get(5).boxes == [] and gt.get(10 ** 9) is None


def test_evaluate_on_footage_uses_its_own_image_size(footage, tmp_path):
    """The centre error as a fraction of the diagonal uses the footage's own size (it used
    768x576 for every video): the generated clip at half size, with its truth halved."""
    import json

    import cv2

    cap = cv2.VideoCapture(str(footage / "clip.mp4"))
    ok, frame = cap.read()
    h, w = frame.shape[0] // 2, frame.shape[1] // 2
    small = tmp_path / "small.mp4"
    out = cv2.VideoWriter(str(small), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (w, h))
    while ok:
        out.write(cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA))
        ok, frame = cap.read()
    out.release()
    rows = list(csv.DictReader(open(footage / "clip.gt.csv")))
    with open(tmp_path / "small.gt.csv", "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
        wr.writeheader()
        for r in rows:
            wr.writerow({k: (f"{float(v) / 2:g}" if k in ("x", "y", "w", "h", "cx", "cy")
                             and v not in ("", None) else v) for k, v in r.items()})
    res = json.loads(cli("evaluate", small, "--json").stdout)
    px, frac = res["centre_error_px"], res["centre_error_frac_diag"]
    assert px and frac
    assert frac["median"] == pytest.approx(px["median"] / math.hypot(w, h), rel=1e-6)


def test_bag_truth_is_matched_by_stamp():
    """A bag's /ground_truth is matched to the camera frames by header stamp: with the
    first truth messages missing, every later frame still gets its own truth (by list
    position each would have had the truth of a frame 20 later), and the gap is said."""
    from types import SimpleNamespace as NS

    from diver_follow.tools.evaluate import truth_by_stamp

    def msg(k):
        d = NS(box=(10.0 * k, 0.0, 5.0, 5.0), centre=(10.0 * k + 2.5, 2.5))
        return NS(stamp=100.0 + 0.1 * k, truth=NS(divers=[d]))
    rows = [{"frame": str(k), "stamp": f"{100.0 + 0.1 * k:.6f}"} for k in range(50)]
    gt = truth_by_stamp([msg(k) for k in range(20, 50)], rows)
    assert sorted(gt) == list(range(20, 50))
    assert all(gt[k].boxes == [(10.0 * k, 0.0, 5.0, 5.0)] for k in range(20, 50))


@pytest.mark.parametrize("args", [["--duration", "0"], ["--duration", "nan"], ["--fps", "0"],
                                  ["--fps", "nan"], ["--scene", "bogus"]])
def test_synth_refuses_what_makes_no_footage(tmp_path, args):
    """synth with no frames to make (a duration of 0, a rate of 0 or NaN, an unknown
    scene) stops with status 2 and one line; it wrote nothing and said so with status 0,
    or raised."""
    r = cli("synth", "--out", tmp_path / "s.mp4", *args, check=False)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-800:]
    assert "synth: error" in r.stderr


@pytest.mark.parametrize("args,needle", [
    (["synth", "--out", "s.mkv"], "not '.mkv'"),
    (["kick-rate", "--footage", ".", "--window", "0"], "--window: must be a positive"),
    (["results", "--footage", ".", "--roc-seconds", "nan"], "--roc-seconds: must be"),
    (["replay", "bags/pool", "--start", "-1"], "--start: must be a number of at least 0"),
    (["track", "bags/pool", "--fps", "inf"], "--fps: must be a positive"),
])
def test_options_out_of_range_are_refused_by_name(args, needle):
    """A rate, duration or window of 0, NaN or inf, a negative offset, and a video suffix
    synth cannot write are refused naming the option (several were accepted: a window of
    0, a 'video' s.mkv written as a bag folder)."""
    r = cli(*args, check=False)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-800:]
    assert needle in r.stderr, r.stderr[-800:]
