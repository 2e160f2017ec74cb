"""Operator geometry: the directional trajectories (the paper's 17) and their anchors.

An operator is a Gaussian subwindow whose centre moves along a straight trajectory in XYT
over one window. ``Geometry`` holds every operator of a config on the working image (all
positions in working px); operator ``k = anchor * D + direction``. The paper layout has
one anchor and the Fig. 4 trajectories (edge to edge through the centre, centre to edge,
and toward/away); the grid layout tiles the direction shapes over a grid of anchors, each
anchor being the trajectory's newest position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

_ANGLE_NAMES8 = ("right", "down-right", "down", "down-left", "left", "up-left", "up",
                 "up-right")
_PAPER_CROSS8 = ("left-to-right", "top-left-to-bottom-right", "top-to-bottom",
                 "top-right-to-bottom-left", "right-to-left", "bottom-right-to-top-left",
                 "bottom-to-top", "bottom-left-to-top-right")


@dataclass(frozen=True)
class Direction:
    """One directional operator shape (the same for every anchor).

    ``start``/``end`` are in fractions of the image (x / width, y / height): for the paper
    layout the absolute Fig. 4 positions, for the grid layout relative to the anchor (the
    end, at (0, 0)) over one window.
    """

    index: int
    name: str
    velocity: tuple          # unit image-motion vector, (0, 0) for toward/away
    start: tuple
    end: tuple


def _angle_name(j: int, n: int) -> str:
    return _ANGLE_NAMES8[j] if n == 8 else f"angle-{360.0 * j / n:g}deg"


def _box_unit(theta: float) -> tuple[float, float]:
    """Direction theta in normalised image coords, scaled to touch the unit box."""
    c, s = math.cos(theta), math.sin(theta)
    m = max(abs(c), abs(s))
    return c / m, s / m


@dataclass(frozen=True, eq=False)
class Geometry:
    """Operators on the working image (all positions in working px)."""

    src_size: tuple          # (W, H) source
    work_size: tuple         # (w, h) working
    sigma: tuple             # Gaussian sigma (x, y), working px
    ksize: tuple
    anchors: np.ndarray      # (A, 2) int anchor positions (grid) or (1, 2) zeros (paper)
    grid_shape: tuple        # (ny, nx) of the anchors
    end_off: np.ndarray      # (D, 2) int newest position relative to the anchor
    disp: np.ndarray         # (D, 2) float start->end displacement over one window
    unit: np.ndarray         # (D, 2) float unit velocity
    names: tuple
    ego_lim: int             # largest compensated shift over a window, working px
    tables: dict = field(default_factory=dict, repr=False)   # see ``per_operator``

    @property
    def num_dirs(self) -> int:
        return len(self.names)

    @property
    def num_ops(self) -> int:
        return len(self.anchors) * self.num_dirs

    @property
    def anchor_flat(self) -> np.ndarray:
        """(A,) int32 flat working-image offsets of the anchors."""
        return (self.anchors[:, 1] * self.work_size[0] + self.anchors[:, 0]).astype(np.int32)

    def per_operator(self) -> dict:
        """(K, ...) tables: newest positions ``end`` and displacements ``disp`` (working px),
        ``direction``, ``velocity``, and the grid's ``anchor_x`` (nx,) / ``anchor_y`` (ny,).
        Computed once per geometry."""
        if self.tables:
            return self.tables
        k, na = self.num_ops, len(self.anchors)
        ny, nx = self.grid_shape
        ax, ay = self.anchors[:nx, 0], self.anchors[::nx, 1]
        assert np.array_equal(self.anchors, np.stack(
            [np.tile(ax, ny), np.repeat(ay, nx)], axis=1)), "anchors must form a grid"
        self.tables.update(
            anchor_x=ax, anchor_y=ay,
            end=(self.anchors[:, None, :] + self.end_off[None]).reshape(k, 2).astype(np.float64),
            disp=np.tile(self.disp, (na, 1)),
            direction=np.tile(np.arange(self.num_dirs, dtype=np.int32), na),
            velocity=np.tile(self.unit, (na, 1)).astype(np.float32))
        return self.tables

    def to_src(self, p_work: np.ndarray) -> np.ndarray:
        """Working px (..., 2) -> source px, float32 (pixel centres map to pixel centres)."""
        sx = self.src_size[0] / self.work_size[0]
        sy = self.src_size[1] / self.work_size[1]
        return ((p_work + 0.5) * np.array([sx, sy]) - 0.5).astype(np.float32)


def _paper_directions(cfg, w: float, h: float):
    n = cfg.num_angles
    names, ends, disps = [], [], []
    sw, sh = cfg.subwindow * w, cfg.subwindow * h
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    hx, hy = max(w / 2.0 - sw / 2.0, 0.0), max(h / 2.0 - sh / 2.0, 0.0)
    for ring in (0, 1):
        for j in range(n):
            ux, uy = _box_unit(2 * math.pi * j / n)
            if ring == 0:  # edge to edge through the centre
                start = (cx - ux * hx, cy - uy * hy)
                end = (cx + ux * hx, cy + uy * hy)
                names.append(_PAPER_CROSS8[j] if n == 8 else f"cross-{_angle_name(j, n)}")
            else:  # from the centre out to the edge
                start = (cx, cy)
                end = (cx + ux * hx, cy + uy * hy)
                names.append(f"{_angle_name(j, n)}-from-centre")
            ends.append(end)
            disps.append((end[0] - start[0], end[1] - start[1]))
    names.append("toward-away")
    ends.append((cx, cy))
    disps.append((0.0, 0.0))
    return names, ends, disps


def _grid_directions(cfg, w: float):
    n = cfg.num_angles
    names, ends, disps = [], [], []
    for length in cfg.trajectory_lengths:
        for j in range(n):
            th = 2 * math.pi * j / n
            d = length * w
            names.append(f"{_angle_name(j, n)}@{length:g}")
            ends.append((0.0, 0.0))
            disps.append((d * math.cos(th), d * math.sin(th)))
    names.append("toward-away")
    ends.append((0.0, 0.0))
    disps.append((0.0, 0.0))
    return names, ends, disps


def directions_spec(cfg, w: float, h: float):
    """(names, end offset from anchor, displacement) of the D directions, working px."""
    if cfg.layout == "paper":
        names, ends, disps = _paper_directions(cfg, w, h)
    else:
        names, ends, disps = _grid_directions(cfg, w)
    disp = np.array(disps, np.float64).reshape(-1, 2)
    disp[np.abs(disp) < 1e-9] = 0.0
    return tuple(names), np.array(ends, np.float64).reshape(-1, 2), disp


def build_geometry(cfg, width: int, height: int) -> Geometry:
    """Every operator of ``cfg`` for a ``width`` x ``height`` source image."""
    ww = int(cfg.work_width)
    wh = max(8, int(round(ww * height / float(width))))
    names, ends, disp = directions_spec(cfg, ww, wh)
    if cfg.layout == "paper":
        anchors = np.zeros((1, 2), np.int64)
        grid = (1, 1)
        end_off = np.rint(ends).astype(np.int64)
    else:
        xs = np.floor((np.arange(cfg.anchors_x) + 0.5) * ww / cfg.anchors_x).astype(np.int64)
        ys = np.floor((np.arange(cfg.anchors_y) + 0.5) * wh / cfg.anchors_y).astype(np.int64)
        gy, gx = np.meshgrid(ys, xs, indexing="ij")
        anchors = np.stack([gx.ravel(), gy.ravel()], axis=1)
        grid = (cfg.anchors_y, cfg.anchors_x)
        end_off = np.zeros_like(np.rint(ends).astype(np.int64))
    norm = np.hypot(disp[:, 0], disp[:, 1])
    unit = np.where(norm[:, None] > 0, disp / np.maximum(norm, 1e-12)[:, None], 0.0)
    ego_lim = int(math.ceil(cfg.ego_max_shift * ww)) if cfg.ego_motion else 0
    sx, sy = cfg.subwindow * ww / 4.0, cfg.subwindow * wh / 4.0
    sx, sy = max(sx, 0.3), max(sy, 0.3)
    ksize = (2 * int(math.ceil(3 * sx)) + 1, 2 * int(math.ceil(3 * sy)) + 1)
    return Geometry(src_size=(int(width), int(height)), work_size=(ww, wh), sigma=(sx, sy),
                    ksize=ksize, anchors=anchors, grid_shape=grid, end_off=end_off,
                    disp=disp, unit=unit, names=names, ego_lim=ego_lim)


def direction_set(cfg, width: int = 768, height: int = 576) -> list[Direction]:
    """The D operator shapes of ``cfg`` (see ``Direction``), for an image of that size."""
    g = build_geometry(cfg, width, height)
    ww, wh = g.work_size
    out = []
    for d, name in enumerate(g.names):
        ex, ey = g.end_off[d]
        dx, dy = g.disp[d]
        out.append(Direction(index=d, name=name,
                             velocity=(float(g.unit[d, 0]), float(g.unit[d, 1])),
                             start=(float((ex - dx) / ww), float((ey - dy) / wh)),
                             end=(float(ex / ww), float(ey / wh))))
    return out
