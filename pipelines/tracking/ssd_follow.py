"""Following the markers seen in the previous frame (one SSD tracking step's main work): the fast
path (the anchor template aligns right at the prediction), eq. 1 block matching of the previous-frame
template over the search block, drift control against the anchor, and the occlusion tests.  The
options and the method are described in :mod:`pipelines.tracking.ssd`; the thresholds live in
:mod:`pipelines.tracking.ssd_params`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipelines.tracking import patches as pt
from pipelines.tracking import step_kernels as sk
from pipelines.tracking.base import TrackStatus
from pipelines.tracking.ssd_params import (
    DRIFT_AGREE_PX,
    FALLBACK_CONFIDENCE,
    FULL_CONTRAST_RATIO,
    MAX_RESIDUAL,
    MIN_CONTRAST_RATIO,
    QUICK_MAX_RESIDUAL,
    QUICK_MAX_SHIFT_PX,
    TRACK_PRIOR_FRACTION,
)

#: :func:`pipelines.tracking.step_kernels.settle`'s verdicts (SETTLED, SLID, FADED) as statuses.
_VERDICT_STATUS = np.zeros(3, np.uint8)
_VERDICT_STATUS[[sk.SETTLED, sk.SLID, sk.FADED]] = TrackStatus.TRACKED, TrackStatus.LOST, TrackStatus.OCCLUDED
#: Status codes as plain integers (numpy compares them several times faster than the enum's members).
_TRACKED, _LOST = int(TrackStatus.TRACKED), int(TrackStatus.LOST)


@dataclass
class QuickMatch:
    """The fast path's outcome for A followed markers: ``done (A,)`` bool (settled: no block search),
    ``uv_px (A, 2)`` and ``residual (A,)`` (meaningful where done)."""

    done: np.ndarray
    uv_px: np.ndarray
    residual: np.ndarray


def quick_match(run, view: pt.FrameView, guess_px: np.ndarray, act: np.ndarray) -> QuickMatch:
    """The fast path for markers ``act (A,)`` predicted at ``guess_px (A, 2)``: align each one's anchor
    template there (Gauss-Newton, at most ``QUICK_MAX_SHIFT_PX``); settled when the residual is at most
    ``QUICK_MAX_RESIDUAL``.  A marker whose search block would leave the frame is not settled."""
    a = run.anchor
    done, uv, res = sk.quick(view.img, view.width, view.height,
                             np.ascontiguousarray(guess_px, np.float64), np.asarray(act, np.int64), a.t0, a.grad_w,
                             a.hinv, a.std, run.unit_fit_weights, run.half + run.search_half,
                             QUICK_MAX_SHIFT_PX, QUICK_MAX_RESIDUAL, pt.REFINE_TOL_PX)
    return QuickMatch(done, uv, res)


def follow(run, view: pt.FrameView, prev: pt.FrameView, prev_uv: np.ndarray, guess: np.ndarray, act: np.ndarray,
           quick: QuickMatch | None = None):
    """Eq. 1 for the markers ``act (A,)`` seen in the previous frame ``prev`` at ``prev_uv[act]``
    (+ our refinements), predicted at ``guess (A, 2)`` px in this one, ``view``.  ``quick``: the fast
    path already run for them (its settled markers are kept; the others get it again at ``guess``
    before the block search).  Returns new uv (A, 2), status (A,), confidence (A,), identity cost (A,)."""
    o = run.o
    n = len(act)
    fast = o["subpixel"] and o["predict"] and o["drift_control"]  # the anchor aligns at the prediction
    if quick is None:
        quick = QuickMatch(np.zeros(n, bool), np.zeros((n, 2)), np.zeros(n))
    a = run.anchor
    i, found, res, done, tmpl = sk.locate(  # with predict, the prior: of two similar blobs the nearer
        view.img, view.width, view.height, np.ascontiguousarray(guess, np.float64), np.asarray(act, np.int64),
        prev.img, prev_uv, quick.done, quick.uv_px, quick.residual, fast, a.t0, a.grad_w, a.hinv, a.std,
        run.unit_fit_weights, run.half, run.search_half, run.search_weights, run.prior_weights,
        float(run.search_half * TRACK_PRIOR_FRACTION), bool(o["predict"]), bool(o["subpixel"]), QUICK_MAX_SHIFT_PX,
        QUICK_MAX_RESIDUAL, pt.REFINE_TOL_PX)
    if len(i) == 0 or not o["subpixel"]:  # the markers whose search block leaves the frame are LOST
        status = np.full(n, _LOST, np.uint8)
        uv = np.full((n, 2), np.nan)
        conf = np.zeros(n)
        cost = np.full(n, np.inf)
        if len(i) == 0:
            return uv, status, conf, cost
        # eq. 1 exactly: integer positions, residual for information only
        prev_model = pt.template_model(tmpl, run.fit_weights)
        res = pt.normalized_residual(view.sample(found, run.half), prev_model.t0, run.fit_weights)
        uv[i], conf[i], cost[i], status[i] = found, np.clip(1.0 - res / MAX_RESIDUAL, 0.0, 1.0), res, _TRACKED
        status[i[~view.inside(found, run.half)]] = _LOST
        uv[status == _LOST] = np.nan
        return uv, status, conf, cost
    # sub-pixel refinement (against the anchor, else the previous-frame template), confidence, verdict
    rows, model = act[i], run.anchor
    app_half, centre_i, near_i, ring_i = pt.appearance_masks(run.diameter)
    found, res, c, verdict = sk.settle(
        view.img, view.width, view.height, found, res, done, rows, model.t0, model.grad_w,
        model.hinv, model.std, np.ascontiguousarray(tmpl), run.unit_fit_weights, run.half, app_half,
        centre_i, near_i, ring_i, run.seed_contrast, run.ring_limit, o["drift_control"], o["occlusion"],
        DRIFT_AGREE_PX, MAX_RESIDUAL, FALLBACK_CONFIDENCE, MIN_CONTRAST_RATIO, FULL_CONTRAST_RATIO,
        pt.REFINE_TOL_PX)
    return sk.follow_outcome(n, i, found, c, res, verdict, _VERDICT_STATUS, _TRACKED, _LOST)
