"""Frame sources for the offline tools: a rosbag2 folder, a video file, a folder of images.

Every source yields ``(index, stamp_seconds, frame)``: a video or an image folder gives BGR
uint8 frames, a bag its frames as ``image.decode_frame`` decodes them; ``image.luminance``
turns any of them into the detector's input. Errors are ``SourceError`` with a message a
user can act on (never a traceback).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from diver_follow.bags import BagError, iter_images, read_truth
from diver_follow.tools.evaluate import EvalError, read_ground_truth

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")
VIDEO_EXTS = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg")


class SourceError(RuntimeError):
    """A source cannot be read; the message says which and why."""


@dataclass
class Source:
    """Footage to read frames from: its path, kind (bag, video, images), nominal fps and
    the bag's camera topic."""
    path: Path
    kind: str              # "bag" | "video" | "images"
    fps: float | None      # nominal rate where the source has one
    topic: str | None = None

    def frames(self) -> Iterator[tuple[int, float, np.ndarray]]:
        if self.kind == "bag":
            return self._bag_frames()
        if self.kind == "video":
            return self._video_frames()
        return self._image_frames()

    def _bag_frames(self):
        try:
            for i, (stamp, img, _enc) in enumerate(iter_images(self.path, self.topic)):
                yield i, float(stamp), img
        except BagError as exc:
            raise SourceError(str(exc)) from None

    def _video_frames(self):
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise SourceError(f"{self.path}: OpenCV cannot open this video")
        fps = self.fps or cap.get(cv2.CAP_PROP_FPS) or 0.0
        if not fps or fps <= 0 or not np.isfinite(fps):
            cap.release()
            raise SourceError(f"{self.path}: the video has no frame rate; pass --fps")
        listed = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        i = 0
        try:
            while True:
                ok, frame = cap.read()
                if not ok:
                    break
                yield i, i / fps, frame
                i += 1
        finally:
            cap.release()
        if i == 0:
            raise SourceError(f"{self.path}: no frame could be decoded")
        if listed - i >= 2:   # (containers may count one frame more than they hold)
            print(f"warning: {self.path}: {i} of the {listed} frames the container lists "
                  f"could be decoded (truncated or damaged?); the run ends at frame {i - 1}",
                  file=sys.stderr)

    def _image_frames(self):
        files = sorted(p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_EXTS)
        if not files:
            raise SourceError(f"{self.path}: no images ({', '.join(IMAGE_EXTS)}) in this folder")
        if not self.fps:
            raise SourceError(f"{self.path}: a folder of images has no frame rate; pass --fps")
        for i, f in enumerate(files):
            img = cv2.imread(str(f), cv2.IMREAD_COLOR)
            if img is None:
                raise SourceError(f"{f}: not a readable image")
            yield i, i / self.fps, img


def open_source(path: str | Path, fps: float | None = None, topic: str | None = None) -> Source:
    """The ``Source`` at ``path`` (a rosbag2 folder, a video file or an image folder);
    ``fps`` (Hz) stamps frames without a rate of their own. SourceError if unusable."""
    p = Path(path)
    if not p.exists():
        raise SourceError(f"{p}: no such file or folder")
    if fps is not None and not (fps > 0 and np.isfinite(fps)):
        raise SourceError(f"--fps must be a positive number, got {fps}")
    if p.is_file() and p.stat().st_size == 0:
        raise SourceError(f"{p}: empty file (0 bytes)")
    if p.is_dir():
        if (p / "metadata.yaml").is_file() or any(p.glob("*.mcap")) or any(p.glob("*.db3")):
            return Source(p, "bag", fps, topic)
        return Source(p, "images", fps)
    if p.suffix.lower() == ".mcap":
        return Source(p, "bag", fps, topic)
    if p.suffix.lower() in VIDEO_EXTS:
        return Source(p, "video", fps)
    raise SourceError(f"{p}: not a rosbag2 folder, a video ({', '.join(VIDEO_EXTS)}) or a "
                      "folder of images")


# where the truth of footage is looked for: in an image folder, and beside a video
# (``<name>.gt.csv`` as ``diver-follow synth`` writes it, first)
GT_NAMES = ("ground_truth.csv", "gt.txt", "gt/gt.txt")


def truth_candidates(src: Source) -> list[Path]:
    """The files that may hold the ground truth of a video or an image folder, in the
    order they are tried (a bag carries its own: empty list)."""
    if src.kind == "images":
        return [src.path / n for n in GT_NAMES]
    if src.kind == "video":
        return [src.path.with_suffix(".gt.csv")] + [src.path.parent / n for n in GT_NAMES]
    return []


def truth_file(src: Source) -> Path | None:
    """The first of ``truth_candidates(src)`` that exists, else None."""
    return next((p for p in truth_candidates(src) if p.is_file()), None)


def truth_boxes(src: Source) -> dict | None:
    """Ground-truth boxes of a source as ``{("frame", index) or ("stamp", us): [(x, y, w,
    h), ...]}`` (a bag by header stamp in whole microseconds, other footage by frame
    index), or None when the source has no truth."""
    if src.kind == "bag":
        try:
            frames = read_truth(src.path)
        except BagError:
            return None
        return {("stamp", int(round(f.stamp * 1e6))): [tuple(d.box) for d in f.truth.divers]
                for f in frames}
    path = truth_file(src)
    if path is None:
        return None
    try:
        gt = read_ground_truth(path)
    except EvalError:
        return None
    return {("frame", i): list(g.boxes) for i, g in gt.items()}


def boxes_for(truth: dict | None, index: int, stamp: float) -> list | None:
    """The true boxes of one frame from ``truth_boxes`` (None: no truth for it)."""
    if not truth:
        return None
    got = truth.get(("frame", index))
    return got if got is not None else truth.get(("stamp", int(round(stamp * 1e6))))
