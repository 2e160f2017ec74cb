"""``diver_follow.tools.bench`` on tiny settings: structure, positive finite numbers (no timing
thresholds: the machine running the tests may be slow or busy)."""

from __future__ import annotations

import math

import pytest

from diver_follow.tools import bench
from diver_follow.tools.bench import core, latency


def _positive(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v) and v > 0


@pytest.fixture(scope="module")
def quick():
    return bench.run_bench(quick=True, peers=False, latency=False)


def test_structure(quick):
    assert set(quick) >= {"machine", "core", "targets", "wall_s"}
    assert "peers" not in quick and "latency" not in quick
    m = quick["machine"]
    assert m["cores"] >= 1 and m["cpu"] and m["platform"]
    core = quick["core"]
    got = {(p["size"], p["encoding"]) for p in core["per_size"]}
    assert got == {(f"{w}x{h}", e) for w, h in bench.QUICK_SIZES for e in bench.ENCODINGS}
    assert core["threads"]["OPENBLAS_NUM_THREADS"] == "1"


def test_numbers_positive_and_finite(quick):
    for p in quick["core"]["per_size"] + quick["core"]["scaling"]:
        for k in ("core_ms", "core_fps", "total_ms", "total_fps", "peak_rss_mb"):
            assert _positive(p[k]), (k, p[k])
        for k, v in p["stages_ms"].items():
            assert math.isfinite(v) and v >= 0, (k, v)
        assert p["operators"] > 0 and p["frames"] > 0
    for p in quick["core"]["per_size"]:
        assert _positive(p["floor"]["floor_ms"]) and _positive(p["floor_ratio"])
    ts = quick["core"]["tracker_servo"]
    assert _positive(ts["tracker"]["mean_ms"]) and _positive(ts["servo"]["mean_ms"])
    prof = quick["core"]["profile"]
    assert prof["own"] and prof["cum"] and all(r["own_ms"] >= 0 for r in prof["own"])
    assert {t["target"] for t in quick["targets"]} >= {
        "detector core 768x576 bgr8, frames/s (one core)", "detector / floor (768x576 bgr8)"}


def test_scaling_grows_with_operators(quick):
    rows = {p["value"]: p for p in quick["core"]["scaling"]}
    assert rows["num_angles=4"]["operators"] < rows["defaults"]["operators"]


def test_pieces_in_process():
    import numpy as np

    frames = core.render_frames((160, 120), 4)
    msgs = core._messages(frames, "bgr8")
    f = bench.measure_floor(msgs, 64, frames=3)
    assert f["work_size"] == [64, 48] and _positive(f["floor_ms"])
    assert latency._stamp_of_cdr(b"\x00\x01\x00\x00" + np.array([3, 5], "<i4").tobytes()) \
        == 3 * 10**9 + 5


def test_latency_stats_split_adds_up():
    # stamp -> publish time; per topic stamp -> (DDS source, DDS reception, callback), ns
    ms = 10**6
    sent = {s: s for s in (1000 * ms, 2000 * ms, 3000 * ms)}
    arr = {"/diver/spectra": {}, "/diver/track": {}, "/cmd_thrust": {}}
    for s in sent:
        arr["/diver/spectra"][s] = (s + 7 * ms, s + 8 * ms, s + 9 * ms)
        arr["/diver/track"][s] = (s + 9 * ms, s + 10 * ms, s + 10 * ms)
        arr["/cmd_thrust"][s] = (s + 11 * ms, s + 12 * ms, s + 14 * ms)
    del arr["/cmd_thrust"][3000 * ms]  # a lost command
    r = latency._latency_stats(sent, arr, 30.0)
    assert r["sent"] == 3 and r["topics"]["/cmd_thrust"]["n"] == 2
    assert r["topics"]["/cmd_thrust"]["median_ms"] == 14.0
    assert r["topics_dds"]["/cmd_thrust"]["median_ms"] == 12.0
    st = {k: v["median_ms"] for k, v in r["stage"].items()}
    assert st == {"detector": 7.0, "tracker": 2.0, "servo": 2.0, "delivery": 1.0,
                  "callback": 2.0}
    assert sum(st.values()) == r["topics"]["/cmd_thrust"]["median_ms"]


def test_latency_camera_stream_is_rendered_at_the_publish_rate_and_never_jumps(monkeypatch):
    import numpy as np

    asked = {}

    class Fr:
        def __init__(self, i):
            self.image = np.full((6, 8, 3), i, np.uint8)

    def fake_render(scene, seed, fps, duration, size):
        n = int(round(duration * fps))
        asked.update(scene=scene, size=tuple(size), n=n, fps=fps)
        return (Fr(i) for i in range(n))

    class Img:
        class header:  # noqa: N801 (the shape of std_msgs/Header)
            frame_id = ""

    monkeypatch.setattr(latency, "render_scene", fake_render)
    msgs = latency._camera_messages(Img, 5.0)
    assert asked == {"scene": "pool_across", "size": (768, 576), "n": int(latency.LOOP_S * 5),
                     "fps": 5.0}
    index = [m.data[0] for m in msgs]
    n = asked["n"]
    assert index[:n] == list(range(n)) and len(msgs) == 2 * n - 2
    loop = index + index[:1]                     # played in a loop: no step over one frame
    assert max(abs(a - b) for a, b in zip(loop, loop[1:])) == 1
    assert {(m.height, m.width, m.step, m.encoding) for m in msgs} == {(6, 8, 24, "bgr8")}
