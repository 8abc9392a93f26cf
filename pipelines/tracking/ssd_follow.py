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
from pipelines.tracking.base import TrackStatus
from pipelines.tracking.ssd_params import (
    DRIFT_AGREE_PX,
    FALLBACK_CONFIDENCE,
    MAX_RESIDUAL,
    MIN_CONTRAST_RATIO,
    QUICK_MAX_RESIDUAL,
    QUICK_MAX_SHIFT_PX,
    TRACK_PRIOR_FRACTION,
    match_confidence,
)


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
    n = len(act)
    done = np.zeros(n, bool)
    uv = np.full((n, 2), np.nan)
    res = np.full(n, np.inf)
    i = np.flatnonzero(view.inside(np.rint(guess_px), run.half + run.search_half))
    if len(i):
        found, r = pt.refine_translation(view, guess_px[i], run.anchor.take(act[i]), run.fit_weights,
                                         max_shift_px=QUICK_MAX_SHIFT_PX)
        ok = r <= QUICK_MAX_RESIDUAL
        done[i[ok]], uv[i[ok]], res[i[ok]] = True, found[ok], r[ok]
    return QuickMatch(done, uv, res)


def follow(run, view: pt.FrameView, guess: np.ndarray, act: np.ndarray, quick: QuickMatch | None = None):
    """Eq. 1 for the markers ``act (A,)`` seen in the previous frame (+ our refinements), predicted at
    ``guess (A, 2)`` px.  ``quick``: the fast path already run for them (its settled markers are kept;
    the others get it again at ``guess`` before the block search).  Returns new uv (A, 2), status (A,),
    confidence (A,), identity cost (A,)."""
    o = run.o
    n = len(act)
    status = np.full(n, TrackStatus.TRACKED, np.uint8)
    centre = np.rint(guess)
    inside = view.inside(centre, run.half + run.search_half)
    uv = np.full((n, 2), np.nan)
    conf = np.zeros(n)
    cost = np.full(n, np.inf)
    status[~inside] = TrackStatus.LOST
    i = np.flatnonzero(inside)
    if len(i) == 0:
        return uv, status, conf, cost
    tmpl = run.prev_templates[act[i]]
    found = np.empty((len(i), 2))
    res, factor = np.zeros(len(i)), np.ones(len(i))
    done = np.zeros(len(i), bool)  # settled by the fast path
    anchor = run.anchor.take(act[i])
    if o["subpixel"] and o["predict"] and o["drift_control"]:
        # fast path: the anchor template aligns right at the prediction (no search, no drift)
        if quick is not None:
            done = quick.done[i].copy()
            found[done], res[done] = quick.uv_px[i[done]], quick.residual[i[done]]
        q = np.flatnonzero(~done)
        if len(q):
            again = quick_match(run, view, guess[i[q]], act[i[q]])
            done[q] = again.done
            found[q[again.done]], res[q[again.done]] = again.uv_px[again.done], again.residual[again.done]
    s_ = np.flatnonzero(~done)
    if len(s_):  # eq. 1: block matching of the previous-frame template over the search block
        surface = pt.ssd_search(view, centre[i[s_]], tmpl[s_], run.search_half, run.weights)
        choose = None
        if o["predict"]:
            choose = pt.motion_prior(surface, tmpl[s_], run.fit_weights, run.search_half * TRACK_PRIOR_FRACTION)
        offset, _, _ = pt.surface_minimum(surface, o["subpixel"], choose)
        found[s_] = centre[i[s_]] + offset
    if not o["subpixel"]:  # eq. 1 exactly: integer positions, residual for information only
        prev_model = pt.template_model(tmpl, run.fit_weights)
        res = pt.normalized_residual(view.sample(found, run.half), prev_model.t0, run.fit_weights)
        uv[i], conf[i], cost[i] = found, np.clip(1.0 - res / MAX_RESIDUAL, 0.0, 1.0), res
        status[i[~view.inside(found, run.half)]] = TrackStatus.LOST
        uv[status == TrackStatus.LOST] = np.nan
        return uv, status, conf, cost
    redo = ~done  # refine against the previous-frame template unless the anchor confirms
    if o["drift_control"] and len(s_):
        anchored, res_a = pt.refine_translation(view, found[s_], anchor.take(s_), run.fit_weights)
        agree = (np.hypot(*(anchored - found[s_]).T) <= DRIFT_AGREE_PX) & (res_a <= MAX_RESIDUAL)
        found[s_[agree]], res[s_[agree]] = anchored[agree], res_a[agree]
        redo[s_[agree]] = False
        factor[s_[~agree]] = FALLBACK_CONFIDENCE
    if redo.any():
        r = np.flatnonzero(redo)
        prev_model = pt.template_model(tmpl[r], run.fit_weights)
        found[r], res_p = pt.refine_translation(view, found[r], prev_model, run.fit_weights)
        res[r] = res_p  # unconfirmed by the anchor: judged frame to frame (appearance may change)
    ok = view.inside(found, run.half)
    contrast, ring = pt.marker_appearance(view, np.where(ok[:, None], found, 0.0), run.diameter)
    ratio = contrast / run.seed_contrast[act[i]]
    c = factor * match_confidence(res, ratio)
    st = np.full(len(i), TrackStatus.TRACKED, np.uint8)
    if o["occlusion"]:
        st[(res > MAX_RESIDUAL) | (ring > run.ring_limit[act[i]])] = TrackStatus.LOST
        st[ratio < MIN_CONTRAST_RATIO] = TrackStatus.OCCLUDED
    st[~ok] = TrackStatus.LOST
    good = st == TrackStatus.TRACKED
    uv[i[good]], conf[i[good]], cost[i[good]] = found[good], c[good], res[good]
    status[i] = st
    return uv, status, conf, cost
