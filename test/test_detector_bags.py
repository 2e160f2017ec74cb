"""The detector's output on the four shipped bags, frame for frame, against a recording.

``test/fixtures/detector_bags.json`` holds, for every bag in ``bags/`` and every mode in
``MODES``, each frame's status and candidates (operator index, direction, centre, score,
kick_hz, band energy). The detector must reproduce it: the same indices, directions and
statuses, floats within ``RTOL`` (relative) / ``ATOL`` (absolute). Re-record only for an
intended change of the detector's output: ``python test/test_detector_bags.py --record``.

The float32 sums behind the numbers go through OpenBLAS and OpenCV kernels that each CPU
picks for itself (AVX-512 or AVX2), so the last digits differ between machines. Measured
against the recording on an AMD EPYC without AVX-512: every field within 1e-4 relative
(the 5-digit rounding), except the score of the paper's ratio mode, a kick-band energy
over the energy above the band, whose small denominators take the difference to 5.5e-4;
that score alone is compared within ``RTOL_RATIO_SCORE``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from diver_follow.bags import iter_images  # noqa: E402
from diver_follow.image import luminance  # noqa: E402

FIXTURE = ROOT / "test" / "fixtures" / "detector_bags.json"
BAGS = ("negative", "ocean", "pool", "two_divers")
MODES = {
    "map": {},
    "paper_ratio": {"layout": "paper", "scoring": "ratio"},
    "paper_bhattacharyya": {"layout": "paper", "scoring": "bhattacharyya"},
}
RTOL, ATOL = 2e-4, 1e-4
RTOL_RATIO_SCORE = 2e-3
FLOATS = ("cx", "cy", "score", "kick_hz", "band_energy")   # a candidate's float columns


def _detector(overrides: dict):
    from diver_follow import detector as det_pkg

    ref = det_pkg.load_reference(ROOT / "config" / "reference_spectrum.yaml")
    cfg = det_pkg.DetectorConfig(**overrides)
    return det_pkg.DirectionalDetector(cfg, reference=ref)


def _round(v: float) -> float:
    return float(f"{float(v):.5g}")


def run_bag(name: str, overrides: dict) -> list:
    """[[stamp, status, [[index, direction, cx, cy, score, kick_hz, band_energy], ...]]]
    per result frame of bag ``name`` (bootstrap frames give no entry)."""
    det = _detector(overrides)
    out = []
    for stamp, img, _enc in iter_images(ROOT / "bags" / name):
        res = det.process(luminance(img), stamp)
        if res is None:
            continue
        cands = [[int(k), int(res.direction[k]), _round(res.centre[k, 0]),
                  _round(res.centre[k, 1]), _round(res.score[k]), _round(res.kick_hz[k]),
                  _round(res.band_energy[k])] for k in res.candidates]
        out.append([round(float(stamp), 9), res.status, cands])
    return out


def record() -> None:
    doc = {mode: {bag: run_bag(bag, ov) for bag in BAGS} for mode, ov in MODES.items()}
    FIXTURE.write_text(json.dumps(doc, separators=(",", ":")) + "\n")


@pytest.fixture(scope="module")
def recorded() -> dict:
    return json.loads(FIXTURE.read_text())


@pytest.mark.parametrize("mode", list(MODES))
@pytest.mark.parametrize("bag", BAGS)
def test_detector_reproduces_the_recorded_bag_output(recorded, bag, mode):
    want = recorded[mode][bag]
    got = run_bag(bag, MODES[mode])
    assert len(got) == len(want), f"{len(got)} result frames, recorded {len(want)}"
    assert sum(len(f[2]) for f in want) > 0 or bag == "negative" or mode != "map"
    for i, ((ts, st, cs), (ts0, st0, cs0)) in enumerate(zip(got, want)):
        where = f"{bag} {mode} frame {i} (stamp {ts0})"
        assert ts == pytest.approx(ts0, abs=1e-9), where
        assert st == st0, where
        assert [c[:2] for c in cs] == [c[:2] for c in cs0], where
        if cs:
            a, b = np.array(cs)[:, 2:], np.array(cs0)[:, 2:]
            for j, name in enumerate(FLOATS):
                rtol = (RTOL_RATIO_SCORE if mode == "paper_ratio" and name == "score"
                        else RTOL)
                np.testing.assert_allclose(a[:, j], b[:, j], rtol=rtol, atol=ATOL,
                                           err_msg=f"{where}, {name}")


if __name__ == "__main__":
    if sys.argv[1:] != ["--record"]:
        sys.exit(__doc__)
    record()
    print(f"wrote {FIXTURE} ({FIXTURE.stat().st_size} bytes)")
