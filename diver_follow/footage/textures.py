"""Textures of the synthetic footage (generated): footprint levels, the pool bottom's
filtered lookup tables, the tileable caustic network and the reef albedo."""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

TWO_PI = 2.0 * math.pi
LEVELS = 44  # footprint levels: 1 mm * 2 ** (k / 4), k = 0..44 (1 mm .. 2 m)


def footprint_level(foot: np.ndarray) -> np.ndarray:
    """The footprint level (0 .. LEVELS) of pixel footprints ``foot`` in metres."""
    return np.clip(4.0 * np.log2(np.maximum(foot, 1e-3) / 1e-3), 0.0, LEVELS - 0.01)


def box_filtered(signal: np.ndarray, res: float, n_out: int) -> np.ndarray:
    """Rows: the periodic ``signal`` (sample spacing ``res`` m) box-filtered over each
    footprint level, resampled to ``n_out`` columns."""
    n = signal.size
    cs = np.concatenate([[0.0], np.cumsum(np.concatenate([signal, signal, signal]))])
    rows = []
    pos = np.arange(n_out) * (n / n_out) + n
    for k in range(LEVELS + 2):
        foot = 1e-3 * 2.0 ** (min(k, LEVELS) / 4.0)
        half = max(0.5, foot / res / 2.0)
        if half >= n / 2:
            rows.append(np.full(n_out, signal.mean()))
            continue
        lo = np.clip(pos - half, 0, 3 * n).astype(np.float64)
        hi = np.clip(pos + half, 0, 3 * n).astype(np.float64)
        rows.append((np.interp(hi, np.arange(3 * n + 1), cs)
                     - np.interp(lo, np.arange(3 * n + 1), cs)) / (hi - lo))
    return np.asarray(rows, dtype=np.float32)


@lru_cache(maxsize=8)
def pool_luts(spacing, lane_w, offset, tile, grout, floor_c, lane_c):
    """Footprint-filtered lookup tables of the pool bottom.

    ``lut_x`` (levels, nx, 4): BGR albedo across X (lanes + grout lines running along Z);
    ``lut_z`` (levels, nz): 1 - grout darkening of the lines running along X.
    The grout along X is periodic within the lane period when it is a multiple of
    ``tile``.
    """
    res = 2.5e-4
    n = int(round(spacing / res))
    x = (np.arange(n) + 0.5) * res
    dl = np.abs(((x - offset) / spacing + 0.5) % 1.0 - 0.5) * spacing
    lane = (dl < lane_w / 2).astype(np.float64)
    dg = np.abs((x / tile + 0.5) % 1.0 - 0.5) * tile
    grout_x = (dg < 0.006).astype(np.float64)
    nx = int(round(spacing / 1e-3))
    lf = box_filtered(lane, res, nx)
    gf = box_filtered(grout_x, res, nx)
    base = (1.0 - grout * gf) * (1.0 - lf)
    lut_x = np.zeros(lf.shape + (4,), dtype=np.float32)
    for c in range(3):
        lut_x[..., c] = base * floor_c[c] + lf * lane_c[c]
    m = int(round(tile / res))
    z = (np.arange(m) + 0.5) * res
    dz = np.abs((z / tile + 0.5) % 1.0 - 0.5) * tile
    grout_z = (dz < 0.006).astype(np.float64)
    nz = int(round(tile / 1e-3))
    lut_z = (1.0 - grout * box_filtered(grout_z, res, nz)).astype(np.float32)
    return lut_x, np.ascontiguousarray(lut_z), nx, nz


@lru_cache(maxsize=16)
def caustic_texture(seed: int, n: int = 192, period: float = 3.0):
    """A tileable caustic-like network (bright thin ridges), ``period`` metres square."""
    r = np.random.default_rng(seed)
    y, x = np.mgrid[0:n, 0:n] / n
    s = np.zeros((n, n))
    for i in range(3):
        m1, m2 = r.integers(-6, 7, 2)
        w1, w2 = r.integers(-3, 4, 2)
        if m1 == 0 and m2 == 0:
            m1 = 4
        warp = 0.9 * np.sin(TWO_PI * (w1 * x + w2 * y) + r.uniform(0, TWO_PI))
        s += np.sin(TWO_PI * (m1 * x + m2 * y) + warp + r.uniform(0, TWO_PI))
    c = np.clip(1.0 - np.abs(s) / 1.1, 0.0, 1.0) ** 2
    return np.ascontiguousarray(c.astype(np.float32)), n, period


@lru_cache(maxsize=8)
def reef_texture(seed: int, n: int = 640, period: float = 3.2):
    """A tileable coral-reef albedo (BGR uint8 = albedo x 255, ``period`` metres square,
    n x n texels) and the same blurred to ~3 cm (float32), for distant pixels. Coral
    patches of several hues with fine structure and dark crevices over pale sand,
    hill-shaded from a height field."""
    r = np.random.default_rng(seed)
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(n) * n, np.fft.fftfreq(n) * n))

    def noise(slope: float, kmax: float) -> np.ndarray:
        amp = np.where((k > 0) & (k <= kmax), np.maximum(k, 1.0) ** -slope, 0.0)
        z = amp * (r.standard_normal((n, n)) + 1j * r.standard_normal((n, n)))
        f = np.fft.ifft2(z).real
        return (f - f.mean()) / (f.std() + 1e-12)

    cover = noise(1.5, 60.0)
    hue = noise(1.3, 40.0)
    detail = noise(0.8, n / 6)
    crev = noise(1.0, 90.0)
    height = 0.7 * cover + 0.5 * noise(1.1, n / 5)
    gx = (np.roll(height, -1, 1) - np.roll(height, 1, 1)) * 0.5
    gz = (np.roll(height, -1, 0) - np.roll(height, 1, 0)) * 0.5
    g = gx * 0.55 + gz * 0.35
    shade = np.clip(1.0 + 0.8 * g / (g.std() + 1e-12) * 0.35, 0.45, 1.5)
    m = np.clip((cover + 0.2) / 0.6, 0.0, 1.0)
    sand = np.array([0.60, 0.66, 0.70])
    palette = np.array([
        [0.42, 0.22, 0.38],  # purple
        [0.16, 0.38, 0.55],  # ochre
        [0.22, 0.36, 0.28],  # brown-green
        [0.45, 0.42, 0.72],  # pink
        [0.30, 0.30, 0.30],  # grey rock
    ])
    hq = np.clip((hue + 2.0) / 4.0, 0.0, 0.999) * (len(palette) - 1)
    i0 = hq.astype(np.int64)
    a = (hq - i0)[..., None]
    coral = palette[i0] * (1.0 - a) + palette[np.minimum(i0 + 1, len(palette) - 1)] * a
    coral = coral * np.clip(0.75 + 0.3 * detail, 0.35, 1.3)[..., None]
    coral = coral * np.where(np.abs(crev) < 0.18, 0.35, 1.0)[..., None]
    sand_t = sand * np.clip(0.95 + 0.06 * detail, 0.8, 1.1)[..., None]
    alb = sand_t * (1.0 - m[..., None]) + coral * m[..., None]
    alb = np.clip(alb * shade[..., None], 0.02, 0.95).astype(np.float32)
    big = np.tile(alb, (3, 3, 1))
    coarse = cv2.GaussianBlur(big, (0, 0), 6.0)[n:2 * n, n:2 * n]
    fine = np.clip(alb * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return fine, np.ascontiguousarray(coarse), n, period
