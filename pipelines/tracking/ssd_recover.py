"""Finding unseen markers again (one SSD tracking step, after following the seen ones): re-acquisition
with the anchor template near the prediction, re-detection of markers no template matches any more
(:mod:`pipelines.tracking.redetect`), and the optional re-centring of isolated markers on their
darkness centroid.  Each function updates the step's ``new_uv (K, 2)``, ``status (K,)`` and
``conf (K,)`` in place.  Thresholds: :mod:`pipelines.tracking.ssd_params`.
"""

from __future__ import annotations

import numpy as np

from pipelines.tracking import patches as pt
from pipelines.tracking.base import TrackStatus
from pipelines.tracking.recover_kernels import reacquire_due, reacquire_search, redetect_due
from pipelines.tracking.redetect import BOX_MARGIN_PX, LIP_BOX_MARGIN_PX, redetect
from pipelines.tracking.ssd_params import (
    MIN_CONTRAST_RATIO,
    REACQUIRE_EVERY,
    REACQUIRE_EVERY_FRAME_FOR,
    REACQUIRE_MAX_RESIDUAL,
    REACQUIRE_MAX_RING_FRACTION,
    REACQUIRE_MIN_CONTRAST_RATIO,
    REACQUIRE_OWNERSHIP,
    REACQUIRE_PRIOR_PX,
    RECENTRE_CLEARANCE,
    RECENTRE_MAX_SHIFT_PX,
    RECENTRE_RING_PX,
    REDETECT_CONFIDENCE,
    REDETECT_EVERY,
    REDETECT_EVERY_FRAME_FOR,
    RING_SLACK,
    match_confidence,
    ring_limit,
)


def reacquire(run, view: pt.FrameView, guess: np.ndarray, new_uv: np.ndarray, status: np.ndarray,
              conf: np.ndarray) -> None:
    """Search for every unseen marker near its prediction ``guess (K, 2)`` with its anchor template;
    accept a strict match that no other track holds (status REACQUIRED).  Tried every frame for the
    first ``REACQUIRE_EVERY_FRAME_FOR`` frames a marker is unseen, then every ``REACQUIRE_EVERY``."""
    seen, run.unseen_for, unseen, cand = reacquire_due(
        new_uv, run.wanted, run.has_anchor, run.unseen_for, np.ascontiguousarray(guess, np.float64),
        REACQUIRE_EVERY_FRAME_FOR, REACQUIRE_EVERY, run.half + run.search_half, view.width, view.height)
    if len(cand) == 0:
        return
    a = run.anchor
    app_half, centre_i, near_i, ring_i = pt.appearance_masks(run.diameter)
    cand, found, res, ratio, ok = reacquire_search(
        view.img, view.width, view.height, np.ascontiguousarray(guess, np.float64), cand, run.anchor_raw,
        run.search_half, run.search_weights, run.prior_weights, REACQUIRE_PRIOR_PX, a.t0.reshape(len(a.t0), -1),
        a.grad_w, a.hinv, a.std, run.unit_fit_weights.reshape(-1), run.half, app_half, centre_i, near_i, ring_i,
        run.seed_contrast, run.ring_limit, MIN_CONTRAST_RATIO, REACQUIRE_MAX_RESIDUAL, REACQUIRE_MIN_CONTRAST_RATIO,
        REACQUIRE_MAX_RING_FRACTION, RING_SLACK, pt.REFINE_TOL_PX)
    # a marker-like island, not an edge; a marker whose template sits on a line (the closed lips) may
    # look as edge-like as its template does (reacquire_search's ring test)
    if not ok.any():
        return
    lost_guess = np.where(unseen[:, None], guess, np.nan)  # where the lost markers are expected
    for j in np.flatnonzero(ok)[np.argsort(res[ok])]:
        others = new_uv[seen]
        if len(others) and np.min(np.hypot(*(others - found[j]).T)) < run.diameter:
            continue
        k = cand[j]
        rivals = np.delete(lost_guess, k, axis=0)  # other lost markers
        d_rival = np.nanmin(np.hypot(*(rivals - found[j]).T), initial=np.inf)
        if not np.hypot(*(found[j] - guess[k])) < REACQUIRE_OWNERSHIP * d_rival:
            continue  # nearer to where another lost marker is expected: not clearly this one
        new_uv[k], status[k], conf[k] = found[j], TrackStatus.REACQUIRED, match_confidence(res[j], ratio[j])
        seen[k] = True


def redetect_lost(run, gray: np.ndarray, view: pt.FrameView, guess: np.ndarray, new_uv: np.ndarray,
                  status: np.ndarray, conf: np.ndarray) -> None:
    """Lost markers no template matches any more, and expected markers never seen yet, found (again)
    as detections near their prediction (:func:`pipelines.tracking.redetect.redetect`); the blob's
    look becomes the marker's new anchor.  A marker is looked for every frame for its first
    ``REDETECT_EVERY_FRAME_FOR`` unseen frames, then on every ``REDETECT_EVERY``-th step of the run;
    the lost markers not looked for still count as rivals for a blob."""
    seen, lost, rival_rows = redetect_due(
        new_uv, run.wanted, np.ascontiguousarray(guess, np.float64), run.unseen_for, run.steps,
        REDETECT_EVERY_FRAME_FOR, REDETECT_EVERY, run.half + run.search_half, view.width, view.height)
    if len(lost) == 0:
        return
    rivals = guess[rival_rows]
    margin = LIP_BOX_MARGIN_PX if run.on_a_lip.any() else BOX_MARGIN_PX  # see redetect.py
    found = redetect(gray, guess[lost], new_uv[seen], run.diameter, margin, rivals)
    hit = np.isfinite(found).all(axis=1)
    if not hit.any():
        return
    k, uv = lost[hit], found[hit]
    new_uv[k], status[k], conf[k] = uv, TrackStatus.REACQUIRED, REDETECT_CONFIDENCE
    run.anchor_raw[k] = view.sample(uv, run.half)
    run.anchor.put(k, pt.template_model(run.anchor_raw[k], run.fit_weights))
    contrast, ring = pt.marker_appearance(view, uv, run.diameter)
    run.seed_contrast[k] = np.maximum(contrast, 1e-3)
    run.ring_limit[k] = np.maximum(run.ring_limit[k], ring_limit(ring))  # it was seen on a line before: may be again
    run.has_anchor[k] = True


def recentre(run, view: pt.FrameView, new_uv: np.ndarray, seen: np.ndarray) -> None:
    """Move isolated markers (no other track within ``RECENTRE_CLEARANCE``) onto their darkness
    centroid; a centroid more than ``RECENTRE_MAX_SHIFT_PX`` away is not trusted."""
    idx = np.flatnonzero(seen)
    if len(idx) == 0:
        return
    pts = new_uv[idx]
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    iso = idx[d.min(axis=1) > RECENTRE_CLEARANCE * run.diameter + RECENTRE_RING_PX]
    iso = iso[view.inside(new_uv[iso], run.diameter / 2 + RECENTRE_RING_PX + 1)]
    if len(iso) == 0:
        return
    cen = pt.darkness_centroid(view, new_uv[iso], run.diameter)
    near = np.hypot(*(cen - new_uv[iso]).T) <= RECENTRE_MAX_SHIFT_PX
    new_uv[iso[near]] = cen[near]
