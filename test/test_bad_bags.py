"""Bad bags through the user's commands (issue 9): a truncated, a corrupt (garbage bytes),
an empty bag and a bag without a camera topic give one clear line on stderr and exit code
2, never a traceback, from every command that reads bags (``track``, ``evaluate``,
``replay``, ``reference``); ``record`` stops cleanly on Ctrl-C with a readable bag."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from diver_follow.bags import BAG_START_NS, CAMERA_TOPIC, TYPESTORE, BagRecorder, open_bag

ROOT = Path(__file__).resolve().parents[1]
POOL = ROOT / "bags" / "pool"


@pytest.fixture(scope="module")
def bad_bags(tmp_path_factory):
    base = tmp_path_factory.mktemp("bad")
    out = {}

    def copy(name):
        d = base / name
        shutil.copytree(POOL, d)
        (f,) = d.glob("*.mcap")
        return d, f

    d, f = copy("truncated")
    size = f.stat().st_size
    with f.open("r+b") as fh:
        fh.truncate(size // 2)
    out["truncated"] = d
    d, f = copy("garbage")
    junk = np.random.default_rng(2).integers(0, 256, 8192, dtype=np.uint8).tobytes()
    with f.open("r+b") as fh:
        fh.seek(int(f.stat().st_size * 0.3))
        fh.write(junk)
    out["garbage"] = d
    d, f = copy("garbage_header")
    with f.open("r+b") as fh:
        fh.seek(0)
        fh.write(junk[:64])
    out["garbage_header"] = d
    rec = BagRecorder(base / "empty", {CAMERA_TOPIC: "sensor_msgs/msg/CompressedImage"})
    rec.close()
    out["empty"] = base / "empty"
    String = TYPESTORE.types["std_msgs/msg/String"]
    with BagRecorder(base / "no_camera", {"/chatter": "std_msgs/String"}) as rec:
        for i in range(5):
            rec.write("/chatter", BAG_START_NS + i * 10**8, String(data=f"hello {i}"))
    out["no_camera"] = base / "no_camera"
    return out


def _cmd(command, bag, tmp):
    if command == "track":
        return ["track", str(bag), "--out", str(tmp / "t.csv"), "--no-progress"]
    if command == "evaluate":
        return ["evaluate", str(bag)]
    if command == "replay":
        return ["replay", str(bag), "--rate", "50", "--no-clock"]
    return ["reference", str(bag), "--roi", "10,10,40,40", "--out", str(tmp / "r.yaml")]


COMMANDS = ("track", "evaluate", "replay", "reference")
KINDS = ("truncated", "garbage", "garbage_header", "empty", "no_camera")
# `replay` publishes whatever topics a bag has: a bag without a camera is not an error
EXPECT_OK = {("replay", "no_camera")}


def _env():
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [x for x in
                                         env.get("PYTHONPATH", "").split(os.pathsep) if x])
    return env


def test_every_bag_command_gives_one_clear_line(bad_bags, tmp_path):
    jobs = [(c, k) for c in COMMANDS for k in KINDS]
    results = {}
    running: list = []

    def launch(job):
        c, k = job
        work = tmp_path / f"{c}_{k}"
        work.mkdir()
        args = [sys.executable, "-m", "diver_follow.tools.cli"] + _cmd(c, bad_bags[k], work)
        p = subprocess.Popen(args, cwd=work, env=_env(), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
        running.append((job, p))

    pending = list(jobs)
    try:
        while pending or running:
            while pending and len(running) < 3:
                launch(pending.pop(0))
            job, p = running.pop(0)
            out, err = p.communicate(timeout=120)
            results[job] = (p.returncode, out, err)
    finally:
        for _, p in running:
            os.killpg(p.pid, signal.SIGKILL)
    for (c, k), (code, out, err) in sorted(results.items()):
        lines = [ln for ln in err.splitlines() if ln.strip()]
        if (c, k) in EXPECT_OK:
            assert code == 0, (c, k, err[-1500:])
            assert "/chatter: 5 messages" in out
            continue
        assert "Traceback" not in err, (c, k, err[-3000:])
        assert code == 2, (c, k, code, err[-1500:])
        assert len(lines) == 1, (c, k, lines)
        line = lines[0]
        assert line.startswith(f"diver-follow {c}: error: "), (c, k, line)
        assert bad_bags[k].name in line, (c, k, line)
        want = {"truncated": "truncated or corrupt", "garbage": "truncated or corrupt",
                "garbage_header": "truncated or corrupt", "empty": "empty",
                "no_camera": "no camera topic"}[k]
        assert want in line, (c, k, line)


def test_record_stops_cleanly_on_ctrl_c(tmp_path):
    pytest.importorskip("rclpy")
    import rclpy
    from rclpy.context import Context
    from std_msgs.msg import String

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("record_test_talker", context=ctx)
    pub = node.create_publisher(String, "/chatter", 10)
    stop = threading.Event()
    sent = [0]

    def talk():
        while not stop.is_set():
            pub.publish(String(data=f"msg {sent[0]}"))
            sent[0] += 1
            time.sleep(0.02)
    th = threading.Thread(target=talk, daemon=True)
    th.start()
    out_bag = tmp_path / "rec"
    p = subprocess.Popen([sys.executable, "-m", "diver_follow.tools.cli", "record", str(out_bag),
                          "--topics", "/chatter"], env=_env(), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        end = time.monotonic() + 60
        first = ""
        while time.monotonic() < end and "recording" not in first:
            first = p.stdout.readline()
            if not first and p.poll() is not None:
                break
        assert "recording" in first, (first, p.poll(), p.stderr.read() if p.poll() else "")
        # discovery on a loaded machine can take a while: wait until the recorder is matched
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert pub.get_subscription_count() >= 1, "the recorder never subscribed"
        time.sleep(2.0)
        p.send_signal(signal.SIGINT)
        rest, err = p.communicate(timeout=30)
    finally:
        stop.set()
        th.join(2)
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert p.returncode == 0, (p.returncode, err[-2000:])
    assert "Traceback" not in err, err[-3000:]
    counts = [ln for ln in rest.splitlines() if ln.strip().startswith("/chatter:")]
    assert counts, rest
    n = int(counts[0].split(":")[1].split()[0])
    assert n > 10
    assert "bag closed" in rest
    with open_bag(out_bag) as bag:
        assert bag.counts["/chatter"] == n
        got = sum(1 for _ in bag.messages(["/chatter"]))
    assert got == n
