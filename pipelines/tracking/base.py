"""The common interface of the 2D marker trackers: the :class:`TrackRequest` and :class:`Track2D`
records, the status codes, the :class:`Tracker` protocol, and the frame streaming every tracker shares
(forward from a start frame, or backward for a re-track from an operator's fix).

Frame ranges follow Python's ``range(start_frame, stop_frame, direction)``: ``stop_frame`` is not
tracked; ``None`` means to the end of the video (forward) or down to frame 0 (backward).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import IntEnum
from itertools import islice
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from db.errors import InputError
from db.progress import Progress, silent
from pipelines.capture.video import iter_frames, probe_video, stream_video
from pipelines.detection.working_scale import WorkingScale
from pipelines.runtime.read_ahead import ReadAhead, read_ahead

#: Frames decoded per seek when tracking backward (memory: this many frames at once, not the video).
BACKWARD_CHUNK_FRAMES = 32
#: A forward run keeps at most this many bytes of its working-size frames for the backward runs of its
#: fill (:class:`KeptFrames`; a 70-frame unit at 1280x720 is 65 MB); past it they decode again.
KEPT_FRAMES_MAX_BYTES = 256 * 2**20
#: Decoder threads of a forward run, which decodes in its own thread beside the tracking steps
#: (:func:`stream_frames`): one, so that decoding keeps to the core the steps leave (OpenCV's default,
#: one per core, races the steps for theirs: docs/benchmarks.md).
FORWARD_DECODER_THREADS = 1
#: A forward run's decoding thread shrinks a frame to the working height itself when at least this
#: many frames already wait (:meth:`pipelines.runtime.read_ahead.ReadAhead.finish_when_ahead`); the
#: tracker's thread shrinks the others, so that the two threads share the shrink as their pace allows
#: (on HD frames it costs about what a step does: docs/benchmarks.md).
SHRINK_WHEN_AHEAD_FRAMES = 2


class TrackStatus(IntEnum):
    """Per marker, per frame: how its position was obtained (``Track2D.status`` codes)."""

    NONE = 0  # not tracked: no start position was given, or the frame is outside the tracked range
    SEED = 1  # the given start position (start frame)
    TRACKED = 2  # followed from the previous frame
    REACQUIRED = 3  # found again near its prediction after being occluded, lost or in conflict
    OCCLUDED = 4  # no marker-like blob at the prediction (hidden); uv is NaN
    LOST = 5  # the match was rejected (poor fit, left the image); uv is NaN
    CONFLICT = 6  # another track claimed the same blob and matched it better; uv is NaN


#: Statuses whose uv is a measurement.
SEEN_STATUSES = (TrackStatus.SEED, TrackStatus.TRACKED, TrackStatus.REACQUIRED)


@dataclass
class Track2D:
    """2D tracks of K markers in one video over F consecutive frames ``first_frame .. first_frame+F-1``
    (always in increasing frame order, whatever the tracking direction).

    - ``uv_px (F, K, 2)``: marker centre, pixels (OpenCV convention, pixel centres at integers);
      NaN where the marker was not seen.
    - ``confidence (F, K)`` in [0, 1]: 0 where not seen.
    - ``status (F, K)`` uint8 :class:`TrackStatus` codes.
    - ``settings``: JSON-able tracker name and options, for provenance.
    """

    uv_px: np.ndarray
    confidence: np.ndarray
    status: np.ndarray
    first_frame: int = 0
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def frames(self) -> np.ndarray:
        """(F,) absolute frame indices."""
        return np.arange(self.first_frame, self.first_frame + self.uv_px.shape[0])

    @property
    def seen(self) -> np.ndarray:
        """(F, K) bool: the uv is a measurement."""
        return np.isin(self.status, [int(s) for s in SEEN_STATUSES])

    @classmethod
    def empty(cls, frames: int, markers: int, first_frame: int = 0,
              settings: dict[str, Any] | None = None) -> Track2D:
        """All NaN, confidence 0, status NONE."""
        return cls(np.full((frames, markers, 2), np.nan), np.zeros((frames, markers)),
                   np.zeros((frames, markers), np.uint8), first_frame, dict(settings or {}))


@dataclass(frozen=True)
class TrackRequest:
    """What one tracking run of one video is asked to do.

    - ``start_uv_px (K, 2)``: the markers' start positions, video px (NaN = no start for that marker).
    - ``start_frame``, ``direction`` (+1 forward, -1 backward) and ``stop_frame`` (exclusive; None =
      the video's end, or frame 0 backward): the frames, as ``range(start_frame, stop_frame,
      direction)``.
    - ``guide_groups (K,) int``: which markers may carry an unseen one's prediction
      (:mod:`pipelines.tracking.guides`; None = any).
    - ``expected_uv_px (K, 2)``: where a marker without a start is expected on the start frame (NaN =
      nowhere; None = none); a tracker may look for it there as it moves and report it once found.
    - ``work_height_px``: track on frames shrunk to that many lines when the video is taller
      (:mod:`pipelines.detection.working_scale`; positions in and out stay in the video's own pixels;
      None = as recorded).
    - ``kept_frames``: frames of this video at this working size that a run adds to as it decodes and
      takes instead of decoding again (:class:`KeptFrames`; None = decode every run).
    """

    start_uv_px: np.ndarray
    start_frame: int = 0
    direction: int = 1
    stop_frame: int | None = None
    guide_groups: np.ndarray | None = None
    expected_uv_px: np.ndarray | None = None
    work_height_px: int | None = None
    kept_frames: KeptFrames | None = None


class KeptFrames:
    """Working-size gray frames of one video, by frame index, that a forward run decoded, for the
    backward runs of its fill (:mod:`pipelines.tracking.backfill`): on a unit they visit most frames
    again, and decoding and shrinking them a second time cost a quarter of a build.  The pixels are the
    ones decoding would give.  Keeps frames up to ``max_bytes``."""

    def __init__(self, max_bytes: int = KEPT_FRAMES_MAX_BYTES):
        self.max_bytes = int(max_bytes)
        self._frames: dict[int, np.ndarray] = {}
        self._bytes = 0

    def keep(self, index: int, gray: np.ndarray) -> None:
        """Keep frame ``index`` (not copied: decoded frames are never written to) while there is room."""
        if index not in self._frames and self._bytes + gray.nbytes <= self.max_bytes:
            self._frames[index] = gray
            self._bytes += gray.nbytes

    def span(self, lo: int, hi: int, shape: tuple[int, ...] | None) -> list[np.ndarray] | None:
        """Frames ``lo`` .. ``hi`` (inclusive) when every one is kept (at ``shape``, when given), else None."""
        out = [self._frames.get(i) for i in range(lo, hi + 1)]
        if any(f is None or (shape is not None and f.shape != tuple(shape)) for f in out):
            return None
        return out


class Tracker(Protocol):
    """A 2D marker tracker: follows K markers through one video from given start positions."""

    name: str

    def track(self, video_path: str | Path, request: TrackRequest, progress: Progress = silent) -> Track2D:
        """Track the markers of ``request`` through ``video_path`` (progress reported as
        ``progress(stage, frames done, frames)``)."""
        ...


@dataclass(frozen=True)
class FrameRange:
    """The frames one tracking run visits, in visiting order: ``range(start, stop, direction)``."""

    start: int
    stop: int
    direction: int

    @property
    def indices(self) -> range:
        return range(self.start, self.stop, self.direction)

    @property
    def first_frame(self) -> int:
        return min(self.start, self.stop - self.direction)

    def __len__(self) -> int:
        return len(self.indices)


def outside_frame(uv_px: np.ndarray, size_px: tuple[int, int]) -> np.ndarray:
    """(K,) bool: the finite positions ``uv_px (K, 2)`` that lie outside a ``size_px = (w, h)`` frame
    (pixel centres 0 .. w-1, 0 .. h-1); NaN rows are not outside."""
    uv = np.asarray(uv_px, float)
    w, h = size_px
    ok = np.isfinite(uv).all(axis=1)
    return ok & ((uv[:, 0] < 0) | (uv[:, 0] > w - 1) | (uv[:, 1] < 0) | (uv[:, 1] > h - 1))


def check_request(video_path: str | Path, request: TrackRequest) -> tuple[np.ndarray, FrameRange]:
    """Validate a ``track`` call; returns ``request.start_uv_px`` as (K, 2) float64 and the frame range.
    Raises :class:`InputError` for a bad request."""
    info = probe_video(video_path)
    start_frame, direction, stop_frame = request.start_frame, request.direction, request.stop_frame
    uv = np.asarray(request.start_uv_px, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2 or uv.shape[0] == 0:
        raise InputError(f"start positions have shape {uv.shape}; give one (u, v) pixel pair per marker, (K, 2)")
    if direction not in (1, -1):
        raise InputError(f"tracking direction {direction!r} is not +1 or -1: use 1 (forward) or -1 (backward)")
    if not 0 <= start_frame < info.frames:
        raise InputError(f"start frame {start_frame} is outside video {info.path} (frames 0..{info.frames - 1}): "
                         "pick a frame inside the video")
    stop = (info.frames if direction > 0 else -1) if stop_frame is None else int(stop_frame)
    stop = min(max(stop, -1), info.frames)
    if (stop - start_frame) * direction <= 0:
        raise InputError(f"stop frame {stop_frame} lies before start frame {start_frame} in direction {direction}: "
                         "nothing to track; swap them or change the direction")
    outside = outside_frame(uv, info.size_px)
    if outside.any():
        k = int(np.flatnonzero(outside)[0])
        w, h = info.size_px
        raise InputError(f"start position of marker {k} ({uv[k, 0]:.1f}, {uv[k, 1]:.1f}) px is outside the "
                         f"{w}x{h} frame: fix the start positions")
    return uv, FrameRange(int(start_frame), stop, direction)


def in_video_pixels(track: Track2D, scale: WorkingScale) -> Track2D:
    """``track``, made on working frames (``scale``), in the video's own pixels (in place): positions
    and the measured marker diameter converted, the working size recorded in ``settings["work_px"]``."""
    if scale.identity:
        return track
    track.uv_px[...] = scale.to_full(track.uv_px)
    if track.settings.get("marker_diameter_px") is not None:
        track.settings["marker_diameter_px"] = float(track.settings["marker_diameter_px"]) * scale.length_factor
    track.settings["work_px"] = list(scale.work_px)
    return track


@dataclass
class ForwardFrames:
    """A forward run's frames from its start: the ``first`` gray frame (None: the video has none) and
    the ``rest``, already decoding in a background thread (:mod:`pipelines.runtime.read_ahead`)."""

    first: np.ndarray | None
    rest: Iterator[np.ndarray]

    def close(self) -> None:
        """Stop the decoding (after the frame in hand) and release the capture."""
        close = getattr(self.rest, "close", None)
        if close is not None:
            close()


def open_forward(video_path: str | Path, start_frame: int, direction: int) -> ForwardFrames | None:
    """For a run forward from frame 0, the video's gray frames from the one open that also probes it
    (:func:`pipelines.capture.video.stream_video`: :func:`check_request` then finds the probe remembered), for
    :func:`stream_frames`; None for any other run.  Call it before :func:`check_request`: the frames
    after the first start decoding now, while the run checks its request and sets itself up (an error
    in the stream is still raised where the stream breaks)."""
    if start_frame == 0 and direction == 1:
        frames = stream_video(video_path, decoder_threads=FORWARD_DECODER_THREADS)[1]
        return _ahead(frames)
    return None


def _ahead(frames: Iterator[np.ndarray]) -> ForwardFrames:
    """The first of ``frames`` here, the rest decoded by a background thread from now on."""
    try:
        first = next(frames, None)
    except BaseException:
        frames.close()
        raise
    if first is None:
        frames.close()
        return ForwardFrames(None, iter(()))
    return ForwardFrames(first, read_ahead(frames))


def stream_frames(video_path: str | Path, frames: FrameRange, scale: WorkingScale | None = None,
                  source: ForwardFrames | None = None,
                  kept: KeptFrames | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(frame index, gray (H, W) uint8)`` in visiting order, at the working size of ``scale``
    (None: as recorded).  Forward streams from ``source`` when given (the video's frames from
    ``frames.start``: :func:`open_forward`), decoded by a background thread a few frames ahead
    (:mod:`pipelines.runtime.read_ahead`); a frame is shrunk by that thread when it is at least
    :data:`SHRINK_WHEN_AHEAD_FRAMES` frames ahead, here otherwise, so the two threads share the
    shrink as their pace allows (at 1920x1080 it costs about what decoding does: done by one thread
    only, it sets that thread's pace).  The same frames either way; a run that stops early may have
    had a few frames beyond its end shrunk for nothing.  Backward decodes chunks of
    :data:`BACKWARD_CHUNK_FRAMES` frames and yields them reversed, or takes them from ``kept`` when it
    holds all of a chunk; forward adds every frame it yields to ``kept``."""
    shrink = (lambda g: g) if scale is None else scale.frame
    idx = frames.indices
    if frames.direction > 0:
        if source is None:
            source = _ahead(iter_frames(video_path, start=idx[0], decoder_threads=FORWARD_DECODER_THREADS))
        if scale is not None and not scale.identity and isinstance(source.rest, ReadAhead):
            # the decoding thread shrinks the frames it is ahead with (the two threads balance)
            source.rest.finish_when_ahead(scale.frame, SHRINK_WHEN_AHEAD_FRAMES)
        work_shape = None if scale is None else scale.work_px[::-1]
        try:
            if source.first is None:
                return
            gray = shrink(source.first)
            if kept is not None:
                kept.keep(idx[0], gray)
            yield idx[0], gray
            for i, gray in enumerate(islice(source.rest, len(idx) - 1), 1):
                gray = gray if gray.shape == work_shape else shrink(gray)
                if kept is not None:
                    kept.keep(idx[0] + i, gray)
                yield idx[0] + i, gray
        finally:
            source.close()  # a run that stops early stops the decoding and lets the capture go now
        return
    hi = idx[0]
    lo_end = idx[-1]
    while hi >= lo_end:
        lo = max(hi - BACKWARD_CHUNK_FRAMES + 1, lo_end)
        chunk = None if kept is None else kept.span(lo, hi, None if scale is None else scale.work_px[::-1])
        if chunk is None:
            chunk = [shrink(g) for g in islice(iter_frames(video_path, start=lo), hi - lo + 1)]
        if len(chunk) != hi - lo + 1:
            raise InputError(f"video {video_path} ends before frame {hi}: the file may be truncated; record it again")
        for i in range(len(chunk) - 1, -1, -1):
            yield lo + i, chunk[i]
        hi = lo - 1
