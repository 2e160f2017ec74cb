"""Issue 17.8: a node process stopped by SIGINT or SIGTERM at any moment of its start-up
(while the imports run, during rclpy.init and the node's construction, once it is up)
exits with status 0, without a traceback and without rosout complaining about a
shut-down context. The launchers in scripts/ are the executables ros2 run starts.
Also issue 15.13: a misspelt key in the parameter YAML is named at start-up."""

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

ROOT = Path(__file__).resolve().parent.parent
BAD_LINES = ("Traceback", "Failed to publish log message", "KeyboardInterrupt",
             "context is invalid")


def _start(node, *ros_args):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               PYTHONUNBUFFERED="1", RCUTILS_LOGGING_BUFFERED_STREAM="0")
    cmd = [sys.executable, str(ROOT / "scripts" / node)]
    if ros_args:
        cmd += ["--ros-args", *ros_args]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _wait_for_line(proc, text, timeout=30.0):
    """Read stderr until a line containing ``text``; returns what was read."""
    seen = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        r, _, _ = select.select([proc.stderr], [], [], 0.2)
        if r:
            line = proc.stderr.readline()
            if not line:
                break
            seen.append(line)
            if text in line:
                return "".join(seen)
    raise AssertionError(f"no {text!r} within {timeout} s: {''.join(seen)[-2000:]}")


def _stop_and_check(proc, sig, before=""):
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"no exit 30 s after {sig!r}: {err[-2000:]}")
    err = before + err
    assert proc.returncode == 0, (proc.returncode, err[-2000:])
    for bad in BAD_LINES:
        assert bad not in err + out, err[-2000:]
    return err


# moments: a delay (s) after the launcher's first line while the imports run, or
# "ready" (after the node's start-up line)
MOMENTS = [0.0, 0.3, 1.0, "ready"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
@pytest.mark.parametrize("moment", MOMENTS, ids=lambda m: f"at_{m}")
def test_tracker_stops_cleanly_at_any_moment(sig, moment):
    _check("tracker", sig, moment)


@pytest.mark.parametrize("node", ["detector", "servo", "sim", "follower"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
@pytest.mark.parametrize("moment", [0.0, "ready"], ids=lambda m: f"at_{m}")
def test_every_node_stops_cleanly(node, sig, moment):
    _check(node, sig, moment)


def _wait_until_held(proc, timeout=10.0):
    """Wait until the launcher's first line has run: SIGINT and SIGTERM show as blocked
    in /proc/<pid>/status. (Before it, during the interpreter's own start-up, the kernel's
    default action for the signal applies: that window is the interpreter's, not ours.)"""
    bits = (1 << (signal.SIGINT - 1)) | (1 << (signal.SIGTERM - 1))
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            status = Path(f"/proc/{proc.pid}/status").read_text()
        except OSError:
            break
        blk = next(ln for ln in status.splitlines() if ln.startswith("SigBlk:"))
        if int(blk.split()[1], 16) & bits == bits:
            return
        time.sleep(0.002)
    raise AssertionError("the launcher never held SIGINT/SIGTERM")


def _check(node, sig, moment):
    proc = _start(node)
    before = ""
    if moment == "ready":
        before = _wait_for_line(proc, f"{node} ready" if node != "sim" else "ready")
    else:
        _wait_until_held(proc)
        time.sleep(moment)  # the imports (about 1-3 s here), rclpy.init, construction
    _stop_and_check(proc, sig, before)


@pytest.mark.parametrize("node,typo,name", [
    ("servo", "yaw.kpp", "yaw.kp"), ("tracker", "publish_rat", "publish_rate"),
    ("detector", "queue_depht", "queue_depth"), ("sim", "scen", "scene")])
def test_misspelt_yaml_key_is_named_at_start_up(tmp_path, node, typo, name):
    f = tmp_path / "p.yaml"
    f.write_text(f"{node}:\n  ros__parameters:\n    {typo}: 1.0\n")
    proc = _start(node, "--params-file", str(f))
    seen = _wait_for_line(proc, "ready")
    assert f"unknown parameter '{typo}' (did you mean '{name}'?)" in seen, seen
    _stop_and_check(proc, signal.SIGTERM, seen)
