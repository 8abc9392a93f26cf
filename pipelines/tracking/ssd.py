"""SSD block-matching marker tracker: the paper's eq. 1 and our production upgrades.

Eq. 1 (NOTES.md section 2): the template is the ``m x m`` mask around the marker in frame t; its new
position in frame t+1 is the integer offset within the search block ``-b/2 .. b/2`` that minimizes the
sum of squared differences.  ``mode="paper"`` does exactly that (integer pixels, previous-frame
template, no other checks).  ``mode="production"`` (default) adds, each behind its own option:

- ``predict``: the search block is centred on a prediction: pyramidal Lucas-Kanade flow with a window
  much larger than a marker (it sees the lip contour), constant velocity where that fails; a motion
  prior favours the nearer of two similar blobs; with drift control, a marker whose anchor template
  aligns right at the constant-velocity guess (small shift, low residual) skips the flow and the
  block search, and one that aligns at the flow's prediction skips the block search;
- ``subpixel``: sub-pixel positions and templates, a Gaussian weight on the marker in the SSD, a
  parabola through the SSD minimum, then Gauss-Newton alignment of a template (translation, gain and
  offset);
- ``drift_control``: the block match is refined against the marker's first-frame (anchor) template,
  and that is kept when it lands within ``DRIFT_AGREE_PX`` of the block match with a good residual, so
  errors do not accumulate frame to frame; otherwise the previous-frame template is used;
- ``recentre`` (off by default): an isolated marker is finally moved onto the centroid of its darkness
  (ring background minus the image).  It helps where the skin does not move with the marker (the blob
  test videos: median 0.09 -> 0.05 px) and hurts on the rendered face, where shading and lip edges
  bias the centroid (0.098 -> 0.111 px); see docs/tracking.md;
- ``occlusion``: a match whose darkness has faded (OCCLUDED), whose residual is too high or whose
  surroundings are dark (an edge: LOST) is NaN; while unseen the marker's prediction follows its
  neighbours' motion, and it is re-acquired when a marker-like blob matching its anchor reappears
  near the prediction and is clearly its own;
- ``identity_check``: two tracks never sit on the same blob (:mod:`pipelines.tracking.identity`);
- ``redetect`` (with ``occlusion``): a lost marker that no template matches any more (an inner-lip
  disc once the lips part) is found again as a detected blob near its prediction, clearly its own
  (:mod:`pipelines.tracking.redetect`), and that blob's look becomes its new anchor.

Confidence per marker per frame, in [0, 1] (the stages' ``confidence``; the thresholds live in
:mod:`pipelines.tracking.ssd_thresholds`): ``(1 - (residual / MAX_RESIDUAL)^2) * contrast term``,
where the residual is the normalized template residual (``sqrt(2 (1 - NCC))``) and the contrast term
rises from 0 at ``MIN_CONTRAST_RATIO`` to 1 at ``FULL_CONTRAST_RATIO`` of the seed's darkness; times
``FALLBACK_CONFIDENCE`` when drift control could not confirm the match.  Paper mode: ``1 - residual /
MAX_RESIDUAL`` to the previous frame, for information only (eq. 1 never rejects a match).

One run's state and its step (predict, follow, identity, recover, carry): :mod:`pipelines.tracking.ssd_step`.
The step's arithmetic runs on one of two backends (:mod:`pipelines.tracking.backends`): the compiled
kernels (default) or their numpy and OpenCV twins (``backend="reference"``: the same tracks, many times
slower).  See docs/tracking.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from db.errors import InputError
from db.progress import PROGRESS_EVERY, Progress, silent
from pipelines.detection.working_scale import WorkingScale
from pipelines.runtime import cv_threads
from pipelines.tracking.backends import BACKENDS, stages
from pipelines.tracking.base import (
    FrameRange,
    Track2D,
    TrackRequest,
    check_request,
    in_video_pixels,
    open_forward,
    stream_frames,
)
from pipelines.tracking.guides import check_guide_groups
from pipelines.tracking.ssd_step import seed, start_run, step

#: eq. 1, m: mask width, px (the paper gives no value; ours: a ~6 px marker and a ring of skin).
DEFAULT_MASK_PX = 11
#: eq. 1, b: search block, px; offsets -b/2 .. b/2 (the paper gives no value; ours: +-8 px per frame).
DEFAULT_SEARCH_PX = 16
_PRESETS = {
    "paper": dict(subpixel=False, drift_control=False, recentre=False, predict=False, occlusion=False,
                  identity_check=False, redetect=False),
    "production": dict(subpixel=True, drift_control=True, recentre=False, predict=True, occlusion=True,
                       identity_check=True, redetect=True),
}


def check_expected(expected_uv_px: np.ndarray | None, uv0: np.ndarray) -> np.ndarray | None:
    """``expected_uv_px`` as (K, 2) float, NaN where the marker has a start; InputError for a bad shape."""
    if expected_uv_px is None:
        return None
    e = np.asarray(expected_uv_px, dtype=np.float64)
    if e.shape != uv0.shape:
        raise InputError(f"expected positions have shape {e.shape}, the start positions {uv0.shape}: "
                         "give one (u, v) pair (or NaN) per marker")
    return np.where(np.isfinite(uv0).all(axis=1)[:, None], np.nan, e)


def check_complete(frames: FrameRange, video_path: str | Path, done: int) -> None:
    """InputError when not even the start frame could be decoded."""
    if done == 0:
        raise InputError(f"video {video_path} has no frame {frames.start}: it may be truncated; record it again")


class SSDTracker:
    """Block-matching tracker (eq. 1).  ``mode`` sets the defaults of the seven options (``switches``:
    ``subpixel``, ``drift_control``, ``recentre``, ``predict``, ``occlusion``, ``identity_check``,
    ``redetect``, each True or False); an option given explicitly overrides its preset.
    ``marker_diameter_px=None`` measures it on the start frame.  ``backend``: the step's arithmetic,
    ``"compiled"`` or ``"reference"`` (:mod:`pipelines.tracking.backends`)."""

    name = "ssd"

    def __init__(self, mode: str = "production", mask_px: int = DEFAULT_MASK_PX,
                 search_px: int = DEFAULT_SEARCH_PX, marker_diameter_px: float | None = None,
                 backend: str = BACKENDS[0], **switches: bool):
        if mode not in _PRESETS:
            raise InputError(f"unknown SSD tracker mode {mode!r}: use 'paper' or 'production'")
        if int(mask_px) < 3 or int(search_px) < 2:
            raise InputError(f"mask {mask_px} px / search {search_px} px too small: use mask >= 3, search >= 2")
        unknown = sorted(set(switches) - set(_PRESETS[mode]))
        if unknown:
            raise InputError(f"unknown SSD tracker option {unknown[0]!r}: use any of {', '.join(_PRESETS[mode])}")
        stages(backend)  # an unknown backend is bad input here, not on the first frame
        opts = dict(_PRESETS[mode])
        opts.update({k: bool(v) for k, v in switches.items() if v is not None})
        self.mode = mode
        self.mask_px = int(mask_px)
        self.search_px = int(search_px)
        self.options = opts
        self.marker_diameter_px = marker_diameter_px
        self.backend = backend

    @property
    def settings(self) -> dict[str, Any]:
        """JSON-able options, for provenance."""
        return dict(tracker=self.name, mode=self.mode, mask_px=self.mask_px, search_px=self.search_px,
                    marker_diameter_px=self.marker_diameter_px, backend=self.backend, **self.options)

    def track(self, video_path: str | Path, request: TrackRequest, progress: Progress = silent) -> Track2D:
        """Track ``request.start_uv_px (K, 2)`` (NaN = no start) from its start frame in its direction up
        to its stop frame (:class:`~pipelines.tracking.base.TrackRequest`).  With ``guide_groups (K,)``
        (:mod:`pipelines.tracking.guides`, e.g. ``lip_guide_groups(names)``) an unseen marker's
        prediction follows seen markers of its own group only (None = any neighbour).
        ``expected_uv_px (K, 2)``: where a marker without a start is expected on the start frame (NaN =
        nowhere; labeling pass 2's template, for a marker it could not name in this view): it starts
        OCCLUDED there, its prediction moves with its guides, and re-detection (``redetect``) reports it
        once a marker-like blob shows there (the blob's look becomes its template).
        ``work_height_px``: track on frames shrunk to that many lines when the video is taller
        (:mod:`pipelines.detection.working_scale`: the mask, search block and thresholds are tuned for
        5-8 px markers; positions in and out, and ``marker_diameter_px``, stay in the video's own
        pixels).  Returns a :class:`Track2D`.

        OpenCV's worker pool is off for the whole call (:mod:`pipelines.runtime.cv_threads`: many calls
        on small crops, where the pool only spins), from before the decoding thread starts (turned off
        later, the switch waits for that thread's first colour conversion)."""
        with cv_threads.single_threaded():
            return self._track(video_path, request, progress)

    def _track(self, video_path: str | Path, request: TrackRequest, progress: Progress) -> Track2D:
        """:meth:`track` with OpenCV's pool off."""
        # probed and streamed with one open
        source = open_forward(video_path, request.start_frame, request.direction)
        uv0, frames = check_request(video_path, request)
        groups = check_guide_groups(request.guide_groups, len(uv0))
        expect = check_expected(request.expected_uv_px, uv0)
        out = Track2D.empty(len(frames), len(uv0), frames.first_frame, self.settings)
        if not np.isfinite(uv0).all(axis=1).any():
            return out  # NaN in, NaN out: nothing to follow in this view
        scale = WorkingScale.of_video(video_path, request.work_height_px)
        expect = None if expect is None or not self.options["redetect"] else scale.to_work(expect)
        diameter = None if self.marker_diameter_px is None else self.marker_diameter_px / scale.length_factor
        run = start_run(self, scale.to_work(uv0), groups, expect, diameter)
        stage = f"tracking {Path(video_path).name}"
        done = 0
        for index, gray in stream_frames(video_path, frames, scale, source, request.kept_frames):
            row = index - frames.first_frame
            if done == 0:
                seed(run, gray)
            else:
                step(run, gray)
            m = run.markers
            out.uv_px[row], out.confidence[row], out.status[row] = m.uv, m.conf, m.status
            done += 1
            if done % PROGRESS_EVERY == 0 or done == len(frames):
                progress(stage, done, len(frames))
        out.settings["marker_diameter_px"] = float(run.diameter_px)
        check_complete(frames, video_path, done)
        return in_video_pixels(out, scale)


__all__ = ["DEFAULT_MASK_PX", "DEFAULT_SEARCH_PX", "SSDTracker"]
