"""3D things in the synthetic water: a scuba diver or freediver (flutter kick, long
bifins or a monofin), bubbles, kelp, fish, dolphins, a dive line, a rigid box. Each builds
a ``Drawable`` (world points + primitives) for a time t; ``render.py`` projects and draws
them. Nothing here is filmed: it is all modelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple, Optional

import numpy as np

from .scene import (
    BoxObject,
    BubbleStream,
    DiveLine,
    DiverSpec,
    Dolphin,
    FishSchool,
    Kelp,
    path_position,
)

TWO_PI = 2.0 * math.pi
UP = np.array([0.0, -1.0, 0.0])  # world "up" (Y is depth, positive down)
#: direction toward the (sun) light: from above, tilted, as on a sunny afternoon
LIGHT = np.array([0.45, -1.0, 0.25]) / np.linalg.norm([0.45, -1.0, 0.25])


class Prim(NamedTuple):
    """One drawing primitive over ``Drawable.points``.

    kind: "cap" (tapered capsule over 2 points, radii in metres), "ball" (1 point),
    "poly" (convex polygon), "rail" (polyline, radius = half thickness). ``shade``
    multiplies the albedo; ``group`` lets the renderer darken the far leg; ``normal``
    (for "poly") enables back-face culling.
    """

    kind: str
    idx: tuple[int, ...]
    radius: tuple[float, ...]
    albedo: tuple[float, float, float]
    shade: float = 1.0
    highlight: bool = False
    group: str = ""
    normal: Optional[tuple[float, float, float]] = None


@dataclass
class Drawable:
    points: np.ndarray
    prims: list[Prim]
    kind: str
    diver_id: Optional[int] = None
    keys: dict[str, int] = field(default_factory=dict)
    dim_groups: tuple[str, ...] = ()


class _Builder:
    def __init__(self) -> None:
        self.pts: list[np.ndarray] = []
        self.prims: list[Prim] = []

    def pt(self, p: np.ndarray) -> int:
        self.pts.append(p)
        return len(self.pts) - 1

    def cap(self, a, b, ra, rb, albedo, shade=1.0, highlight=True, group="") -> None:
        self.prims.append(
            Prim("cap", (self.pt(a), self.pt(b)), (ra, rb), albedo, shade, highlight, group)
        )

    def ball(self, a, r, albedo, shade=1.0, highlight=True, group="") -> None:
        self.prims.append(Prim("ball", (self.pt(a),), (r,), albedo, shade, highlight, group))

    def poly(self, pts, albedo, shade=1.0, group="", normal=None) -> list[int]:
        ids = tuple(self.pt(p) for p in pts)
        self.prims.append(Prim("poly", ids, (), albedo, shade, False, group, normal))
        return list(ids)

    def rail(self, ids, r, albedo, shade=1.0, group="") -> None:
        self.prims.append(Prim("rail", tuple(ids), (r,), albedo, shade, False, group))

    def build(self, kind: str, **kw) -> Drawable:
        pts = np.array(self.pts, dtype=np.float64) if self.pts else np.zeros((0, 3))
        return Drawable(pts, self.prims, kind, **kw)


def _cross(a, b) -> np.ndarray:
    """3-vector cross product (np.cross is slow for single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else v


def body_axes(
    heading: np.ndarray, back: Optional[tuple[float, float, float]] = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, up, right) of a swimmer whose back faces the surface, or faces ``back``
    (a world direction, made perpendicular to the heading) when that is given."""
    f = _unit(np.asarray(heading, dtype=np.float64))
    if back is not None:
        b = np.asarray(back, dtype=np.float64)
        u = b - float(b @ f) * f
        if np.linalg.norm(u) > 1e-3:
            u = _unit(u)
            return f, u, _cross(f, u)
    u = UP - float(UP @ f) * f
    if np.linalg.norm(u) < 1e-3:
        u = np.array([0.0, 0.0, -1.0]) - float(f[2] * -1.0) * f
    u = _unit(u)
    s = _cross(f, u)
    return f, u, s


def _tint(c, k: float) -> tuple[float, float, float]:
    return (c[0] * k, c[1] * k, c[2] * k)


class DiverModel:
    """A diver: torso, BCD, head, tank (scuba), arms, two legs with fins in antiphase
    (or one monofin kicking in phase, with a whole-body wave)."""

    def __init__(self, spec: DiverSpec, rng: np.random.Generator):
        self.spec = spec
        self.phase0 = float(rng.uniform(0, TWO_PI))
        self.offset = rng.normal(0.0, 0.12, 3) * np.array([1.0, 0.4, 1.0])
        self.m_freq = rng.uniform(0.04, 0.09, 3)
        self.m_phase = rng.uniform(0, TWO_PI, 3)
        self.f_mod_hz = float(rng.uniform(0.05, 0.12))
        self.f_mod_phase = float(rng.uniform(0, TWO_PI))
        self.f_mod = 0.03
        self.breath_phase = float(rng.uniform(0.2, 0.9))

    # -- motion -------------------------------------------------------------------------
    def position(self, t: float) -> np.ndarray:
        p = path_position(self.spec.path, t) + self.offset
        m = self.spec.meander
        if m:
            w = np.sin(TWO_PI * self.m_freq * t + self.m_phase)
            p = p + m * w * np.array([1.0, 0.4, 0.6])
        return p

    def velocity(self, t: float, h: float = 0.5) -> np.ndarray:
        return (self.position(t + h) - self.position(t - h)) / (2.0 * h)

    def heading(self, t: float) -> tuple[np.ndarray, float]:
        v = self.velocity(t)
        sp = float(np.linalg.norm(v))
        if sp < 0.03:
            return _unit(np.asarray(self.spec.facing, dtype=np.float64)), sp
        return v / sp, sp

    def kick_hz(self, t: float) -> float:
        w = TWO_PI * self.f_mod_hz
        return self.spec.kick_hz * (1.0 + self.f_mod * math.cos(w * t + self.f_mod_phase))

    def kick_phase(self, t: float) -> float:
        f0 = self.spec.kick_hz
        w = TWO_PI * self.f_mod_hz
        mod = self.f_mod * (math.sin(w * t + self.f_mod_phase) - math.sin(self.f_mod_phase))
        return TWO_PI * f0 * (t + mod / w) + self.phase0

    def mouth(self, t: float) -> np.ndarray:
        f, u, _s = body_axes(self.heading(t)[0], self.spec.back)
        return self.position(t) + self.spec.scale * (0.86 * f - 0.02 * u)

    def breath_times(self, t0: float, t1: float) -> list[tuple[int, float]]:
        """(burst index, exhalation time) for exhalations in [t0, t1)."""
        per = self.spec.breath_s
        out = []
        for k in range(math.floor(t0 / per - self.breath_phase) - 1,
                       math.ceil(t1 / per - self.breath_phase) + 2):
            tk = (k + self.breath_phase) * per + 0.35 * per * math.sin(1.7 * k + self.phase0)
            if t0 <= tk < t1:
                out.append((k, tk))
        return out

    # -- geometry -------------------------------------------------------------------------
    def drawable(self, t: float) -> Drawable:
        sp = self.spec
        k = sp.scale
        th = self.kick_phase(t)
        heading, _speed = self.heading(t)
        f, u, s = body_axes(heading, sp.back)
        trim = 0.05 + 0.015 * math.sin(2 * th + 0.5)
        if sp.undulation:
            trim += sp.undulation * 0.2 * math.sin(th + 1.6)
        f, u = math.cos(trim) * f + math.sin(trim) * u, math.cos(trim) * u - math.sin(trim) * f
        roll = 0.05 * math.sin(th + 0.3)
        u = math.cos(roll) * u + math.sin(roll) * s
        s = _cross(f, u)
        hip = self.position(t) + 0.01 * k * math.sin(2 * th) * u
        if sp.undulation:
            hip = hip + sp.undulation * 0.07 * k * math.sin(th) * u

        b = _Builder()
        suit, bcd, tank, fins = sp.suit, sp.bcd, sp.tank, sp.fins
        shoulder = hip + k * (0.52 * f + 0.03 * u)
        b.cap(hip - 0.02 * k * f, hip + 0.2 * k * f, 0.15 * k, 0.165 * k, suit, 0.8)
        b.cap(hip + 0.18 * k * f, shoulder, 0.18 * k, 0.2 * k, bcd, 0.85)
        if sp.scuba:
            b.cap(
                hip + k * (0.1 * f + 0.24 * u), hip + k * (0.6 * f + 0.24 * u), 0.09 * k,
                0.09 * k, tank, 1.0,
            )
            b.ball(hip + k * (0.66 * f + 0.25 * u), 0.045 * k, _tint(tank, 0.6), 1.0)
        head = hip + k * (0.77 * f + 0.06 * u)
        b.ball(head, 0.11 * k, suit, 0.85)
        b.ball(head + k * (0.085 * f - 0.02 * u), 0.06 * k, (0.35, 0.32, 0.3), 0.9, False)
        for side in (-1.0, 1.0):
            sh = shoulder + k * (side * 0.2 * s - 0.03 * u)
            el = shoulder + k * (side * 0.24 * s - 0.17 * f - 0.16 * u)
            ha = shoulder + k * (side * 0.07 * s + 0.1 * f - 0.25 * u)
            b.cap(sh, el, 0.06 * k, 0.05 * k, suit, 0.8)
            b.cap(el, ha, 0.05 * k, 0.04 * k, suit, 0.8)

        amp = sp.kick_amp
        mono = sp.monofin
        fl = sp.fin_length
        keys: dict[str, int] = {}
        for leg, (side, ph) in enumerate(((-1.0, th), (1.0, th + math.pi))):
            grp = "L" if leg == 0 else "R"
            if mono:
                ph = th
            a_h = -0.05 + 0.12 * amp * math.sin(ph)
            a_k = 0.14 + 0.2 * amp * (0.5 + 0.5 * math.sin(ph - 1.2))
            a_s = a_h + a_k
            a_f = a_s - 0.15
            a_t = a_f - 0.32 * amp * math.cos(ph - 0.4)

            def d(a: float) -> np.ndarray:
                return -math.cos(a) * f + math.sin(a) * u

            if mono:  # legs together
                hp = hip + k * (side * 0.08 * s)
                kn = hp + k * (0.44 * d(a_h) - side * 0.02 * s)
                an = kn + k * (0.42 * d(a_s) - side * 0.02 * s)
            else:
                hp = hip + k * (side * 0.1 * s)
                kn = hp + k * (0.44 * d(a_h) + side * 0.03 * s)
                an = kn + k * (0.42 * d(a_s) + side * 0.03 * s)
            b.cap(hp, kn, 0.085 * k, 0.065 * k, suit, 0.8, group=grp)
            b.cap(kn, an, 0.06 * k, 0.045 * k, suit, 0.8, group=grp)
            df, dt = d(a_f), d(a_t)
            splay = 0.0 if mono else side * 0.3
            sl = math.cos(splay) * s + math.sin(splay) * u
            mid = an + k * 0.28 * fl * df
            tip = mid + k * 0.30 * fl * dt
            n1 = _cross(df, sl)
            n2 = _cross(dt, sl)
            sh1 = 0.3 + 0.75 * abs(float(n1 @ LIGHT))
            sh2 = 0.3 + 0.75 * abs(float(n2 @ LIGHT))
            w0, w1, w2 = 0.05 * k, 0.095 * k, 0.115 * k
            if sp.fin_width != 1.0:
                w0, w1, w2 = w0 * sp.fin_width, w1 * sp.fin_width, w2 * sp.fin_width
            if mono:  # each half of the one blade reaches out from its ankle
                o1, o2 = side * w1, side * w2
                r_ids = b.poly([an - w0 * sl, an + w0 * sl, mid + (o1 + w1) * sl,
                                mid + (o1 - w1) * sl], fins, sh1, grp)
                t_ids = b.poly([mid + (o1 - w1) * sl, mid + (o1 + w1) * sl,
                                tip + (o2 + w2) * sl, tip + (o2 - w2) * sl], fins, sh2, grp)
            else:
                r_ids = b.poly(
                    [an - w0 * sl, an + w0 * sl, mid + w1 * sl, mid - w1 * sl], fins, sh1, grp
                )
                t_ids = b.poly(
                    [mid - w1 * sl, mid + w1 * sl, tip + w2 * sl, tip - w2 * sl], fins, sh2, grp
                )
            rail_c = _tint(fins, 0.45)
            b.rail([r_ids[0], r_ids[3], t_ids[3]], 0.012 * k, rail_c, 0.8, grp)
            b.rail([r_ids[1], r_ids[2], t_ids[2]], 0.012 * k, rail_c, 0.8, grp)
            b.cap(an, an + k * 0.15 * df, 0.05 * k, 0.04 * k, (0.05, 0.05, 0.05), 0.9, group=grp)
            keys["fin_" + ("l" if leg == 0 else "r")] = b.pt(tip)
            keys["hip_" + ("l" if leg == 0 else "r")] = b.pt(hp)
        keys["ref"] = b.pt(hip + k * 0.25 * f)
        keys["hips"] = b.pt(hip)
        return b.build("diver", diver_id=sp.id, keys=keys, dim_groups=("L", "R"))


class BubbleBursts:
    """Bubble bursts released at given times from given places; pure function of time."""

    def __init__(self, seed: int, tag: int, spec: BubbleStream | None = None):
        self.seed = seed
        self.tag = tag
        self.spec = spec or BubbleStream((0.0, 0.0, 0.0))

    def _burst(self, k: int):
        rng = np.random.default_rng([self.seed, self.tag, 977, k & 0x7FFFFFFF])
        n = self.spec.count
        return (
            rng.uniform(0.0, 0.8, n),  # release delays
            rng.uniform(*self.spec.rise, n),
            rng.uniform(*self.spec.radius, n),
            rng.uniform(0.01, 0.05, (n, 2)),  # wobble amplitude x, z
            rng.uniform(1.2, 3.0, n),  # wobble Hz
            rng.uniform(0, TWO_PI, n),
            rng.normal(0.0, 0.03, (n, 3)),
        )

    def drawable(self, t: float, releases: list[tuple[int, float, np.ndarray]]) -> list[Drawable]:
        """``releases``: (burst key, release time, release point)."""
        out = []
        for key, tk, p0 in releases:
            age0 = t - tk
            if age0 < 0 or age0 > 10.0:
                continue
            delay, rise, rad, wob, wf, wp, off = self._burst(key)
            age = age0 - delay
            ok = age >= 0
            if not np.any(ok):
                continue
            b = _Builder()
            for i in np.nonzero(ok)[0]:
                a = float(age[i])
                y = p0[1] + off[i, 1] - rise[i] * a
                if y < 0.05:
                    continue
                ph = TWO_PI * wf[i] * a + wp[i]
                x = p0[0] + off[i, 0] + wob[i, 0] * math.sin(ph) + 0.02 * a
                z = p0[2] + off[i, 2] + wob[i, 1] * math.cos(ph)
                r = float(rad[i]) * (1.0 + 0.06 * a)
                b.ball(np.array([x, y, z]), r, (0.95, 0.97, 0.97), 1.05, False)
            if b.prims:
                out.append(b.build("bubbles"))
        return out


class KelpModel:
    def __init__(self, spec: Kelp, floor_depth: float, rng: np.random.Generator):
        self.spec = spec
        n = spec.count
        self.base = np.stack(
            [
                rng.uniform(*spec.x_range, n),
                np.full(n, floor_depth),
                rng.uniform(*spec.z_range, n),
            ],
            axis=1,
        )
        self.height = rng.uniform(*spec.height, n)
        self.f_sway = rng.uniform(*spec.sway_hz, n)
        self.f_flut = rng.uniform(*spec.flutter_hz, n)
        self.ph = rng.uniform(0, TWO_PI, (n, 3))
        self.axis = rng.uniform(-0.5, 0.5, n) + 0.3  # sway direction (radians in XZ)
        self.lean = rng.uniform(0.05, 0.25, n)
        self.tint = rng.uniform(0.8, 1.2, n)

    def drawables(self, t: float) -> list[Drawable]:
        """All fronds as one drawable (drawn far to near)."""
        sp = self.spec
        m = 9
        b = _Builder()
        for i in range(sp.count):
            seg = self.height[i] / m
            ax = np.array([math.sin(self.axis[i]), 0.0, math.cos(self.axis[i])])
            p = self.base[i].copy()
            col = _tint(sp.colour, float(self.tint[i]))
            prev = p.copy()
            for j in range(1, m + 1):
                q = j / m
                a = self.lean[i] + (q**1.3) * sp.sway_amp * math.sin(
                    TWO_PI * self.f_sway[i] * t - 0.5 * j + self.ph[i, 0]
                )
                a += (q**2) * sp.flutter_amp * math.sin(
                    TWO_PI * self.f_flut[i] * t - 0.9 * j + self.ph[i, 1]
                )
                direc = math.cos(a) * UP + math.sin(a) * ax
                p = prev + seg * direc
                w = sp.width * (1.1 - 0.5 * q) * (1.0 + 0.15 * math.sin(1.3 * j + self.ph[i, 2]))
                b.cap(prev, p, w, w * 0.9, col, 0.8, highlight=False)
                if j % 2 == 0 and j < m:
                    # a blade hanging off the stipe, fluttering in the current
                    side = _cross(direc, ax)
                    side = side if j % 4 == 0 else -side
                    fl = 0.25 * math.sin(TWO_PI * self.f_flut[i] * t + 1.7 * j + self.ph[i, 2])
                    blade = _unit(side + (0.6 + fl) * ax - 0.5 * direc)
                    ln = 0.35 * seg / 0.3 if seg < 0.3 else 0.35
                    tip = p + ln * blade
                    wv = 0.06 * direc
                    b.poly([p + wv, tip + 0.3 * wv, tip - 0.3 * wv, p - wv], col, 0.9)
                prev = p
        return [b.build("kelp")] if b.prims else []


class FishModel:
    def __init__(self, spec: FishSchool, rng: np.random.Generator):
        self.spec = spec
        n = spec.count
        r = rng.uniform(0, 1, n) ** (1 / 3)
        v = rng.normal(0, 1, (n, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        self.off = v * r[:, None] * np.array(spec.spread)
        self.f_tail = rng.uniform(*spec.tail_hz, n)
        self.f_wan = rng.uniform(0.15, 0.45, (n, 3))
        self.ph = rng.uniform(0, TWO_PI, (n, 5))
        self.size = spec.length * rng.uniform(0.8, 1.2, n)

    def drawable(self, t: float) -> Drawable:
        sp = self.spec
        c = path_position(sp.path, t)
        v = (path_position(sp.path, t + 0.5) - path_position(sp.path, t - 0.5)) / 1.0
        b = _Builder()
        wan = 0.25 * np.sin(TWO_PI * self.f_wan * t + self.ph[:, :3])
        dwan = 0.25 * TWO_PI * self.f_wan * np.cos(TWO_PI * self.f_wan * t + self.ph[:, :3])
        off, vmill = self.off, None
        if sp.mill:  # the school turns about its vertical axis, each fish along its circle
            ca, sa = math.cos(sp.mill * t), math.sin(sp.mill * t)
            x, z = self.off[:, 0], self.off[:, 2]
            off = np.stack([ca * x + sa * z, self.off[:, 1], -sa * x + ca * z], axis=1)
            vmill = sp.mill * np.stack([off[:, 2], np.zeros(sp.count), -off[:, 0]], axis=1)
        for i in range(sp.count):
            p = c + off[i] + wan[i]
            hv = v + dwan[i] * 0.6
            if vmill is not None:
                hv = hv + vmill[i]
            h = _unit(hv)
            f, u, s = body_axes(h)
            L = float(self.size[i])
            wig = 0.22 * L * math.sin(TWO_PI * self.f_tail[i] * t + self.ph[i, 3])
            nose = p + 0.5 * L * f
            root = p - 0.38 * L * f + 0.3 * wig * s
            tip = root - 0.22 * L * f + wig * s
            flash = 0.6 + 0.9 * (0.5 + 0.5 * math.sin(TWO_PI * 0.4 * t + self.ph[i, 4])) ** 8
            b.cap(nose, root, 0.13 * L, 0.05 * L, sp.colour, flash, False)
            b.poly([root, tip + 0.11 * L * u, tip - 0.11 * L * u], sp.colour, 0.8 * flash)
        return b.build("fish")


class BoxModel:
    def __init__(self, spec: BoxObject, rng: np.random.Generator):
        self.spec = spec
        self.ph = float(rng.uniform(0, TWO_PI))

    def drawable(self, t: float) -> Drawable:
        sp = self.spec
        c = path_position(sp.path, t)
        v = path_position(sp.path, t + 0.5) - path_position(sp.path, t - 0.5)
        yaw = math.atan2(v[0], v[2]) + sp.yaw + sp.spin_rate * t
        pitch = sp.rock_amp * math.sin(TWO_PI * sp.rock_hz * t + self.ph)
        f = np.array([math.sin(yaw), 0.0, math.cos(yaw)])
        f, u, s = body_axes(f)
        f, u = math.cos(pitch) * f + math.sin(pitch) * u, math.cos(pitch) * u - math.sin(pitch) * f
        lx, ly, lz = (x / 2 for x in sp.size)
        b = _Builder()
        corners = {}
        for i in (-1, 1):
            for j in (-1, 1):
                for kk in (-1, 1):
                    corners[(i, j, kk)] = c + i * lx * f + j * ly * s + kk * lz * u
        faces = [
            ((1, 0, 0), [(1, -1, -1), (1, 1, -1), (1, 1, 1), (1, -1, 1)], f),
            ((-1, 0, 0), [(-1, -1, -1), (-1, -1, 1), (-1, 1, 1), (-1, 1, -1)], -f),
            ((0, 1, 0), [(-1, 1, -1), (-1, 1, 1), (1, 1, 1), (1, 1, -1)], s),
            ((0, -1, 0), [(-1, -1, -1), (1, -1, -1), (1, -1, 1), (-1, -1, 1)], -s),
            ((0, 0, 1), [(-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)], u),
            ((0, 0, -1), [(-1, -1, -1), (-1, 1, -1), (1, 1, -1), (1, -1, -1)], -u),
        ]
        for _, keys, n in faces:
            shade = 0.4 + 0.6 * max(0.0, float(n @ LIGHT))
            col = sp.top_colour if float(n @ UP) > 0.5 else sp.colour
            b.poly([corners[k] for k in keys], col, shade, normal=tuple(float(x) for x in n))
        return b.build("box")


class DolphinModel:
    """A dolphin: a chain of tapering capsules carrying a vertical travelling wave whose
    amplitude grows toward the tail, flukes pitching with the wave, a dorsal fin."""

    SEGMENTS = 8

    def __init__(self, spec: Dolphin, rng: np.random.Generator):
        self.spec = spec
        self.ph = float(rng.uniform(0, TWO_PI))
        self.bank = float(rng.uniform(-0.15, 0.15))

    def drawable(self, t: float) -> Drawable:
        sp = self.spec
        L = sp.length
        c = path_position(sp.path, t)
        v = path_position(sp.path, t + 0.5) - path_position(sp.path, t - 0.5)
        f, u, s = body_axes(v if float(np.linalg.norm(v)) > 1e-6 else np.array([0.0, 0.0, 1.0]))
        u = math.cos(self.bank) * u + math.sin(self.bank) * s
        s = _cross(f, u)
        th = TWO_PI * sp.tail_hz * t + self.ph
        q = np.linspace(0.0, 1.0, self.SEGMENTS + 1)  # 0 = beak, 1 = fluke notch
        wave = sp.tail_amp * L * (0.12 + q**2.2) * np.sin(th - 2.2 * q)
        pts = c + ((0.42 - q) * L)[:, None] * f + wave[:, None] * u
        rad = L * (0.018 + 0.095 * np.sin(np.pi * np.clip(0.06 + 1.02 * q, 0.0, 1.0)) ** 0.7)
        b = _Builder()
        col = sp.colour
        b.cap(pts[0] + 0.07 * L * f, pts[0], 0.018 * L, 0.03 * L, col, 0.9, False)  # beak
        for j in range(self.SEGMENTS):
            b.cap(pts[j], pts[j + 1], float(rad[j]), float(rad[j + 1]), col, 0.9, False)
        tail = _unit(pts[-1] - pts[-2])
        beat = 0.55 * math.cos(th - 2.6)
        fd = _unit(math.cos(beat) * tail + math.sin(beat) * u)
        root = pts[-1]
        b.poly([root - 0.03 * L * s, root + 0.03 * L * s, root + 0.15 * L * s + 0.10 * L * fd,
                root + 0.02 * L * fd, root - 0.15 * L * s + 0.10 * L * fd], col, 0.75)
        j = 3
        base0, base1 = pts[j] + 0.8 * rad[j] * u, pts[j + 1] + 0.8 * rad[j + 1] * u
        b.poly([base0, base1, base1 + 0.11 * L * u - 0.05 * L * f], _tint(col, 0.8), 0.8)
        for side in (-1.0, 1.0):
            pa = pts[2] + 0.7 * rad[2] * (side * s - 0.4 * u)
            b.poly([pa, pa - 0.06 * L * f, pa + side * 0.12 * L * s - 0.09 * L * f - 0.04 * L * u],
                   col, 0.7)
        return b.build("dolphin")


class DiveLineModel:
    """A vertical rope in 1 m segments, swaying slowly in the current."""

    def __init__(self, spec: DiveLine, rng: np.random.Generator):
        self.spec = spec
        self.ph = rng.uniform(0, TWO_PI, 2)
        self.f = rng.uniform(0.04, 0.09, 2)

    def drawable(self, t: float) -> Drawable:
        sp = self.spec
        n = max(1, int(math.ceil(sp.bottom - sp.top)))
        y = np.linspace(sp.top, sp.bottom, n + 1)
        w = (y - sp.top) / max(sp.bottom - sp.top, 1e-6)
        dx = sp.sway * w * math.sin(TWO_PI * self.f[0] * t + self.ph[0])
        dz = sp.sway * w * math.sin(TWO_PI * self.f[1] * t + self.ph[1])
        pts = np.stack([sp.x + dx, y, sp.z + dz], axis=1)
        b = _Builder()
        for j in range(n):
            b.cap(pts[j], pts[j + 1], sp.radius, sp.radius, sp.colour, 1.0, highlight=False)
        return b.build("line")
