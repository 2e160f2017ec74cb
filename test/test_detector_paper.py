"""The paper's modes (``layout: paper``, ``scoring: ratio`` / ``bhattacharyya``) as tested
baselines, on generated footage: every negative scene and one scene per positive type.

What they must do: the result contract (17 operators in the Fig. 4 layout, status ok,
at most max_candidates candidates, best first, each passing its mode's threshold and the
amplitude floor, with a kick frequency inside the band); and on the clear open-water
diver (ocean_diagonal) the best candidate inside the true box in a good share of frames.
They are baselines: they pass generic low-frequency motion too, so a negative still gets
candidates (docs/detector.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from diver_follow.detector import (STATUS_OK, DetectorConfig, DirectionalDetector,
                                   default_reference_path, load_reference)
from diver_follow.footage import SCENES, render_scene
from diver_follow.image import luminance

MODES = ("ratio", "bhattacharyya")
POSITIVES = ("pool_across", "ocean_diagonal", "two_divers", "reef_close_follow",
             "freedive_line_bifins", "backlit_finned")
NEGATIVES = tuple(n for n, s in SCENES.items() if s.negative)
_FRAMES: dict = {}


def _frames(name: str, seconds: float):
    """[(stamp, luminance, true boxes)] of scene ``name``, seed 2, 10 fps (rendered once)."""
    key = (name, seconds)
    if key not in _FRAMES:
        _FRAMES[key] = [(f.stamp, luminance(f.image), [d.box for d in f.truth.divers])
                        for f in render_scene(name, seed=2, fps=10.0, duration=seconds)]
    return _FRAMES[key]


def _run(name: str, mode: str, seconds: float):
    cfg = DetectorConfig(layout="paper", scoring=mode)
    det = DirectionalDetector(cfg, reference=load_reference(default_reference_path()))
    out = []
    for stamp, lum, boxes in _frames(name, seconds):
        r = det.process(lum, stamp)
        if r is not None:
            out.append((r, boxes))
    return cfg, out


def _inside(r, k, boxes) -> bool:
    x, y = r.centre[k]
    return any(bx <= x <= bx + bw and by <= y <= by + bh for bx, by, bw, bh in boxes)


def test_the_scene_lists_cover_every_negative_and_positive_type():
    assert len(NEGATIVES) >= 6 and not set(POSITIVES) & set(NEGATIVES)
    assert all(n in SCENES for n in POSITIVES)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", NEGATIVES + POSITIVES)
def test_paper_mode_result_contract(name, mode):
    cfg, res = _run(name, mode, 3.5)
    assert len(res) >= 10
    thr = cfg.ratio_threshold if mode == "ratio" else cfg.similarity_threshold
    bin_hz = 1.0 / cfg.window_s
    for r, _ in res:
        assert r.status == STATUS_OK
        assert r.amplitude.shape[0] == 17 and r.direction.tolist() == list(range(17))
        assert np.allclose(r.start[16], r.end[16])                       # toward/away
        c = r.candidates
        assert len(c) <= cfg.max_candidates and len(set(c.tolist())) == len(c)
        assert np.all(np.diff(r.score[c]) <= 0)                          # best first
        assert np.all(r.score[c] >= thr)
        assert np.array_equal(r.score, r.ratio if mode == "ratio" else r.similarity)
        peak = r.amplitude[c].max(axis=1)
        assert np.all(peak >= cfg.min_amplitude)
        assert np.all((r.kick_hz[c] >= cfg.band_lo_hz - bin_hz)
                      & (r.kick_hz[c] <= cfg.band_hi_hz + bin_hz))


@pytest.mark.parametrize("mode", MODES)
def test_paper_mode_finds_the_clear_open_water_diver(mode):
    """ocean_diagonal, seed 2, 8 s: 32-33 of 61 frames have the best candidate inside the
    true box, 40 of 61 some candidate."""
    _, res = _run("ocean_diagonal", mode, 8.0)
    top = sum(_inside(r, int(r.candidates[0]), b) for r, b in res if len(r.candidates))
    any_in = sum(any(_inside(r, int(k), b) for k in r.candidates) for r, b in res)
    assert len(res) > 50
    assert top >= 0.4 * len(res)
    assert any_in >= 0.55 * len(res)
