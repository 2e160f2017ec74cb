"""The README's main job: the demo runs the three node processes over DDS on the shipped
bag, they really exchange messages, and it exits 0 with its report and files; the sim
demo writes its own video, plot and small recording into its own folder."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.system


def test_demo_end_to_end(tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "diver_follow.tools.cli", "demo", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    text = r.stdout
    assert "demo: OK" in text
    counts = {}
    for line in text.splitlines():
        line = line.strip()
        for topic in ("/diver/spectra", "/diver/track", "/diver/position", "/cmd_thrust"):
            if line.startswith(topic + ":"):
                counts[topic] = int(line.split(":")[1])
    assert counts["/diver/spectra"] > 50 and counts["/diver/track"] > 50
    assert counts["/cmd_thrust"] > 50
    assert "hit rate after acquisition" in text and "image to thrust" in text
    assert "detector=0, tracker=0, servo=0" in text
    assert "commands zeroed while tracking: 0" in text
    for name in ("demo.mp4", "demo.png", "track.csv", "detector.log"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert (out / "outputs" / "metadata.yaml").is_file()


def test_sim_demo_writes_its_own_video_plot_and_a_small_recording(tmp_path):
    from diver_follow.tools import demo, simdemo

    assert Path(simdemo.DEFAULT_OUT) != Path(demo.DEFAULT_OUT)
    out = tmp_path / "sim"
    r = subprocess.run([sys.executable, "-m", "diver_follow.tools.cli", "demo", "--sim",
                        "--duration", "6", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    text = r.stdout
    assert "demo --sim: OK" in text
    assert "commands zeroed while tracking: 0" in text
    for name in ("sim.mp4", "sim.png", "sim_track.csv"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
        assert str(out / name) in text, f"{name}: its path is printed"
    assert not (out / "demo.mp4").exists() and not (out / "outputs").exists()
    m = re.search(r"recording: (\S+) \(([0-9.]+) MiB\)", text)
    assert m and Path(m.group(1)) == out / "sim_outputs"
    size = sum(f.stat().st_size for f in (out / "sim_outputs").rglob("*") if f.is_file())
    assert size < 2 * 2**20, f"the recording is {size} bytes: no images, no spectra clouds"
    import cv2

    cap = cv2.VideoCapture(str(out / "sim.mp4"))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    assert n > 20
