"""The user's tools in-process (no subprocess): ``track`` and ``evaluate`` agree on the
time to acquire, ``evaluate`` finds the truth beside footage, empty files are named."""

from __future__ import annotations

import json
import re

import pytest

from diver_follow import cli
from diver_follow.synth_out import write_synth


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

    from diver_follow import bench

    monkeypatch.delenv(bench.BENCH_VENV_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    venv = bench.bench_venv()
    assert venv == tmp_path / "cache" / "diver_follow" / "venv-bench"
    root = Path(bench.__file__).resolve().parent.parent
    assert not venv.is_relative_to(root) and not venv.is_relative_to(sys.prefix)
    monkeypatch.setenv(bench.BENCH_VENV_ENV, str(tmp_path / "mine"))
    assert bench.bench_venv() == tmp_path / "mine"


def test_tools_write_under_out_of_the_current_directory(monkeypatch, tmp_path):
    from diver_follow.outputs import out_dir

    monkeypatch.chdir(tmp_path)
    assert out_dir("bench") == tmp_path / "out" / "bench" and (tmp_path / "out").is_dir()
    assert out_dir("bench", tmp_path / "given") == tmp_path / "given"
    a = cli.build_parser().parse_args(["bench", "--out", "x"])
    assert a.out == "x"


def test_soak_takes_a_bag_and_defaults_to_the_installed_one(tmp_path):
    from diver_follow.bags import BagError
    from diver_follow.outputs import shipped_bag
    from diver_follow.pipeline import share_file
    from diver_follow.soak import run_soak

    assert shipped_bag("pool") == share_file("bags", "pool") and shipped_bag().is_dir()
    a = cli.build_parser().parse_args(["soak", "--bag", str(tmp_path / "b"),
                                       "--bag-seconds", "1"])
    assert a.bag == str(tmp_path / "b")
    with pytest.raises(BagError, match="no such bag"):
        run_soak(bag_seconds=1.0, bag=tmp_path / "nope", print_report=False)
