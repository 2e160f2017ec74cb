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
