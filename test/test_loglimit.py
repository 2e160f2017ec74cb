"""diver_follow.loglimit: one line per key per period, with a count of what was held."""

import warnings

import numpy as np

from diver_follow.loglimit import LogLimiter


def test_one_line_per_key_per_period_with_the_suppressed_count():
    t = [0.0]
    lines = []
    log = LogLimiter(lambda level, text: lines.append((level, text)), period=2.0,
                     clock=lambda: t[0])
    for k in range(100):  # a state flipping at 50 Hz for 2 s
        t[0] = 0.02 * k
        log.log("info", "mode", f"servo mode: {'active' if k % 2 else 'lost'}")
    assert lines == [("info", "servo mode: lost")]
    log.flush()
    assert len(lines) == 1            # the period has not passed yet
    t[0] = 2.5
    log.flush()                       # the newest state reaches the log
    assert lines[-1] == ("info", "servo mode: active (98 similar lines suppressed)")
    assert log.suppressed == {"mode": 99}
    log.log("warning", "other", "x")  # keys are independent
    assert lines[-1] == ("warning", "x")
    t[0] = 10.0
    assert log.log("info", "mode", "servo mode: stale")
    assert lines[-1] == ("info", "servo mode: stale")


def test_numpy_warnings_go_to_the_log_not_stderr():
    lines = []
    log = LogLimiter(lambda level, text: lines.append((level, text)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # anything escaping would raise here
        for _ in range(50):
            with log.warnings_to_log("tracker"):
                with np.errstate(over="warn"):
                    np.float32(3e38) * np.float32(10.0)
    assert len(lines) == 1 and lines[0][0] == "warning" and "overflow" in lines[0][1]
