"""kick-rate: the measured kick frequency of boxed divers, on GENERATED footage whose
kick is known (the generator's truth), and the report over a clip folder."""

from __future__ import annotations

import numpy as np
import pytest

from diver_follow.footage import render_scene
from diver_follow.image import luminance
from diver_follow.tools import kickrate


def _measure(name, seconds=14.0, fps=10.0, seed=3):
    frames, boxes, hz = [], {}, {}
    for f in render_scene(name, seed=seed, fps=fps, duration=seconds):
        frames.append((f.index, f.stamp, luminance(f.image)))
        for d in f.truth.divers:
            boxes.setdefault(d.id, {})[f.index] = d.box
            hz[d.id] = d.kick_hz
    d = min(boxes)
    wins = kickrate.kick_rates(frames, boxes[d], fps, 6.0)
    return hz[d], wins


@pytest.mark.parametrize("name", ["pool_away", "freedive_monofin"])
def test_kick_rate_of_a_boxed_diver_matches_the_truth(name):
    truth, wins = _measure(name)
    assert len(wins) >= 4
    assert np.median([h for _, h, _ in wins]) == pytest.approx(truth, abs=0.1)
    assert min(p for _, _, p in wins) > 2.0            # a clear peak over the 1/f fit


def test_antiphase_bifins_show_at_twice_the_kick():
    truth, wins = _measure("freedive_line_bifins")
    assert np.median([h for _, h, _ in wins]) == pytest.approx(2 * truth, abs=0.15)


def test_crop_refuses_a_box_outside_the_image():
    img = np.zeros((40, 60), np.uint8)
    assert kickrate.crop(img, (70, 10, 20, 20)) is None
    assert kickrate.crop(img, (50, 10, 20, 20)).shape == (kickrate.CROP, kickrate.CROP)


def test_boxes_by_id_are_zero_based_per_diver(tmp_path):
    gt = tmp_path / "gt.txt"
    gt.write_text("1,1,10,20,30,40,1,-1,-1,-1\n1,2,0,0,5,5,1,-1,-1,-1\n3,1,11,21,30,40,1,-1,-1,-1\n")
    by_id = kickrate.read_boxes_by_id(gt)
    assert by_id == {1: {0: (10.0, 20.0, 30.0, 40.0), 2: (11.0, 21.0, 30.0, 40.0)},
                     2: {0: (0.0, 0.0, 5.0, 5.0)}}
