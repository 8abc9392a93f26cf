"""OpenCV pyramidal Lucas-Kanade behind the :class:`~pipelines.tracking.base.Tracker` interface, for
comparison with the SSD tracker.

Each frame: ``cv2.calcOpticalFlowPyrLK`` forward (t -> t+1), then backward from the result
(t+1 -> t).  The forward-backward error ``fb`` (distance between the start and the back-tracked point,
px) measures reliability: confidence ``1 - fb / MAX_FB_ERROR_PX``; above ``MAX_FB_ERROR_PX``, or when
OpenCV reports failure, the marker is LOST (NaN) and stays lost (no re-acquisition: that is the SSD
tracker's job).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from db.errors import InputError
from db.progress import PROGRESS_EVERY, Progress, silent
from pipelines.detection.working_scale import WorkingScale
from pipelines.tracking.base import (
    Track2D,
    TrackRequest,
    TrackStatus,
    check_request,
    in_video_pixels,
    open_forward,
    stream_frames,
)

#: Default LK window, px (square) and pyramid levels above the full resolution.
DEFAULT_WIN_PX = 15
DEFAULT_LEVELS = 2
#: Forward-backward error above which a point is LOST, px.
MAX_FB_ERROR_PX = 0.5
#: LK iteration stop: this many iterations or a step below this many px.
LK_MAX_ITERATIONS = 30
LK_EPSILON_PX = 0.003


class LKTracker:
    """Pyramidal Lucas-Kanade (``win_px`` square window, ``levels`` pyramid levels) with a
    forward-backward check."""

    name = "lk"

    def __init__(self, win_px: int = DEFAULT_WIN_PX, levels: int = DEFAULT_LEVELS,
                 max_fb_error_px: float = MAX_FB_ERROR_PX):
        if int(win_px) < 3 or int(levels) < 0:
            raise InputError(f"LK window {win_px} px / levels {levels}: use a window >= 3 px and levels >= 0")
        self.win_px = int(win_px)
        self.levels = int(levels)
        self.max_fb_error_px = float(max_fb_error_px)

    @property
    def settings(self) -> dict[str, Any]:
        return dict(tracker=self.name, win_px=self.win_px, levels=self.levels,
                    max_fb_error_px=self.max_fb_error_px)

    def _flow(self, a: np.ndarray, b: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, LK_MAX_ITERATIONS, LK_EPSILON_PX)
        out, ok, _ = cv2.calcOpticalFlowPyrLK(a, b, pts.reshape(-1, 1, 2).astype(np.float32), None,
                                              winSize=(self.win_px, self.win_px), maxLevel=self.levels,
                                              criteria=crit)
        return out.reshape(-1, 2).astype(np.float64), ok.reshape(-1).astype(bool)

    def track(self, video_path: str | Path, request: TrackRequest, progress: Progress = silent) -> Track2D:
        """Same contract as :meth:`pipelines.tracking.ssd.SSDTracker.track` (the request's
        ``guide_groups`` and ``expected_uv_px`` are unused: LK does not predict unseen markers)."""
        # probed and streamed with one open
        source = open_forward(video_path, request.start_frame, request.direction)
        uv, frames = check_request(video_path, request)
        scale = WorkingScale.of_video(video_path, request.work_height_px)
        uv = scale.to_work(uv)
        out = Track2D.empty(len(frames), len(uv), frames.first_frame, self.settings)
        seeded = np.isfinite(uv).all(axis=1)
        status = np.where(seeded, TrackStatus.SEED, TrackStatus.NONE).astype(np.uint8)
        conf = seeded.astype(np.float64)
        prev = None
        stage = f"tracking {Path(video_path).name}"
        # the stream stays a temporary of the loop: a cancelled run drops it, which stops its decoding
        for done, (index, gray) in enumerate(
                stream_frames(video_path, frames, scale, source, request.kept_frames), start=1):
            if prev is not None:
                alive = np.flatnonzero(np.isfinite(uv).all(axis=1))
                new_uv = np.full_like(uv, np.nan)
                conf = np.zeros(len(uv))
                status = status.copy()
                if len(alive):
                    fwd, ok_f = self._flow(prev, gray, uv[alive])
                    back, ok_b = self._flow(gray, prev, fwd)
                    fb = np.linalg.norm(back - uv[alive], axis=1)
                    h, w = gray.shape
                    inside = (fwd[:, 0] >= 0) & (fwd[:, 0] <= w - 1) & (fwd[:, 1] >= 0) & (fwd[:, 1] <= h - 1)
                    good = ok_f & ok_b & inside & (fb <= self.max_fb_error_px)
                    new_uv[alive[good]] = fwd[good]
                    conf[alive[good]] = np.clip(1.0 - fb[good] / self.max_fb_error_px, 0.0, 1.0)
                    status[alive] = np.where(good, TrackStatus.TRACKED, TrackStatus.LOST)
                uv = new_uv
            row = index - frames.first_frame
            out.uv_px[row], out.confidence[row], out.status[row] = uv, conf, status
            prev = gray
            if done % PROGRESS_EVERY == 0 or done == len(frames):
                progress(stage, done, len(frames))
        return in_video_pixels(out, scale)
