"""Renderer of SYNTHETIC underwater footage with per-frame ground truth.

Nothing here is filmed: a ``World`` holds a ``SceneSpec`` (water, bottom, divers,
distractors, scripted camera) and renders 8-bit BGR frames from any ``CameraPose``.
The image model is a plain one: radiance J of the bottom and of every object, attenuated
per channel over the distance d, plus the veiling light of the water,
``I = J * exp(-beta d) + B * (1 - exp(-beta d))``, then vignetting, global lighting
variation, optical blur, sensor noise and a JPEG round trip (the paper's footage was
Xvid-compressed). Slowly varying maps (veil, transmission, caustics, shadows) are
computed at 1/4 resolution and upsampled; the pool's lane markers and tile grout are
evaluated per pixel with analytic anti-aliasing; objects are drawn with 2x supersampling.

Everything random comes from ``seed``; every time-dependent quantity is a function of
the world time ``t`` (so a frame depends only on seed, t and camera pose).
"""

from __future__ import annotations

import math
from typing import Iterator, Optional

import cv2
import numpy as np

from .camera import Camera, CameraPose
from .objects import (
    BoxModel,
    BubbleBursts,
    DiveLineModel,
    DiverModel,
    DolphinModel,
    Drawable,
    FishModel,
    KelpModel,
)
from .catalogue import get_scene
from .scene import (
    BoxObject,
    BubbleStream,
    DiveLine,
    Dolphin,
    FishSchool,
    HullShadow,
    Kelp,
    SceneSpec,
    path_position,
)
from .raster import Sprite, clip_sprite, rasterise
from .textures import caustic_texture, footprint_level, pool_luts, reef_texture
from .truth import DiverTruth, Frame, FrameTruth

TWO_PI = 2.0 * math.pi
LOW = 4  # low-resolution factor for smooth maps
MIN_DIVER_PIXELS = 20
_AWAY_COS = math.cos(math.radians(35.0))
_SECTORS = ("right", "up_right", "up", "up_left", "left", "down_left", "down", "down_right")




def _wrap(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return a - TWO_PI * np.floor((a + math.pi) * (1.0 / TWO_PI))


class World:
    """A scene that can be stepped in time and rendered from any camera pose.

    ``render()`` without a camera uses the scene's scripted camera; a closed-loop
    simulator passes its own ``CameraPose`` (integrated from thrust commands) instead.
    """

    def __init__(self, spec: SceneSpec | str, seed: int = 0, size: tuple[int, int] = (768, 576)):
        self.spec = get_scene(spec)
        self.seed = int(seed)
        self.camera_model = Camera(size)
        self.size = (self.camera_model.width, self.camera_model.height)
        self.t = 0.0
        self._prev: Optional[tuple[float, CameraPose]] = None
        W, H = self.size
        wat = self.spec.water
        self._wl, self._hl = max(8, W // LOW), max(8, H // LOW)
        self._cols_lo = (np.arange(self._wl) + 0.5) * (W / self._wl) - 0.5
        self._rows_lo = (np.arange(self._hl) + 0.5) * (H / self._hl) - 0.5
        self._u = np.arange(W, dtype=np.float32)
        self._v = np.arange(H, dtype=np.float32)

        def rng(tag: int) -> np.random.Generator:
            return np.random.default_rng([self.seed, tag])

        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        r2 = ((xx - W / 2) / (W / 2)) ** 2 + ((yy - H / 2) / (H / 2)) ** 2
        vig = (1.0 - wat.vignette * 0.5 * r2).astype(np.float32)
        self._vignette = np.ascontiguousarray(np.repeat(vig[..., None], 3, axis=2))
        r = rng(11)
        self._noise = [
            r.standard_normal((H + 16, W + 16, 3), dtype=np.float32) for _ in range(3)
        ]
        r = rng(12)
        self._shake_f = r.uniform(0.3, 3.0, (6, 6))
        self._shake_p = r.uniform(0, TWO_PI, (6, 6))
        a = 1.0 / np.sqrt(self._shake_f)
        self._shake_a = a / a.sum(axis=1, keepdims=True)
        r = rng(18)
        self._tremor_p = r.uniform(0, TWO_PI, (len(self.spec.camera.tremor), 2))
        r = rng(13)
        self._light_f = r.uniform(0.03, 0.3, 4)
        self._light_p = r.uniform(0, TWO_PI, 4)
        r = rng(14)
        self._cau_tex = caustic_texture(int(r.integers(0, 2**31 - 1)))
        self._cau_layers = []
        for _ in range(2):
            a = float(r.uniform(0, TWO_PI))
            sp = float(r.uniform(0.12, 0.25))
            b = float(r.uniform(0, TWO_PI))
            self._cau_layers.append(((math.cos(a), math.sin(a)),
                                     (sp * math.cos(b), sp * math.sin(b)),
                                     float(r.uniform(0.8, 1.25))))
        self._stain = (r.uniform(0.3, 1.2, (3, 2)), r.uniform(0, TWO_PI, 3))
        r = rng(15)
        self._ray_az = r.uniform(-1.2, 1.2, 7)
        self._ray_w = r.uniform(0.02, 0.07, 7)
        self._ray_a = r.uniform(0.4, 1.0, 7)
        self._ray_v = r.uniform(-0.02, 0.02, 7)
        self._ray_f = r.uniform(0.05, 0.2, 7)
        self._reef_seed = int(rng(19).integers(0, 2**31 - 1))
        self._reef_tex = None
        r = rng(16)
        n = wat.particles
        self._pbox = np.array([11.0, 7.0, 12.0])
        self._p0 = r.uniform(0, 1, (n, 3)) * self._pbox
        self._prad = r.uniform(0.001, 0.0035, n)
        self._pwob = (r.uniform(0.0, 0.03, (n, 3)), r.uniform(0.1, 0.6, (n, 3)),
                      r.uniform(0, TWO_PI, (n, 3)))
        self._psink = r.uniform(-0.01, 0.02, n)

        self.divers = [DiverModel(d, rng(100 + i)) for i, d in enumerate(self.spec.divers)]
        self._breath = [
            BubbleBursts(self.seed, 200 + i, BubbleStream((0, 0, 0), count=12,
                                                          radius=(0.003, 0.009)))
            for i in range(len(self.divers))
        ]
        self._boxes: list[BoxModel] = []
        self._shadows: list[HullShadow] = []
        self._kelp: list[KelpModel] = []
        self._fish: list[FishModel] = []
        self._streams: list[tuple[BubbleBursts, BubbleStream, float]] = []
        self._dolphins: list[DolphinModel] = []
        self._lines: list[DiveLineModel] = []
        for i, obj in enumerate(self.spec.objects):
            r = rng(300 + i)
            if isinstance(obj, BoxObject):
                self._boxes.append(BoxModel(obj, r))
            elif isinstance(obj, HullShadow):
                self._shadows.append(obj)
            elif isinstance(obj, Kelp):
                depth = wat.floor_depth if wat.floor_depth is not None else 15.0
                self._kelp.append(KelpModel(obj, depth, r))
            elif isinstance(obj, FishSchool):
                self._fish.append(FishModel(obj, r))
            elif isinstance(obj, BubbleStream):
                self._streams.append((BubbleBursts(self.seed, 400 + i, obj), obj,
                                      float(r.uniform(0, 1))))
            elif isinstance(obj, Dolphin):
                self._dolphins.append(DolphinModel(obj, r))
            elif isinstance(obj, DiveLine):
                self._lines.append(DiveLineModel(obj, r))
            else:
                raise TypeError(f"unknown scene object {obj!r}")

    # ------------------------------------------------------------------ time and camera
    def step(self, dt: float) -> None:
        """Advance the world clock by ``dt`` seconds (divers swim, fins kick, ...)."""
        if not math.isfinite(dt) or dt < 0:
            raise ValueError(f"dt must be finite and >= 0, got {dt}")
        self.t += dt

    def _shake(self, t: float) -> np.ndarray:
        return np.sum(self._shake_a * np.sin(TWO_PI * self._shake_f * t + self._shake_p), axis=1)

    def lightfootprint_level(self, t: Optional[float] = None) -> float:
        t = self.t if t is None else t
        s = float(np.sum(np.sin(TWO_PI * self._light_f * t + self._light_p))) / 4.0
        return 1.0 + self.spec.water.light_var * s

    def _diver(self, diver_id: int) -> DiverModel:
        for d in self.divers:
            if d.spec.id == diver_id:
                return d
        raise KeyError(f"no diver with id {diver_id}")

    def diver_position(self, diver_id: int, t: Optional[float] = None) -> np.ndarray:
        t = self.t if t is None else t
        return self._diver(diver_id).position(t)

    def scripted_camera(self, t: Optional[float] = None) -> CameraPose:
        """The scene's own camera pose at time ``t`` (default: now)."""
        t = self.t if t is None else t
        cp = self.spec.camera
        s0 = cp.start
        if cp.path is not None:
            x, y, z = (float(v) for v in path_position(cp.path, t))
        else:
            x = s0.x + cp.velocity[0] * t
            y = s0.y + cp.velocity[1] * t
            z = s0.z + cp.velocity[2] * t
        yaw = s0.yaw + cp.yaw_rate * t + cp.pan_amp * math.sin(TWO_PI * cp.pan_hz * t)
        if cp.sway_amp:
            sw = cp.sway_amp * math.sin(TWO_PI * cp.sway_hz * t)
            x += sw * math.cos(yaw)
            z -= sw * math.sin(yaw)
        pitch = s0.pitch + cp.bob_amp * math.sin(TWO_PI * cp.bob_hz * t)
        roll = s0.roll
        if cp.shake or cp.shake_pos:
            sh = self._shake(t)
            yaw += cp.shake * sh[0]
            pitch += cp.shake * sh[1]
            roll += 0.6 * cp.shake * sh[2]
            x += cp.shake_pos * sh[3]
            y += cp.shake_pos * sh[4]
            z += cp.shake_pos * sh[5]
        if cp.follow is not None and (cp.follow_gain or cp.follow_pitch_gain):
            tl = t - cp.follow_lag
            p = self.diver_position(cp.follow, tl)
            if cp.follow_lead:
                p = p + cp.follow_lead * self._diver(cp.follow).heading(tl)[0]
            if cp.follow_gain:
                bearing = math.atan2(p[0] - x, p[2] - z)
                yaw += cp.follow_gain * float(_wrap(bearing - yaw))
            if cp.follow_pitch_gain:  # toward the diver's elevation; bob and shake stay on top
                elev = math.atan2(p[1] - y, math.hypot(p[0] - x, p[2] - z))
                pitch += cp.follow_pitch_gain * (elev - s0.pitch)
        for j, (amp, hz) in enumerate(cp.tremor):
            yaw += amp * math.sin(TWO_PI * hz * t + self._tremor_p[j, 0])
            pitch += amp * math.sin(TWO_PI * hz * t + self._tremor_p[j, 1])
        return CameraPose(float(x), float(y), float(z), float(yaw), float(pitch), float(roll),
                          float(s0.zoom))

    # ------------------------------------------------------------------ background
    def _background(self, cam: CameraPose, t: float) -> tuple[np.ndarray, np.ndarray]:
        W, H = self.size
        wat = self.spec.water
        cm = self.camera_model
        f = cm.focal(cam)
        rays = cm.rays(cam, self._cols_lo, self._rows_lo)
        rx, ry, rz = rays[..., 0], rays[..., 1], rays[..., 2]
        norm = np.sqrt(rx * rx + ry * ry + rz * rz)
        elev = -ry / norm
        veil = np.asarray(wat.veil, dtype=np.float64)
        g = 1.0 + wat.veil_gradient * np.clip(elev, -0.7, 1.0)
        if wat.god_rays:
            az = np.arctan2(rx, rz)
            val = np.zeros_like(az)
            for i in range(len(self._ray_az)):
                c = self._ray_az[i] + self._ray_v[i] * t + 0.05 * math.sin(
                    TWO_PI * self._ray_f[i] * t + i
                )
                wob = math.sin(TWO_PI * self._ray_f[i] * 1.7 * t + 2 * i)
                a = self._ray_a[i] * (0.7 + 0.3 * wob)
                val += a * np.exp(-((_wrap(az - c) / self._ray_w[i]) ** 2))
            g = g * (1.0 + wat.god_rays * val * np.clip(0.35 + 1.3 * elev, 0.0, 1.0))
        if wat.sun:  # Snell's window: the bright surface within ~48 degrees of the zenith
            window = 1.0 / (1.0 + np.exp(-(elev - 0.68) / 0.04))
            g = g * (1.0 + wat.sun * window * (0.5 + 0.5 * np.exp(-(1.0 - elev) / 0.08)))
        veil_lo = (g[..., None] * veil).astype(np.float32)

        fd = wat.floor_depth
        hit = ry > 1e-3
        if fd is None or cam.y >= fd - 0.05 or not hit.any():
            return cv2.resize(veil_lo, (W, H), interpolation=cv2.INTER_LINEAR), veil_lo
        h = fd - cam.y
        ryc = np.where(hit, ry, 1.0)
        s = np.where(hit, h / ryc, 0.0)
        dist = np.where(hit, s * norm, np.inf)
        X = cam.x + s * rx
        Z = cam.z + s * rz
        beta = np.asarray(wat.beta, dtype=np.float64)
        trans = np.exp(-beta[None, None, :] * dist[..., None])
        rot = cam.rotation()
        inv = h / (f * ryc * ryc)
        fX = np.abs((rot[0, 0] * ryc - rx * rot[1, 0]) * inv) + np.abs(
            (rot[0, 1] * ryc - rx * rot[1, 1]) * inv)
        fZ = np.abs((rot[2, 0] * ryc - rz * rot[1, 0]) * inv) + np.abs(
            (rot[2, 1] * ryc - rz * rot[1, 1]) * inv)
        fX = np.where(hit, fX, 50.0)
        fZ = np.where(hit, fZ, 50.0)
        fmax = np.maximum(fX, fZ)

        light = np.ones_like(X)
        if wat.caustics:
            light += wat.caustics * self._caustics(X, Z, t, fmax)
        (sk, sp) = self._stain
        light *= 1.0 + 0.05 * (np.sin(sk[0, 0] * X + sk[0, 1] * Z + sp[0])
                               + np.sin(sk[1, 0] * X - sk[1, 1] * Z + sp[1]))
        for sh in self._shadows:
            c = path_position(sh.path, t)
            ch, shh = math.cos(sh.heading), math.sin(sh.heading)
            dx, dz = X - c[0], Z - c[2]
            a = (dx * ch - dz * shh) / (sh.length / 2)
            b = (dx * shh + dz * ch) / (sh.width / 2)
            dd = np.sqrt(a * a + b * b)
            light *= 1.0 - sh.darkness * np.clip((1.15 - dd) / 0.5, 0.0, 1.0)
        E = wat.light * np.exp(-beta * fd)
        A = veil_lo * (1.0 - trans)
        rows = np.nonzero(hit.any(axis=1))[0]
        r0 = max(0, int(math.floor(self._rows_lo[rows[0]])) - LOW)
        # full-resolution floor coordinates for the rows that can see the bottom
        xn = (self._u - np.float32(cm.cx)) * np.float32(1.0 / f)
        yn = (self._v[r0:] - np.float32(cm.cy)) * np.float32(1.0 / f)
        rt = rot.astype(np.float32)
        hh = np.float32(h)
        fy = rt[1, 0] * xn[None, :] + (rt[1, 1] * yn + rt[1, 2])[:, None]
        np.maximum(fy, np.float32(1e-4), out=fy)
        np.divide(hh, fy, out=fy)
        Xf = rt[0, 0] * xn[None, :] + (rt[0, 1] * yn + rt[0, 2])[:, None]
        Xf *= fy
        Xf += np.float32(cam.x)
        Zf = rt[2, 0] * xn[None, :] + (rt[2, 1] * yn + rt[2, 2])[:, None]
        Zf *= fy
        Zf += np.float32(cam.z)
        img = cv2.resize(A.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
        rows_out = img[r0:]
        if wat.kind == "pool":
            Bm = np.zeros(A.shape[:2] + (4,), dtype=np.float32)
            Bm[..., :3] = trans * light[..., None] * E
            Bf = cv2.resize(Bm, (W, H), interpolation=cv2.INTER_LINEAR)[r0:]
            levx = cv2.resize(footprint_level(fX).astype(np.float32), (W, H),
                              interpolation=cv2.INTER_LINEAR)[r0:]
            levz = cv2.resize(footprint_level(fZ).astype(np.float32), (W, H),
                              interpolation=cv2.INTER_LINEAR)[r0:]
            ax4, gz = self._pool_albedo(Xf, Zf, levx, levz)
            prod = cv2.cvtColor(cv2.multiply(ax4, Bf), cv2.COLOR_BGRA2BGR)
            prod = cv2.multiply(prod, cv2.merge([gz, gz, gz]))
            cv2.add(rows_out, prod, dst=rows_out)
        elif wat.kind == "reef":
            Bm = (trans * (light[..., None] * E)).astype(np.float32)
            Bf = cv2.resize(Bm, (W, H), interpolation=cv2.INTER_LINEAR)[r0:]
            cv2.add(rows_out, cv2.multiply(self._reef_albedo(Xf, Zf, X, Z, fmax, r0), Bf),
                    dst=rows_out)
        else:
            alb_lo, amp_lo = self._sea_albedo_lo(X, Z, fmax)
            Bm = (trans * (light[..., None] * E) * alb_lo).astype(np.float32)
            Bf = cv2.resize(Bm, (W, H), interpolation=cv2.INTER_LINEAR)[r0:]
            cv2.add(rows_out, Bf, dst=rows_out)
            # sand ripples, only where they are resolved (near the camera)
            rip_rows = np.nonzero((amp_lo > 0).any(axis=1))[0]
            if rip_rows.size:
                r1 = max(r0, int(math.floor(self._rows_lo[rip_rows[0]])) - LOW)
                amp = cv2.resize(amp_lo.astype(np.float32), (W, H),
                                 interpolation=cv2.INTER_LINEAR)[r1:]
                Xr, Zr = Xf[r1 - r0:], Zf[r1 - r0:]
                warp = np.sin(Zr * np.float32(0.8) + Xr * np.float32(0.5))
                warp *= np.float32(1.3)
                ph = Xr * np.float32(TWO_PI * 0.8 / 0.13)
                ph += Zr * np.float32(TWO_PI * 0.6 / 0.13)
                ph += warp
                rip = np.sin(ph, out=ph)
                rip *= amp
                rip *= np.float32(0.25)
                tail = img[r1:]
                cv2.add(tail, cv2.multiply(Bf[r1 - r0:], cv2.merge([rip, rip, rip])), dst=tail)
        return img, veil_lo

    def _caustics(self, X: np.ndarray, Z: np.ndarray, t: float, fp: np.ndarray) -> np.ndarray:
        """Animated caustic network: the minimum of two drifting layers of a tileable
        texture, faded where one low-res pixel covers more than a caustic line."""
        tex, n, per = self._cau_tex
        k = n / per
        out = None
        for (ax, az), (vx, vz), sc in self._cau_layers:
            u = (ax * X + az * Z) * sc + vx * t
            v = (-az * X + ax * Z) * sc + vz * t
            u = ((u - np.floor(u / per) * per) * k).astype(np.float32)
            v = ((v - np.floor(v / per) * per) * k).astype(np.float32)
            layer = cv2.remap(tex, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            out = layer if out is None else np.minimum(out, layer)
        fade = np.clip(1.0 - fp * LOW / 0.12, 0.0, 1.0)
        return (out.astype(np.float64) * 2.6 - 0.45) * fade

    def _pool_albedo(self, X, Z, levx, levz) -> tuple[np.ndarray, np.ndarray]:
        """Tile/lane albedo from anti-aliased lookup tables (rows = footprint level).

        Returns the BGR(A) albedo along X (lanes and grout lines along Z) and the
        darkening factor of the grout lines along X.
        """
        wat = self.spec.water
        lut_x, lut_z, nx, nz = pool_luts(
            wat.lane_spacing, wat.lane_width, wat.lane_offset, wat.tile, wat.grout,
            tuple(wat.floor_colour), tuple(wat.lane_colour),
        )
        q = X * np.float32(1.0 / wat.lane_spacing)
        q -= np.floor(q)
        q *= np.float32(nx)
        ax4 = cv2.remap(lut_x, q, levx, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        q = Z * np.float32(1.0 / wat.tile)
        q -= np.floor(q)
        q *= np.float32(nz)
        gz = cv2.remap(lut_z, q, levz, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        return ax4, gz

    def _reef_albedo(self, Xf, Zf, X, Z, fmax, r0: int) -> np.ndarray:
        """Full-resolution reef albedo (BGR float32) at the floor points ``Xf, Zf`` (image
        rows from ``r0``; ``X, Z, fmax`` the low-resolution floor points and footprints):
        the fine texture where a pixel covers under 13 mm of the bottom, fading to the
        blurred one (looked up at low resolution) by 25 mm, so distant reef does not alias."""
        W, H = self.size
        if self._reef_tex is None:
            self._reef_tex = reef_texture(self._reef_seed)
        fine, coarse, n, per = self._reef_tex

        def texel(P, dtype):
            q = P * dtype(1.0 / per)
            q -= np.floor(q)
            q *= dtype(n)
            return q.astype(np.float32, copy=False)

        a = cv2.remap(fine, texel(Xf, np.float32), texel(Zf, np.float32), cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_WRAP).astype(np.float32)
        a *= np.float32(1.0 / 255.0)
        b = cv2.remap(coarse, texel(X, np.float64), texel(Z, np.float64), cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_WRAP)
        b = cv2.resize(b, (W, H), interpolation=cv2.INTER_LINEAR)[r0:]
        fade = np.clip((0.025 - fmax) / 0.012, 0.0, 1.0).astype(np.float32)
        fade = cv2.resize(fade, (W, H), interpolation=cv2.INTER_LINEAR)[r0:]
        a -= b
        a *= cv2.merge([fade, fade, fade])
        a += b
        return a

    def _sea_albedo_lo(self, X, Z, fmax):
        wat = self.spec.water
        (sk, sp) = self._stain
        n = (np.sin(1.1 * X + 0.4 * Z + sp[0]) + np.sin(0.5 * X - 1.3 * Z + sp[1])
             + 0.7 * np.sin(2.3 * X + 1.9 * Z + sp[2]) + 0.5 * np.sin(4.1 * X - 3.3 * Z + sp[1]))
        rock = np.clip((n - 1.2) / 0.7, 0.0, 1.0)
        sand = np.asarray(wat.floor_colour)
        rockc = np.array([0.24, 0.34, 0.33])
        alb = sand[None, None, :] * (1 - rock[..., None]) + rockc * rock[..., None]
        amp = np.clip(1.0 - 2.5 * fmax * LOW / 0.13, 0.0, 1.0) * (1 - rock)
        return alb, amp

    # ------------------------------------------------------------------ objects
    def _drawables(self, t: float, draw_divers: bool) -> list[Drawable]:
        out: list[Drawable] = []
        if draw_divers:
            for dm, bb in zip(self.divers, self._breath):
                out.append(dm.drawable(t))
                if dm.spec.bubbles:
                    rel = [(k, tk, dm.mouth(tk)) for k, tk in dm.breath_times(t - 10.0, t)]
                    out.extend(bb.drawable(t, rel))
        for bx in self._boxes:
            out.append(bx.drawable(t))
        for kp in self._kelp:
            out.extend(kp.drawables(t))
        for fm in self._fish:
            out.append(fm.drawable(t))
        for dm in self._dolphins:
            out.append(dm.drawable(t))
        for ln in self._lines:
            out.append(ln.drawable(t))
        for bb, st, ph in self._streams:
            rel = []
            per = st.period_s
            for k in range(math.floor((t - 10.0) / per - ph) - 1, math.ceil(t / per - ph) + 1):
                tk = (k + ph) * per + 0.25 * per * math.sin(2.3 * k + ph * 7)
                if t - 10.0 <= tk <= t:
                    rel.append((k, tk, np.asarray(st.origin, dtype=np.float64)))
            out.extend(bb.drawable(t, rel))
        return out

    def _particles(self, img: np.ndarray, cam: CameraPose, t: float) -> None:
        wat = self.spec.water
        n = wat.particles
        if n == 0:
            return
        W, H = self.size
        cm = self.camera_model
        f = cm.focal(cam)
        rot = cam.rotation()
        C = cam.position
        centre = C + rot[:, 2] * (self._pbox[2] / 2 - 0.3)
        amp, fr, ph = self._pwob
        cur = np.asarray(wat.current)
        pos = self._p0 + cur * t + amp * np.sin(TWO_PI * fr * t + ph)
        pos[:, 1] += self._psink * t
        rel = np.mod(pos - centre + self._pbox / 2, self._pbox) - self._pbox / 2 + centre
        uv, z = cm.project(rel, cam)
        ok = (z > 0.12) & (uv[:, 0] > -20) & (uv[:, 0] < W + 20) & (uv[:, 1] > -20) & (
            uv[:, 1] < H + 20)
        if not ok.any():
            return
        uv, z = uv[ok], z[ok]
        rad = self._prad[ok] * f / z
        dist = np.linalg.norm(rel[ok] - C, axis=1)
        inten = np.exp(-wat.beta[1] * dist) * 1.1
        near = z < 0.8
        rad = np.where(near, rad * (1.0 + (0.8 - z) * 5.0), rad)
        inten = np.where(near, inten * 0.35, inten)
        pc = np.asarray(wat.particle_colour, dtype=np.float32)
        small = rad < 1.0
        # small ones: bilinear splat of their (sub-pixel) area
        if small.any():
            x = uv[small, 0]
            y = uv[small, 1]
            val = inten[small] * np.minimum(1.0, np.pi * np.maximum(rad[small], 0.35) ** 2)
            x0 = np.floor(x).astype(np.int64)
            y0 = np.floor(y).astype(np.int64)
            fx = x - x0
            fy = y - y0
            flat = img.reshape(-1, 3)
            for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)),
                              (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
                xi, yi = x0 + dx, y0 + dy
                ok = (xi >= 0) & (xi < W) & (yi >= 0) & (yi < H)
                if ok.any():
                    np.add.at(flat, yi[ok] * W + xi[ok],
                              (val[ok] * w[ok])[:, None].astype(np.float32) * pc)
        # larger (near, defocused) ones: soft discs
        for i in np.nonzero(~small)[0]:
            r = float(rad[i])
            cx, cy = float(uv[i, 0]), float(uv[i, 1])
            xa, xb = max(0, int(cx - r - 1)), min(W, int(cx + r + 2))
            ya, yb = max(0, int(cy - r - 1)), min(H, int(cy + r + 2))
            if xb <= xa or yb <= ya:
                continue
            gy, gx = np.ogrid[ya:yb, xa:xb]
            d = np.sqrt((gx - cx) ** 2 + (gy - cy) ** 2)
            wgt = np.clip(r + 0.5 - d, 0.0, 1.0).astype(np.float32) * np.float32(inten[i])
            img[ya:yb, xa:xb] += wgt[..., None] * pc

    # ------------------------------------------------------------------ main entry
    def render(
        self, camera: Optional[CameraPose] = None, *, draw_divers: bool = True
    ) -> tuple[np.ndarray, FrameTruth]:
        """Render the world at its current time from ``camera`` (default: scripted).

        Returns the HxWx3 uint8 BGR image and its ``FrameTruth``. ``draw_divers=False``
        renders the identical frame without divers (and their bubbles), for checks.
        """
        cam = camera if camera is not None else self.scripted_camera()
        t = self.t
        W, H = self.size
        wat = self.spec.water
        img, veil_lo = self._background(cam, t)
        sprites = []
        for dr in self._drawables(t, draw_divers):
            sp = rasterise(dr, cam, veil_lo, self.camera_model, wat)
            if sp is not None:
                sprites.append(sp)
        sprites.sort(key=lambda s: -s.depth)
        for sp in sprites:
            clip = clip_sprite(sp, W, H)
            if clip is None:
                continue
            (iy0, iy1, ix0, ix1), src = clip
            roi = img[iy0:iy1, ix0:ix1]
            roi *= (1.0 - sp.alpha[src])[..., None]
            roi += sp.rgb[src]
        self._particles(img, cam, t)
        truth = self._truth(cam, t, sprites)
        img = cv2.multiply(img, self._vignette, scale=float(self.lightfootprint_level(t)))
        if wat.blur > 0:
            k = 3 if wat.blur < 0.9 else 5
            img = cv2.GaussianBlur(img, (k, k), wat.blur)
        if wat.noise > 0:
            rng = np.random.default_rng([self.seed, 17, int(round(t * 1000.0)) & 0x7FFFFFFF])
            k = int(rng.integers(len(self._noise)))
            oy, ox = (int(v) for v in rng.integers(0, 16, 2))
            nz = self._noise[k][oy:oy + H, ox:ox + W]
            img = cv2.scaleAdd(nz, float(wat.noise) / 255.0, img)
        img = cv2.convertScaleAbs(img, alpha=255.0)
        if wat.jpeg_quality is not None:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(wat.jpeg_quality)])
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        self._prev = (t, cam)
        return img, truth

    def _truth(self, cam: CameraPose, t: float, sprites: list[Sprite]) -> FrameTruth:
        W, H = self.size
        cm = self.camera_model
        divers_sp = [s for s in sprites if s.drawable.diver_id is not None]
        if not divers_sp:
            return FrameTruth([], cam)
        occ = np.zeros((H, W), dtype=np.float32)
        vis: dict[int, float] = {}
        boxes: dict[int, tuple[int, int, int, int]] = {}
        for sp in reversed(sprites):  # near to far
            clip = clip_sprite(sp, W, H)
            if clip is None:
                continue
            (iy0, iy1, ix0, ix1), src = clip
            a = sp.alpha[src]
            o = occ[iy0:iy1, ix0:ix1]
            did = sp.drawable.diver_id
            if did is not None:
                a8 = sp.alpha8[src]
                if cv2.countNonZero(a8) >= MIN_DIVER_PIXELS:
                    bx, by, bw, bh = cv2.boundingRect(a8)
                    boxes[did] = (ix0 + bx, iy0 + by, bw, bh)
                    total = float(sp.alpha.sum())
                    vis[did] = float((a * (1.0 - o)).sum()) / total if total > 0 else 0.0
            np.maximum(o, a, out=o)
        out = []
        beta_g = self.spec.water.beta[1]
        C = cam.position
        for dm in self.divers:
            did = dm.spec.id
            if did not in boxes:
                continue
            sp = next(s for s in divers_sp if s.drawable.diver_id == did)
            x, y, w, h = boxes[did]
            ref = dm.position(t) + (sp.drawable.points[sp.drawable.keys["ref"]]
                                    - sp.drawable.points[sp.drawable.keys["hips"]])
            hips = sp.drawable.points[sp.drawable.keys["hips"]]
            rng_m = float(np.linalg.norm(hips - C))
            heading, speed = dm.heading(t)
            los = (hips - C) / max(rng_m, 1e-6)
            cosang = float(heading @ los)
            p2, _ = cm.project(np.stack([hips, hips + 0.3 * heading]), cam)
            dv = p2[1] - p2[0]
            nv = math.hypot(dv[0], dv[1])
            hdg = (float(dv[0] / nv), float(dv[1] / nv)) if nv > 1e-6 else (0.0, 0.0)
            if speed < 0.05:
                label = "none"
            elif cosang > _AWAY_COS:
                label = "away"
            elif cosang < -_AWAY_COS:
                label = "toward"
            else:
                ang = math.atan2(-hdg[1], hdg[0])
                label = _SECTORS[int(round(ang / (math.pi / 4))) % 8]
            # image velocity of the torso: the diver's own motion + camera motion
            hstep = 0.05
            v3 = dm.velocity(t)
            pa, _ = cm.project(np.stack([ref - hstep * v3, ref + hstep * v3]), cam)
            vel = (pa[1] - pa[0]) / (2 * hstep)
            if self._prev is not None and 0 < t - self._prev[0] <= 0.5:
                q, _ = cm.project(ref[None, :], cam)
                qp, _ = cm.project(ref[None, :], self._prev[1])
                vel = vel + (q[0] - qp[0]) / (t - self._prev[0])
            tips, _ = cm.project(
                sp.drawable.points[[sp.drawable.keys["fin_l"], sp.drawable.keys["fin_r"]]], cam
            )
            out.append(
                DiverTruth(
                    id=did,
                    box=(int(x), int(y), int(w), int(h)),
                    centre=(x + w / 2.0, y + h / 2.0),
                    kick_hz=round(dm.kick_hz(t), 4),
                    direction=label,
                    velocity=(float(vel[0]), float(vel[1])),
                    heading=hdg,
                    range_m=rng_m,
                    transmission=float(math.exp(-beta_g * rng_m)),
                    visible=float(vis.get(did, 0.0)),
                    fin_tips=((float(tips[0, 0]), float(tips[0, 1])),
                              (float(tips[1, 0]), float(tips[1, 1]))),
                )
            )
        return FrameTruth(out, cam)


def render_scene(
    name_or_spec: str | SceneSpec,
    seed: int = 0,
    fps: float = 10.0,
    duration: Optional[float] = None,
    size: tuple[int, int] = (768, 576),
) -> Iterator[Frame]:
    """Render a scene with its scripted camera; yields ``Frame`` objects one by one.

    ``duration`` defaults to the scene's; frame i has stamp i / fps seconds.
    """
    spec = get_scene(name_or_spec)
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be > 0, got {fps}")
    dur = spec.duration if duration is None else float(duration)
    n = int(round(dur * fps))
    world = World(spec, seed=seed, size=size)
    dt = 1.0 / fps
    world._prev = (-dt, world.scripted_camera(-dt))
    for i in range(n):
        world.t = i * dt
        image, truth = world.render()
        yield Frame(i, round(i * dt, 9), image, truth, scene=spec.name, seed=int(seed))
