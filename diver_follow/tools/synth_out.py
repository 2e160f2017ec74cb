"""``diver-follow synth --out``: write a SYNTHETIC scene as a bag, a video or images,
always with its ground truth (in the bag's /ground_truth topic, or a CSV beside)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2

from diver_follow.bags import write_scene_bag
from diver_follow.footage import Frame, get_scene, render_scene, write_truth_csv


def write_synth(scene: str, seed: int, fps: float, duration, out, images: bool = False) -> int:
    """Render ``scene`` (``seed``, ``fps`` Hz, ``duration`` s or the scene's own) to ``out``:
    a bag folder (truth on /ground_truth), an .mp4/.avi (truth in ``<out>.gt.csv``) or,
    with ``images``, PNG frames plus ``ground_truth.csv``. Returns the frame count."""
    get_scene(scene)  # a clear error for an unknown scene name, before any work
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"--fps must be a positive number, got {fps}")
    if duration is not None and not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"--duration must be a positive number of seconds, got {duration}")
    out = Path(out)
    if not images and out.suffix and out.suffix.lower() not in (".mp4", ".avi"):
        raise ValueError(f"{out}: synth writes .mp4 or .avi videos, PNG frames (--images) "
                         f"or a bag folder (a name without a suffix), not {out.suffix!r}")
    frames = render_scene(scene, seed=seed, fps=fps, duration=duration)
    if images:
        out.mkdir(parents=True, exist_ok=True)
        kept = []
        for f in frames:
            cv2.imwrite(str(out / f"frame_{f.index:05d}.png"), f.image)
            kept.append(Frame(f.index, f.stamp, None, f.truth))  # truth only, no pixels
        write_truth_csv(out / "ground_truth.csv", kept)
        return len(kept)
    if out.suffix.lower() in (".mp4", ".avi"):
        out.parent.mkdir(parents=True, exist_ok=True)
        writer, kept = None, []
        for f in frames:
            if writer is None:
                h, w = f.image.shape[:2]
                fourcc = cv2.VideoWriter_fourcc(*("mp4v" if out.suffix == ".mp4" else "MJPG"))
                writer = cv2.VideoWriter(str(out), fourcc, float(fps), (w, h))
                if not writer.isOpened():
                    raise OSError(f"{out}: OpenCV cannot write this video")
            writer.write(f.image)
            kept.append(Frame(f.index, f.stamp, None, f.truth))  # truth only, no pixels
        if writer is None:
            raise ValueError(f"{out}: no frames to write (scene {scene!r}, {duration} s)")
        writer.release()
        write_truth_csv(out.with_suffix(".gt.csv"), kept)
        return len(kept)
    counts = write_scene_bag(out, frames, scene=scene, seed=seed)
    return max(counts.values()) if counts else 0
