"""The one video reader.  Frames are streamed, never loaded whole.

Every problem with a video file (missing, unreadable, empty, a frame that will
not decode) raises :class:`db.errors.InputError` naming the file and saying
what to do.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from db.errors import InputError


@dataclass(frozen=True)
class VideoInfo:
    """What a video holds: ``frames`` (count), ``fps``, ``size_px`` (width, height)."""

    path: Path
    frames: int
    fps: float
    size_px: tuple[int, int]


def _open(path: Path) -> cv2.VideoCapture:
    if not path.is_file():
        raise InputError(f"video {path} is missing: record it again or remove the folder")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"video {path} cannot be opened (not a video, or damaged): re-export it as MP4")
    return cap


def probe_video(path: str | Path) -> VideoInfo:
    """Frame count, frame rate and size of a video, checking that it decodes."""
    path = Path(path)
    cap = _open(path)
    try:
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        ok, _ = cap.read()
        if not ok or frames <= 0 or w <= 0 or h <= 0:
            raise InputError(f"video {path} has no readable frames (empty or damaged): record it again")
        if not np.isfinite(fps) or fps <= 0:
            raise InputError(f"video {path} has no valid frame rate: re-export it with a fixed frame rate")
        return VideoInfo(path, frames, fps, (w, h))
    finally:
        cap.release()


def iter_frames(path: str | Path, gray: bool = True, start: int = 0) -> Iterator[np.ndarray]:
    """Yield the frames of a video in order from ``start``: (H, W) uint8 when
    ``gray`` else (H, W, 3) BGR uint8.  Streams: one frame in memory at a time."""
    path = Path(path)
    cap = _open(path)
    try:
        if start:
            cap.set(cv2.CAP_PROP_POS_FRAMES, start)
        while True:
            ok, frame = cap.read()
            if not ok:
                return
            yield cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if gray else frame
    finally:
        cap.release()


def read_frame(path: str | Path, index: int, gray: bool = True) -> np.ndarray:
    """One frame by index (seeks; for random access in the GUI)."""
    for frame in iter_frames(path, gray=gray, start=index):
        return frame
    raise InputError(f"video {path} has no frame {index}: the file may be truncated; record it again")
