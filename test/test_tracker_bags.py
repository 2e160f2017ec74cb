"""The tracker's output on the four shipped bags, step for step, against a recording.

``test/fixtures/tracker_bags.json`` holds, for every bag in ``bags/``, each frame's
``Pipeline.step`` estimate (default parameters, the default detector mode): stamp (s),
reported state, x, y (px), the 2x2 covariance (px^2), confidence and direction; and, from
the same detector candidates, the tracker alone under the perturbations of ``run_variant``
(lost and re-acquired, a hand-over, the 'velocity' model, frames sent twice and timer
look-aheads),
which reach the lifecycle the clean bags do not. The tracker must reproduce it: the same
states and directions, floats within ``RTOL`` / ``ATOL``. Re-record only for an intended
change of the tracker's (or the detector's) output:
``python test/test_tracker_bags.py --record``.
"""

from __future__ import annotations

import functools
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from diver_follow.bags import iter_images  # noqa: E402
from diver_follow.pipeline import Pipeline, candidates_from_spectra  # noqa: E402
from diver_follow.image import luminance  # noqa: E402
from diver_follow.tracking import DiverTracker, TrackerConfig, reported_state  # noqa: E402

FIXTURE = ROOT / "test" / "fixtures" / "tracker_bags.json"
BAGS = ("negative", "ocean", "pool", "two_divers")
# The detector's float32 candidates differ by up to ~4e-7 (relative) with the process's
# library state (measured: rclpy imported before the run), which the tracker carries into
# its estimates as up to ~2e-5 px or px^2; the tolerances sit just above that.
RTOL, ATOL = 1e-5, 1e-4


def _round(v: float) -> float | None:
    v = float(v)
    return None if not math.isfinite(v) else float(f"{v:.9g}")


def _row(est, timeout: float) -> list:
    c = est.cov
    return [round(float(est.stamp), 9), reported_state(est, timeout), _round(est.x),
            _round(est.y), _round(c[0, 0]), _round(c[0, 1]), _round(c[1, 1]),
            _round(est.confidence), int(est.direction)]


def run_pipeline(name: str) -> tuple[list, list]:
    """``Pipeline.step`` over bag ``name``: (the estimate rows, and per frame (stamp, image
    size, the candidates or None while the detector bootstraps) for the variants)."""
    pipe = Pipeline()
    timeout = pipe.tracker_config.predict_timeout
    rows, frames = [], []
    for stamp, img, _enc in iter_images(ROOT / "bags" / name):
        lum = luminance(img)
        out = pipe.step(lum, stamp)
        rows.append(_row(out.estimate, timeout))
        cands = None if out.spectra is None else candidates_from_spectra(out.spectra)
        frames.append((stamp, (lum.shape[1], lum.shape[0]), cands))
    return rows, frames


def _far_from(row: list, cands: list, radius: float = 80.0) -> list:
    if row[2] is None:
        return cands
    return [c for c in cands if math.hypot(c.x - row[2], c.y - row[3]) > radius]


def run_variant(variant: str, frames: list, default_rows: list) -> list:
    """The tracker alone on the recorded candidates of one bag, perturbed by ``variant``:

    * ``blackout``: no candidates for 3 s from 6 s in (lost, then re-acquired);
    * ``handover``: candidates within 80 px of the default track dropped from 4 s to 12 s
      (the track's diver vanishes while another stays in view: a hand-over);
    * ``velocity``: the 4-D 'velocity' state model;
    * ``repeat``: every 10th frame given twice (the copy, at the filter's own stamp, is
      no measurement: counted and unused) and a ``predict_to`` 50 ms after each frame
      (the node's timer), both rows recorded.
    """
    overrides = {"state_model": "velocity"} if variant == "velocity" else {}
    trk = DiverTracker(TrackerConfig.from_values(overrides))
    timeout = trk.cfg.predict_timeout
    t0 = frames[0][0]
    rows = []
    for i, (stamp, size, cands) in enumerate(frames):
        if cands is None:
            rows.append(_row(trk.predict_to(stamp), timeout))
            continue
        if variant == "blackout" and 6.0 <= stamp - t0 < 9.0:
            cands = []
        if variant == "handover" and 4.0 <= stamp - t0 < 12.0:
            cands = _far_from(default_rows[i], cands)
        rows.append(_row(trk.step(stamp, cands, size), timeout))
        if variant == "repeat":
            if i % 10 == 0:
                rows.append(_row(trk.step(stamp, cands, size), timeout))
            rows.append(_row(trk.predict_to(stamp + 0.05), timeout))
    return rows


VARIANTS = {"blackout": ("ocean", "pool", "two_divers"), "handover": ("two_divers",),
            "velocity": ("ocean", "pool", "two_divers"), "repeat": ("pool", "two_divers")}
CASES = [("default", b) for b in BAGS] + [(v, b) for v, bags in VARIANTS.items() for b in bags]


@functools.lru_cache(maxsize=None)
def _pipeline(name: str) -> tuple[list, list]:
    return run_pipeline(name)


def run_case(variant: str, bag: str) -> list:
    rows, frames = _pipeline(bag)
    return rows if variant == "default" else run_variant(variant, frames, rows)


def record() -> None:
    doc: dict = {}
    for variant, bag in CASES:
        doc.setdefault(variant, {})[bag] = run_case(variant, bag)
    FIXTURE.write_text(json.dumps(doc, separators=(",", ":")) + "\n")


@pytest.fixture(scope="module")
def recorded() -> dict:
    return json.loads(FIXTURE.read_text())


def _floats(rows: list) -> np.ndarray:
    return np.array([[np.nan if v is None else v for v in r[2:8]] for r in rows], float)


@pytest.mark.parametrize(("variant", "bag"), CASES)
def test_tracker_reproduces_the_recorded_bag_output(recorded, variant, bag):
    want = recorded[variant][bag]
    got = run_case(variant, bag)
    assert len(got) == len(want), f"{len(got)} rows, recorded {len(want)}"
    for g, w in zip(got, want):
        assert g[0] == w[0], f"stamp {g[0]} != recorded {w[0]}"
        assert (g[1], g[8]) == (w[1], w[8]), f"state/direction at {w[0]}: {g} != {w}"
    np.testing.assert_allclose(_floats(got), _floats(want), rtol=RTOL, atol=ATOL,
                               equal_nan=True)


if __name__ == "__main__":
    if "--record" in sys.argv:
        record()
        print(f"recorded {FIXTURE}")


@pytest.mark.parametrize("bag", VARIANTS["repeat"])
def test_a_frame_given_twice_changes_nothing(bag):
    """In the ``repeat`` variant every 10th frame is given twice and a timer look-ahead
    follows every frame; neither is a measurement, so the tracker's answer at every frame
    is the clean run's, and the copy's answer is the frame's own."""
    clean = {r[0]: r for r in run_case("default", bag)}
    by_stamp: dict = {}
    for r in run_case("repeat", bag):
        by_stamp.setdefault(r[0], []).append(r)
    compared = 0
    for stamp, want in clean.items():
        rows = by_stamp[stamp]
        for got in rows:
            assert (got[1], got[8]) == (want[1], want[8]), f"at {stamp}: {got} != {want}"
            np.testing.assert_allclose(_floats([got]), _floats([want]), rtol=RTOL,
                                       atol=ATOL, equal_nan=True)
        compared += len(rows)
    assert compared > len(clean) + 10       # the copies were there and compared
