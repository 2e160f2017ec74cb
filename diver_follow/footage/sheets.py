"""Contact sheets of the SYNTHETIC scenes and the default bags committed in ``bags/``."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from .render import World, render_scene
from .catalogue import get_scene
from .scene import SceneSpec

#: the bags committed in the repository: name -> (scene, seed, duration s, JPEG quality)
#: (15 s at 10 fps = 150 frames of 768x576; JPEG 62 keeps each bag under 4 MB)
DEFAULT_BAGS: dict[str, tuple[str, int, float, int]] = {
    "pool": ("pool_across", 1, 15.0, 62),
    "ocean": ("ocean_diagonal", 1, 15.0, 62),
    "two_divers": ("two_divers", 1, 15.0, 62),
    "negative": ("pool_pan_negative", 1, 15.0, 62),
}
DEFAULT_FPS = 10.0


def contact_sheet(
    name: str | SceneSpec,
    path: str | Path,
    *,
    seed: int = 0,
    n: int = 4,
    tile: tuple[int, int] = (192, 144),
    boxes: bool = True,
    fps: float = DEFAULT_FPS,
    max_bytes: int = 58_000,
) -> Path:
    """Write a PNG strip of ``n`` evenly spaced frames of a scene (truth boxes in green).

    Returns the path written. Tiles are ``tile`` (w, h) pixels each; the PNG uses a
    palette of at most 128 colours, fewer if needed to stay under ``max_bytes``.
    """
    spec = get_scene(name)
    world = World(spec, seed=seed)
    tiles = []
    sx, sy = tile[0] / world.size[0], tile[1] / world.size[1]
    for t in np.linspace(0.08, 0.92, n) * spec.duration:
        world.t = round(float(t) * fps) / fps  # on the frame grid of render_scene
        image, truth = world.render()
        im = cv2.resize(image, tile, interpolation=cv2.INTER_AREA)
        if boxes:
            for d in truth.divers:
                x, y, w, h = d.box
                cv2.rectangle(im, (int(x * sx), int(y * sy)),
                              (int((x + w) * sx), int((y + h) * sy)), (40, 230, 40), 1)
        cv2.putText(im, f"{world.t:4.1f}s", (4, tile[1] - 5), cv2.FONT_HERSHEY_PLAIN, 0.8,
                    (235, 235, 235), 1, cv2.LINE_AA)
        tiles.append(im)
    sheet = np.hstack(tiles)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for k in (128, 96, 64, 48, 32):
        data = _palette_png(sheet, k)
        if len(data) <= max_bytes:
            break
    path.write_bytes(data)
    return path


def _palette_png(img: np.ndarray, colours: int) -> bytes:
    """An 8-bit palette PNG of a BGR image, colours chosen by (seeded) k-means."""
    h, w = img.shape[:2]
    pix = img.reshape(-1, 3).astype(np.float32)
    cv2.setRNGSeed(12345)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 0.5)
    _, lab, cen = cv2.kmeans(pix, colours, None, crit, 1, cv2.KMEANS_PP_CENTERS)
    idx = lab.reshape(h, w).astype(np.uint8)
    pal = np.clip(np.round(cen), 0, 255).astype(np.uint8)[:, ::-1]  # BGR -> RGB
    raw = b"".join(b"\x00" + idx[y].tobytes() for y in range(h))

    def chunk(tag: bytes, body: bytes) -> bytes:
        crc = zlib.crc32(tag + body) & 0xFFFFFFFF
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", crc)

    return (b"\x89PNG\r\n\x1a\n"
            + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 3, 0, 0, 0))
            + chunk(b"PLTE", pal.tobytes())
            + chunk(b"IDAT", zlib.compress(raw, 9))
            + chunk(b"IEND", b""))


def make_default_bags(
    outdir: str | Path,
    *,
    names: Optional[list[str]] = None,
    overwrite: bool = True,
) -> dict[str, dict[str, int]]:
    """Render the committed bags into ``outdir/<name>/`` (deterministic).

    Returns the message counts per bag. See ``DEFAULT_BAGS`` for scenes, seeds,
    durations and JPEG qualities.
    """
    from ..bags import write_scene_bag  # late import: bags imports footage

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    out = {}
    for name in names or list(DEFAULT_BAGS):
        scene, seed, dur, q = DEFAULT_BAGS[name]
        frames = render_scene(scene, seed=seed, fps=DEFAULT_FPS, duration=dur)
        out[name] = write_scene_bag(outdir / name, frames, jpeg_quality=q, overwrite=overwrite)
    return out
