"""Ground truth records of the synthetic footage and their CSV form.

One ``Frame`` per rendered image; its ``FrameTruth`` lists every diver visible in that
frame (an empty list means "no diver", which the CSV keeps as an explicit row).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Optional

import numpy as np

from .camera import CameraPose

#: direction labels: the diver's own swimming direction as seen by the camera
DIRECTIONS = (
    "away",
    "toward",
    "right",
    "left",
    "up",
    "down",
    "up_right",
    "up_left",
    "down_right",
    "down_left",
    "none",
)

CSV_HEADER = ("frame", "stamp", "id", "x", "y", "w", "h", "cx", "cy", "kick_hz", "direction")


@dataclass(frozen=True)
class DiverTruth:
    """What is true about one diver in one frame.

    ``box`` is (x, y, w, h) in pixels around every pixel the diver (fins included)
    touches, clipped to the image; ``centre`` is the centre of that box. ``direction``
    is one of ``DIRECTIONS``: "away"/"toward" when the diver swims within 35 degrees of
    the line of sight, else the image direction of its heading. ``heading`` is that
    heading as an image unit vector. ``velocity`` is the image velocity (px/s) of the
    diver's torso as seen in the frames, camera motion included. ``range_m`` is the
    distance to the hips, ``transmission`` the fraction of the diver's (green) radiance
    that survives the water at that range, ``visible`` the fraction of its projected
    area that is inside the image and not hidden by nearer things, ``fin_tips`` the
    pixel positions of the left and right fin tips.
    """

    id: int
    box: tuple[int, int, int, int]
    centre: tuple[float, float]
    kick_hz: float
    direction: str
    velocity: tuple[float, float] = (math.nan, math.nan)
    heading: tuple[float, float] = (0.0, 0.0)
    range_m: float = math.nan
    transmission: float = math.nan
    visible: float = math.nan
    fin_tips: tuple[tuple[float, float], tuple[float, float]] | None = None


@dataclass(frozen=True)
class FrameTruth:
    divers: list[DiverTruth] = field(default_factory=list)
    camera: Optional[CameraPose] = None


@dataclass
class Frame:
    """One rendered frame. ``stamp`` is seconds from the start of the scene.

    ``image`` is HxWx3 uint8 BGR, or None for frames read back from a truth file.
    """

    index: int
    stamp: float
    image: Optional[np.ndarray]
    truth: FrameTruth
    scene: str = ""
    seed: int = 0


def _fmt(v: float, nd: int) -> str:
    return f"{v:.{nd}f}"


def write_truth_csv(path: str | Path, frames: Iterable[Frame]) -> int:
    """Write ground truth as CSV (one row per diver per frame, an empty row for none).

    Returns the number of frames written. ``frames`` may be a generator; images are not
    kept.
    """
    n = 0
    path = Path(path)
    with path.open("w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(CSV_HEADER)
        for fr in frames:
            n += 1
            st = _fmt(fr.stamp, 6)
            if not fr.truth.divers:
                wr.writerow([fr.index, st] + [""] * 9)
                continue
            for d in fr.truth.divers:
                x, y, w, h = d.box
                wr.writerow(
                    [
                        fr.index,
                        st,
                        d.id,
                        x,
                        y,
                        w,
                        h,
                        _fmt(d.centre[0], 2),
                        _fmt(d.centre[1], 2),
                        _fmt(d.kick_hz, 4),
                        d.direction,
                    ]
                )
    return n


def read_truth_csv(path: str | Path) -> list[Frame]:
    """Read a CSV written by ``write_truth_csv`` back into frames (``image`` is None).

    Fields the CSV does not hold (velocity, range, ...) are NaN. Raises ``ValueError``
    with the line number for a malformed file.
    """
    path = Path(path)
    frames: dict[int, Frame] = {}
    with path.open(newline="") as fh:
        rd = csv.reader(fh)
        header = next(rd, None)
        if header is None or tuple(h.strip() for h in header) != CSV_HEADER:
            raise ValueError(f"{path}: not a ground-truth CSV (header {header!r})")
        for lineno, row in enumerate(rd, start=2):
            if not row:
                continue
            if len(row) != len(CSV_HEADER):
                raise ValueError(f"{path}:{lineno}: expected {len(CSV_HEADER)} fields")
            try:
                idx = int(row[0])
                stamp = float(row[1])
                fr = frames.get(idx)
                if fr is None:
                    fr = Frame(idx, stamp, None, FrameTruth([]))
                    frames[idx] = fr
                if row[2].strip() == "":
                    continue
                d = DiverTruth(
                    id=int(row[2]),
                    box=(int(row[3]), int(row[4]), int(row[5]), int(row[6])),
                    centre=(float(row[7]), float(row[8])),
                    kick_hz=float(row[9]),
                    direction=row[10],
                )
            except ValueError as exc:
                raise ValueError(f"{path}:{lineno}: {exc}") from None
            fr.truth.divers.append(d)
    return [frames[k] for k in sorted(frames)]
