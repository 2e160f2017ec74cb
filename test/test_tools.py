"""The user's tools in-process (no subprocess): ``track`` and ``evaluate`` agree on the
time to acquire, ``evaluate`` finds the truth beside footage, empty files are named."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from diver_follow.tools import cli
from diver_follow.tools.synth_out import write_synth


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    d = tmp_path_factory.mktemp("clips")
    write_synth("pool_away", 0, 10.0, 4.0, d / "bag")
    write_synth("pool_away", 0, 10.0, 4.0, d / "imgs", images=True)
    write_synth("pool_away", 0, 10.0, 4.0, d / "clip.mp4")
    return d


def run_cli(capsys, *args):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_track_and_evaluate_agree_on_the_time_to_acquire(clips, tmp_path, capsys):
    csv = tmp_path / "t.csv"
    code, out, _ = run_cli(capsys, "track", clips / "bag", "--out", csv, "--no-progress")
    assert code == 0
    m = re.search(r"first acquisition: ([0-9.]+) s after the first full window", out)
    assert m, out
    code, out, _ = run_cli(capsys, "evaluate", csv, "--gt", clips / "imgs" /
                           "ground_truth.csv", "--json")
    res = json.loads(out)
    assert res["diver_frames"] == res["frames"] == 40   # a diver from the first frame
    assert f"{res['acquire_after_window_s']:.2f}" == m.group(1)


def test_evaluate_an_image_folder_finds_its_ground_truth(clips, capsys):
    code, out, err = run_cli(capsys, "evaluate", clips / "imgs", "--fps", "10", "--json")
    assert code == 0, err
    assert json.loads(out)["diver_frames"] == 40


def test_evaluate_a_video_finds_the_truth_beside_it(clips, capsys):
    code, out, err = run_cli(capsys, "evaluate", clips / "clip.mp4", "--json")
    assert code == 0, err
    assert json.loads(out)["diver_frames"] == 40


def test_evaluate_says_where_it_looked_for_missing_truth(tmp_path, clips, capsys):
    import shutil

    folder = tmp_path / "imgs"
    shutil.copytree(clips / "imgs", folder)
    (folder / "ground_truth.csv").unlink()
    code, _, err = run_cli(capsys, "evaluate", folder, "--fps", "10")
    assert code == 2 and "--gt is needed" in err and "ground_truth.csv" in err
    assert "not a rosbag2" not in err


def test_a_zero_byte_video_is_an_empty_file_before_ffmpeg_speaks(tmp_path, capfd):
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    for cmd in (["track", empty], ["evaluate", empty, "--gt", empty]):
        code = cli.main([str(a) for a in cmd])
        out, err = capfd.readouterr()
        assert code == 2 and "empty file" in err, err
        assert "moov" not in err and "Traceback" not in err


# ------------------------------------------------------------ where tools read and write
def test_bench_peer_venv_lives_in_the_user_cache(monkeypatch, tmp_path):
    import sys
    from pathlib import Path

    from diver_follow.tools import bench

    monkeypatch.delenv(bench.BENCH_VENV_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    venv = bench.bench_venv()
    assert venv == tmp_path / "cache" / "diver_follow" / "venv-bench"
    root = Path(bench.__file__).resolve().parents[3]
    assert not venv.is_relative_to(root) and not venv.is_relative_to(sys.prefix)
    monkeypatch.setenv(bench.BENCH_VENV_ENV, str(tmp_path / "mine"))
    assert bench.bench_venv() == tmp_path / "mine"


def _no_venv_making(calls):
    """A stand-in for ``subprocess.run`` in bench: records every command; answers the
    ``--scene`` child with a row for "ours" and no frames for the peers."""
    import json
    import subprocess

    def run(cmd, *a, **k):
        calls.append([str(c) for c in cmd])
        if "--scene" in cmd:
            ours = {"fps": 50.0, "wall_fps": 40.0, "hit_rate": 0.5, "hit_rate_all": 0.4,
                    "acquire_s": 1.0, "frames": 10}
            (Path(cmd[-1]) / "scene.json").write_text(json.dumps({"ours": ours,
                                                                  "init_frame": None}))
        return subprocess.CompletedProcess(cmd, 1, "", "not this venv")
    return run


def test_bench_peers_never_create_a_venv_at_run_time(monkeypatch, tmp_path, capsys):
    """Without the set-up step the peers are skipped, with the command that sets them up;
    nothing is created and pip is never run."""
    from diver_follow.tools import bench
    from diver_follow.tools.bench import peers

    venv = tmp_path / "venv-bench"
    monkeypatch.setenv(bench.BENCH_VENV_ENV, str(venv))
    calls: list = []
    monkeypatch.setattr(peers.subprocess, "run", _no_venv_making(calls))
    out = bench.run_peers(quick=True)
    assert not venv.exists()
    assert not [c for c in calls if "venv" in c or "pip" in c], calls
    assert "--peers-setup" in out["note"] and "--peers-setup" in capsys.readouterr().out
    assert set(out["scenes"]) == set(bench.PEER_SCENES)
    assert all(set(r) == {"ours", "init_frame"} for r in out["scenes"].values())


def test_bench_peers_setup_makes_the_venv_with_the_main_versions(monkeypatch, tmp_path):
    import numpy as np

    from diver_follow.tools import bench
    from diver_follow.tools.bench import peers

    venv = tmp_path / "venv-bench"
    monkeypatch.setenv(bench.BENCH_VENV_ENV, str(venv))
    calls: list = []

    def run(cmd, *a, **k):
        calls.append([str(c) for c in cmd])
        return peers.subprocess.CompletedProcess(cmd, 0, "", "")
    monkeypatch.setattr(peers.subprocess, "run", run)
    py, note = bench.setup_peer_venv()
    assert py == venv / "bin" / "python" and str(venv) in note
    assert calls[0][-3:] == ["-m", "venv", str(venv)]
    assert calls[1][:4] == [str(py), "-m", "pip", "install"]
    assert f"numpy=={np.__version__}" in calls[1]
    assert any(c.startswith("opencv-contrib-python-headless==") for c in calls[1])


def test_tools_write_under_out_of_the_current_directory(monkeypatch, tmp_path):
    from diver_follow.tools.outputs import out_dir

    monkeypatch.chdir(tmp_path)
    assert out_dir("bench") == tmp_path / "out" / "bench" and (tmp_path / "out").is_dir()
    assert out_dir("bench", tmp_path / "given") == tmp_path / "given"
    a = cli.build_parser().parse_args(["bench", "--out", "x"])
    assert a.out == "x"


def test_soak_takes_a_bag_and_defaults_to_the_installed_one(tmp_path):
    from diver_follow.bags import BagError
    from diver_follow.tools.outputs import shipped_bag
    from diver_follow.pipeline import share_file
    from diver_follow.tools.soak import run_soak

    assert shipped_bag("pool") == share_file("bags", "pool") and shipped_bag().is_dir()
    a = cli.build_parser().parse_args(["soak", "--bag", str(tmp_path / "b"),
                                       "--bag-seconds", "1"])
    assert a.bag == str(tmp_path / "b")
    with pytest.raises(BagError, match="no such bag"):
        run_soak(bag_seconds=1.0, bag=tmp_path / "nope", print_report=False)


# ------------------------------------------------------------ plot and video annotations
def test_the_plot_shades_the_kick_band():
    import matplotlib.pyplot as plt
    import numpy as np

    from diver_follow.tools.offline import TrackRun, track_figure

    run = TrackRun(rows=[{"stamp": "0.0", "x": "", "y": "", "state": "searching"}],
                   frames=1, kick_band=(1.0, 2.0))
    run.best_frame = {"frame": 0, "score": 1.0, "freqs": np.linspace(0.5, 4, 8),
                      "win": np.ones(8), "lose": np.ones(8), "win_dir": 1, "lose_dir": 2}
    fig = track_figure(run)
    try:
        spans = [p for p in fig.axes[1].patches if "kick band" in str(p.get_label())]
        assert len(spans) == 1 and spans[0].get_label() == "kick band 1-2 Hz"
        x0, x1 = spans[0].get_x(), spans[0].get_x() + spans[0].get_width()
        assert (x0, x1) == (1.0, 2.0)
    finally:
        plt.close(fig)


def test_the_annotated_video_draws_the_true_box(tmp_path):
    import cv2
    import numpy as np

    from diver_follow.tools.offline import run_frames

    frames = [(i, i / 10, np.full((96, 128, 3), 90, np.uint8)) for i in range(5)]
    box = (30, 20, 50, 40)
    path = tmp_path / "v.mp4"
    run_frames(iter(frames), video=path, truth={("frame", i): [box] for i in range(5)})
    cap = cv2.VideoCapture(str(path))
    ok, img = cap.read()
    cap.release()
    assert ok
    b, g, r = (img[..., k].astype(int) for k in range(3))
    magenta = (b > 150) & (r > 150) & (g < 110)
    x, y, w, h = box
    assert magenta[y - 1:y + 2, x + 5:x + w - 5].mean() > 0.3, "top edge of the box"
    assert magenta[y + 5:y + h - 5, x - 1:x + 2].mean() > 0.3, "left edge of the box"
    assert not magenta[y + 8:y + h - 8, x + 8:x + w - 8].any(), "inside stays clear"


def test_truth_boxes_of_every_source_kind(clips):
    from diver_follow.tools.sources import boxes_for, open_source, truth_boxes

    for name, fps in (("bag", None), ("imgs", 10.0), ("clip.mp4", None)):
        src = open_source(clips / name, fps=fps)
        truth = truth_boxes(src)
        assert truth, name
        i, stamp, _ = next(iter(src.frames()))
        boxes = boxes_for(truth, i, stamp)
        assert boxes and len(boxes[0]) == 4, name


def test_bench_targets_judge_each_latency_shape_by_its_own_goal():
    from diver_follow.tools import bench

    def run(shape, med, p99):
        return {"shape": shape,
                "rates": {"30": {"topics": {"/cmd_thrust": {"median_ms": med, "p99_ms": p99}}}}}

    res = {"latency": run("three", 11.0, 19.0), "latency_one_process": run("one", 11.0, 19.0)}
    rows = {t["target"]: t["met"] for t in bench.check_targets(res)}
    assert rows["image to thrust median ms @30 fps, 3 processes"] is True
    assert rows["image to thrust p99 ms @30 fps, 3 processes"] is True
    assert rows["image to thrust median ms @30 fps, 1 process"] is False
    assert rows["image to thrust p99 ms @30 fps, 1 process"] is False


def test_the_annotated_video_takes_every_frame_a_bag_decodes_to(tmp_path):
    """mono16 and float (32FC1) frames, as ``image.decode_frame`` gives them, are drawn and
    written like BGR ones."""
    import cv2
    import numpy as np

    from diver_follow.tools.offline import run_frames

    ramp = np.tile(np.linspace(0.0, 1.0, 128, dtype=np.float32), (96, 1))
    for frame in ((ramp * 65535).astype(np.uint16), ramp * 4000.0, ramp):
        path = tmp_path / f"{frame.dtype}-{float(frame.max()):g}.mp4"
        run_frames(iter([(i, i / 10, frame) for i in range(3)]), video=path)
        cap = cv2.VideoCapture(str(path))
        ok, img = cap.read()
        cap.release()
        assert ok and img.shape == (96, 128, 3)
        assert img[48, 5].mean() < 40 and img[48, 120].mean() > 200
