"""The README's main job: the demo runs the three node processes over DDS on the shipped
bag, they really exchange messages, and it exits 0 with its report and files."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_demo_end_to_end(tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "diver_follow.cli", "demo", "--out", str(out)],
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
    for name in ("demo.mp4", "demo.png", "track.csv", "detector.log"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert (out / "outputs" / "metadata.yaml").is_file()
