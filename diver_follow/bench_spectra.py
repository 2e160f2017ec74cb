"""Benchmark of the directional Fourier detector: ``python -m diver_follow.bench_spectra``.

Feeds synthetic 768x576 frames (mono8, and bgr8 converted with cv2.cvtColor) at 10 and
30 fps stamps through ``DirectionalDetector.process`` on one thread and prints frames/s
and the per-stage split (conversion, reduction/blur/ego, signal gather, DFT, scoring).
The full benchmark (sizes, floor, scaling, peers, DDS latency) is ``diver-follow bench``
(``diver_follow/bench.py``).
"""

from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # "one core" (before numpy loads)

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from diver_follow.spectra import DetectorConfig, DirectionalDetector  # noqa: E402


def _frames(n: int, w: int = 768, h: int = 576, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    bg = cv2.resize(rng.standard_normal((h // 16, w // 16)).astype(np.float32), (w, h),
                    interpolation=cv2.INTER_CUBIC) * 20 + 100
    out = []
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    for i in range(n):
        t = i / 10.0
        cx, cy = w / 2 + 60 * np.sin(0.3 * t), h / 2
        m = np.clip(1.5 - ((xx - cx) / 80) ** 2 - ((yy - cy) / 30) ** 2, 0, 1)
        img = bg - 40 * (1 + 0.5 * np.sin(2 * np.pi * 1.5 * t)) * m
        img += rng.standard_normal((h, w)).astype(np.float32) * 2
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out


def bench(frames, fps: float, bgr: bool, cfg: DetectorConfig | None = None,
          warm: int = 40) -> dict[str, float]:
    det = DirectionalDetector(cfg or DetectorConfig())
    src = [cv2.cvtColor(f, cv2.COLOR_GRAY2BGR) for f in frames] if bgr else frames
    acc: dict[str, float] = {}
    n = 0
    t_all = 0.0
    for i, img in enumerate(src):
        t0 = time.perf_counter()
        lum = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if bgr else img
        t1 = time.perf_counter()
        r = det.process(lum, 100.0 + i / fps)
        t2 = time.perf_counter()
        if i < warm or r is None:
            continue
        n += 1
        t_all += t2 - t0
        acc["bgr->gray"] = acc.get("bgr->gray", 0.0) + (t1 - t0)
        for k, v in det.timing.items():
            if k != "total":
                acc[k] = acc.get(k, 0.0) + v
    out = {k: v / n * 1e3 for k, v in acc.items()}
    out["total_ms"] = t_all / n * 1e3
    out["fps"] = n / t_all
    out["K"] = float(det.operators()["direction"].size)
    return out


def main(argv: list[str] | None = None) -> int:
    cv2.setNumThreads(1)
    n = 240
    frames = _frames(n)
    print(f"diver_follow.spectra benchmark: 768x576, {n} frames, 1 thread, defaults")
    for fps in (10.0, 30.0):
        for bgr in (False, True):
            r = bench(frames, fps, bgr)
            stages = ", ".join(f"{k} {v:.3f} ms" for k, v in r.items()
                               if k not in ("total_ms", "fps", "K"))
            print(f"  {'bgr8' if bgr else 'mono8'} @ {fps:g} fps stamps: {r['fps']:.0f} frames/s "
                  f"({r['total_ms']:.3f} ms/frame, K={int(r['K'])}): {stages}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
