"""Rasterising the objects of the synthetic footage (generated): one ``Drawable`` from
one camera pose into a premultiplied ``Sprite``, and where a sprite falls in the image."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

from .camera import Camera, CameraPose
from .objects import Drawable
from .scene import WaterSpec

@dataclass
class Sprite:
    x0: int
    y0: int
    rgb: np.ndarray  # (h, w, 3) float32, premultiplied
    alpha: np.ndarray  # (h, w) float32
    alpha8: np.ndarray  # (h, w) uint8
    depth: float
    drawable: Drawable
    uv: np.ndarray


def clip_sprite(sp: Sprite, W: int, H: int):
    """The part of a sprite inside a WxH image: ((iy0, iy1, ix0, ix1), sprite slices), or
    None when it lies outside."""
    h, w = sp.alpha.shape
    ax0, ay0 = max(0, -sp.x0), max(0, -sp.y0)
    ix0, iy0 = sp.x0 + ax0, sp.y0 + ay0
    ix1, iy1 = min(W, sp.x0 + w), min(H, sp.y0 + h)
    if ix1 <= ix0 or iy1 <= iy0:
        return None
    return (iy0, iy1, ix0, ix1), (slice(ay0, ay0 + iy1 - iy0), slice(ax0, ax0 + ix1 - ix0))


#: the near plane (m along the optical axis): primitives are drawn in front of it only
NEAR = 0.1


def clip_near(points: np.ndarray, z: np.ndarray, prims: list) -> tuple[np.ndarray, list]:
    """Primitives that cross the near plane cut to their part in front of it.

    ``z`` is the camera depth of each point. A "poly" with vertices on both sides of
    ``NEAR`` gets the Sutherland-Hodgman clip of its outline against the plane (the
    vertices in front and, where an edge crosses, the crossing point); a "cap" has its end
    behind moved to the crossing, its radius interpolated; a "rail" is cut into its runs in
    front, each ended at its crossings. Camera depth is affine in world coordinates, so the
    world-space interpolation lands on the plane. New points are appended to ``points``
    (existing indices stay valid), a rail's further runs are appended to the prims.
    Without this, a primitive with one point behind the camera was dropped whole: a large
    face (a rock overhang the camera looks up under) or a dive line's segment vanished
    from the frames where its near end crossed, and flickered in the kick band.
    """
    if not len(z) or float(z.min()) >= NEAR:          # the common case: all in front
        return points, prims
    extra: list[np.ndarray] = []
    out = list(prims)
    n0 = len(points)

    def cross(a: int, b: int) -> tuple[int, float]:
        t = (NEAR - float(z[a])) / (float(z[b]) - float(z[a]))
        extra.append(points[a] + t * (points[b] - points[a]))
        return n0 + len(extra) - 1, t

    for j, p in enumerate(prims):
        if p.kind == "ball" or len(p.idx) < 2:
            continue
        front = z[list(p.idx)] >= NEAR
        if front.all() or not front.any():
            continue
        if p.kind == "cap":
            a, b = p.idx
            ra, rb = p.radius
            if front[0]:
                c, t = cross(a, b)
                out[j] = p._replace(idx=(a, c), radius=(ra, ra + t * (rb - ra)))
            else:
                c, t = cross(b, a)
                out[j] = p._replace(idx=(c, b), radius=(rb + t * (ra - rb), rb))
        elif p.kind == "poly":
            ids: list[int] = []
            m = len(p.idx)
            for k in range(m):
                a, b = p.idx[k], p.idx[(k + 1) % m]
                if front[k]:
                    ids.append(a)
                if front[k] != front[(k + 1) % m]:
                    ids.append(cross(a, b)[0])
            out[j] = p._replace(idx=tuple(ids))
        else:                                          # rail: its runs in front
            runs: list[list[int]] = []
            run: list[int] = []
            for k, a in enumerate(p.idx):
                if k and front[k] != front[k - 1]:
                    c = cross(p.idx[k - 1], a)[0] if front[k - 1] else cross(a, p.idx[k - 1])[0]
                    run.append(c)
                    if not front[k]:
                        runs.append(run)
                        run = []
                if front[k]:
                    run.append(a)
            if run:
                runs.append(run)                      # each run: >= 1 vertex + a crossing
            out[j] = p._replace(idx=tuple(runs[0]))
            out.extend(p._replace(idx=tuple(r)) for r in runs[1:])
    if not extra:
        return points, prims
    return np.concatenate([points, np.asarray(extra)]), out


def rasterise(dr: Drawable, cam: CameraPose, veil_lo: np.ndarray, camera_model: Camera,
              water: WaterSpec) -> Optional[Sprite]:
    """Draw one drawable from ``cam`` (2x supersampled) into a ``Sprite``: radiance
    attenuated over distance through ``water`` plus the veil sampled from ``veil_lo`` (the
    low-resolution veil map); None when nothing of it is visible."""
    prims = dr.prims
    if not prims:
        return None
    W, H = camera_model.width, camera_model.height
    cm = camera_model
    hl, wl = veil_lo.shape[:2]
    f = cm.focal(cam)
    pts3 = dr.points
    uv, z = cm.project(pts3, cam)
    pts3, prims = clip_near(pts3, z, prims)
    if len(pts3) != len(uv):
        uv, z = cm.project(pts3, cam)
        # a crossing point lies on the plane within rounding
        z = np.where(np.abs(z - NEAR) < 1e-9, NEAR, z)
    C = cam.position
    dist = np.linalg.norm(pts3 - C, axis=1)
    wat = water
    beta = np.asarray(wat.beta)
    n = len(prims)
    counts = np.fromiter((len(p.idx) for p in prims), np.int64, n)
    flat = np.fromiter(itertools.chain.from_iterable(p.idx for p in prims), np.int64,
                       int(counts.sum()))
    starts = np.zeros(n, dtype=np.int64)
    np.cumsum(counts[:-1], out=starts[1:])
    zf = z[flat]
    zmin = np.minimum.reduceat(zf, starts)
    zmean = np.add.reduceat(zf, starts) / counts
    dmean = np.add.reduceat(dist[flat], starts) / counts
    ymean = np.add.reduceat(pts3[flat, 1], starts) / counts
    keep = zmin >= NEAR
    has_n = [i for i, p in enumerate(prims) if p.normal is not None]
    if has_n:
        cen = np.add.reduceat(pts3[flat], starts, axis=0) / counts[:, None]
        for i in has_n:
            if float(np.dot(prims[i].normal, cen[i] - C)) > 0:
                keep[i] = False
    if not keep.any():
        return None
    shade = np.fromiter((p.shade for p in prims), np.float64, n)
    if dr.dim_groups and "hip_l" in dr.keys:
        far = "L" if dist[dr.keys["hip_l"]] > dist[dr.keys["hip_r"]] else "R"
        shade *= np.fromiter((0.72 if p.group == far else 1.0 for p in prims), np.float64, n)
    alb = np.array([p.albedo for p in prims], dtype=np.float64) * shade[:, None]
    tr = np.exp(-beta[None, :] * dmean[:, None])
    E = wat.light * np.exp(-beta[None, :] * np.clip(ymean, 0.0, None)[:, None])
    if wat.object_light != 1.0:
        E = E * wat.object_light
    cu = float(np.clip(np.median(uv[:, 0]), 0, W - 1))
    cv_ = float(np.clip(np.median(uv[:, 1]), 0, H - 1))
    B = veil_lo[min(hl - 1, int(cv_ / H * hl)),
                min(wl - 1, int(cu / W * wl))].astype(np.float64)
    J = alb * E
    col = np.clip((J * tr + B[None, :] * (1.0 - tr)) * 255.0 + 0.5, 0, 255).astype(np.int64)
    colh = np.clip((np.minimum(J * 1.45, 1.0) * tr + B[None, :] * (1.0 - tr)) * 255.0 + 0.5,
                   0, 255).astype(np.int64)
    # radii in pixels at the first / last point of each prim
    r0 = np.fromiter((p.radius[0] if p.radius else 0.0 for p in prims), np.float64, n)
    r1 = np.fromiter((p.radius[-1] if p.radius else 0.0 for p in prims), np.float64, n)
    i_first = flat[starts]
    i_second = flat[np.minimum(starts + 1, len(flat) - 1)]
    ra = r0 * f / np.maximum(z[i_first], 0.1)
    rb = r1 * f / np.maximum(z[i_second], 0.1)
    rmax = np.maximum(r0, r1) * f / np.maximum(zmin, 0.1)
    uf = uv[flat]
    xmin = np.minimum.reduceat(uf[:, 0], starts) - rmax
    xmax = np.maximum.reduceat(uf[:, 0], starts) + rmax
    ymin = np.minimum.reduceat(uf[:, 1], starts) - rmax
    ymax = np.maximum.reduceat(uf[:, 1], starts) + rmax
    x0 = int(math.floor(max(float(xmin[keep].min()), -W * 0.5))) - 2
    x1 = int(math.ceil(min(float(xmax[keep].max()), W * 1.5))) + 2
    y0 = int(math.floor(max(float(ymin[keep].min()), -H * 0.5))) - 2
    y1 = int(math.ceil(min(float(ymax[keep].max()), H * 1.5))) + 2
    if x1 <= 0 or y1 <= 0 or x0 >= W or y0 >= H or x1 - x0 < 2 or y1 - y0 < 2:
        return None
    ww, hh = x1 - x0, y1 - y0
    ss = 2 if ww * hh < 0.5 * W * H else 1
    canvas = np.zeros((hh * ss, ww * ss, 4), dtype=np.uint8)
    sc = ss * 8.0
    P = np.clip((uv - (x0, y0)) * sc, -1e6, 1e6)  # fixed point (3 fractional bits)
    Pi = np.round(P).astype(np.int32)
    ra_s, rb_s = ra * sc, rb * sc
    rot = cam.rotation()
    up = -rot[1, :2]
    up = up / (math.hypot(up[0], up[1]) or 1.0)  # image direction of world up
    order = np.nonzero(keep)[0]
    order = order[np.argsort(-zmean[order], kind="stable")]
    # capsule outlines for every prim at once (only used for "cap" prims)
    A2 = P[i_first]
    B2 = P[i_second]
    D = B2 - A2
    L = np.hypot(D[:, 0], D[:, 1])
    L[L < 1e-6] = 1e-6
    N = np.stack([-D[:, 1] / L, D[:, 0] / L], axis=1)
    ra_c, rb_c = ra_s[:, None], rb_s[:, None]
    quads = np.stack([A2 + N * ra_c, B2 + N * rb_c, B2 - N * rb_c, A2 - N * ra_c], axis=1)
    quads = np.round(quads).astype(np.int32)
    hoff_a = up[None, :] * (0.4 * ra_c)
    hoff_b = up[None, :] * (0.4 * rb_c)
    ha, hb = A2 + hoff_a, B2 + hoff_b
    hquads = np.stack([ha + N * 0.42 * ra_c, hb + N * 0.42 * rb_c,
                       hb - N * 0.42 * rb_c, ha - N * 0.42 * ra_c], axis=1)
    hquads = np.round(hquads).astype(np.int32)
    Ai = np.round(A2).astype(np.int64)
    Bi = np.round(B2).astype(np.int64)
    HAi = np.round(A2 + hoff_a).astype(np.int64)
    HBi = np.round(B2 + hoff_b).astype(np.int64)
    rai = np.maximum(1, (ra_s + 0.5).astype(np.int64))
    rbi = np.maximum(1, (rb_s + 0.5).astype(np.int64))
    hrai = np.maximum(1, (0.42 * ra_s + 0.5).astype(np.int64))
    hrbi = np.maximum(1, (0.42 * rb_s + 0.5).astype(np.int64))
    fill, circ = cv2.fillConvexPoly, cv2.circle
    L8 = cv2.LINE_8
    for j in order:
        p = prims[j]
        c = col[j]
        c4 = (int(c[0]), int(c[1]), int(c[2]), 255)
        kind = p.kind
        if kind == "cap":
            fill(canvas, quads[j], c4, L8, 3)
            circ(canvas, (int(Ai[j, 0]), int(Ai[j, 1])), int(rai[j]), c4, -1, L8, 3)
            circ(canvas, (int(Bi[j, 0]), int(Bi[j, 1])), int(rbi[j]), c4, -1, L8, 3)
            if p.highlight and max(ra_s[j], rb_s[j]) > 12:
                ch = colh[j]
                h4 = (int(ch[0]), int(ch[1]), int(ch[2]), 255)
                fill(canvas, hquads[j], h4, L8, 3)
                circ(canvas, (int(HAi[j, 0]), int(HAi[j, 1])), int(hrai[j]), h4, -1, L8, 3)
                circ(canvas, (int(HBi[j, 0]), int(HBi[j, 1])), int(hrbi[j]), h4, -1, L8, 3)
        elif kind == "poly":
            cv2.fillPoly(canvas, [Pi[list(p.idx)]], c4, L8, 3)
        elif kind == "ball":
            circ(canvas, (int(Ai[j, 0]), int(Ai[j, 1])), int(rai[j]), c4, -1, L8, 3)
            if p.highlight and ra_s[j] > 12:
                ch = colh[j]
                h4 = (int(ch[0]), int(ch[1]), int(ch[2]), 255)
                hc = A2[j] + up * ra_s[j] * 0.35
                circ(canvas, (int(round(hc[0])), int(round(hc[1]))),
                     max(1, int(ra_s[j] * 0.45 + 0.5)), h4, -1, L8, 3)
        else:  # rail
            th = max(1, int(round(2 * rmax[j] * ss)))
            cv2.polylines(canvas, [Pi[list(p.idx)]], False, c4, th, L8, 3)
    small = cv2.resize(canvas, (ww, hh), interpolation=cv2.INTER_AREA) if ss == 2 else canvas
    a8 = np.ascontiguousarray(small[..., 3])
    if cv2.countNonZero(a8) == 0:
        return None
    inv255 = np.float32(1.0 / 255.0)
    return Sprite(
        x0, y0, small[..., :3].astype(np.float32) * inv255, a8.astype(np.float32) * inv255,
        a8, float(np.median(dmean[keep])), dr, uv,
    )
