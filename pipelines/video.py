"""The one video reader.  Frames are streamed, never loaded whole.

Every problem with a video file (missing, unreadable, empty, a frame that will
not decode) raises :class:`db.errors.InputError` naming the file and saying
what to do.

Opening a video and decoding its first frame costs several frames' decoding (~7 ms for a 640x480
MP4, against ~0.9 ms a frame after it).  A tracker probes a video and then streams it from frame 0,
so :func:`probe_video` keeps its capture, positioned after the first frame, and the next
:func:`iter_frames` of the same unchanged file from frame 0 takes it over: one open per video.  At
most ``PARKED_CAPTURES`` captures wait so (the oldest is released); the wait is keyed by the file's
path, size and modification time, so a file rewritten in between is opened afresh.
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from db.errors import InputError

#: Probed captures kept open for the stream that follows (one per view of a take, and a spare).
PARKED_CAPTURES = 4
#: (resolved path, size, mtime ns) -> (capture after its first frame, that frame BGR).
_parked: OrderedDict[tuple, tuple[cv2.VideoCapture, np.ndarray]] = OrderedDict()
_parked_lock = threading.Lock()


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
        ok, first = cap.read()
        if not ok or frames <= 0 or w <= 0 or h <= 0:
            raise InputError(f"video {path} has no readable frames (empty or damaged): record it again")
        if not np.isfinite(fps) or fps <= 0:
            raise InputError(f"video {path} has no valid frame rate: re-export it with a fixed frame rate")
        _park(path, cap, first)
        cap = None
        return VideoInfo(path, frames, fps, (w, h))
    finally:
        if cap is not None:
            cap.release()


def _key(path: Path) -> tuple | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (str(path.resolve()), st.st_size, st.st_mtime_ns)


def _park(path: Path, cap: cv2.VideoCapture, first: np.ndarray) -> None:
    key = _key(path)
    if key is None:
        cap.release()
        return
    with _parked_lock:
        old = _parked.pop(key, None)
        _parked[key] = (cap, first)
        while len(_parked) > PARKED_CAPTURES:
            _parked.popitem(last=False)[1][0].release()
    if old is not None:
        old[0].release()


def _take_parked(path: Path) -> tuple[cv2.VideoCapture, np.ndarray] | None:
    key = _key(path)
    with _parked_lock:
        return None if key is None else _parked.pop(key, None)


def iter_frames(path: str | Path, gray: bool = True, start: int = 0) -> Iterator[np.ndarray]:
    """Yield the frames of a video in order from ``start``: (H, W) uint8 when
    ``gray`` else (H, W, 3) BGR uint8.  Streams: one frame in memory at a time."""
    path = Path(path)
    parked = _take_parked(path) if start == 0 else None
    cap = _open(path) if parked is None else parked[0]
    try:
        if parked is not None:
            yield cv2.cvtColor(parked[1], cv2.COLOR_BGR2GRAY) if gray else parked[1]
        elif start:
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


def release_parked_captures() -> None:
    """Close the captures :func:`probe_video` keeps for a following stream (before deleting or
    rewriting the files on a system that locks open files)."""
    with _parked_lock:
        caps = [cap for cap, _ in _parked.values()]
        _parked.clear()
    for cap in caps:
        cap.release()
