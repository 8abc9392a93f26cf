"""Whole stages of one SSD tracking step, compiled (numba): the fast path (:func:`quick`) and the end of
following (:func:`settle`), called by :mod:`pipelines.tracking.ssd_follow`.  They chain the per-marker
kernels of :mod:`pipelines.tracking.kernels` in one call each: a step follows ~41 markers, the fast
path settles most of them, and its cost had been mostly the Python between the kernels.

Positions in and out are frame px; ``img`` is the frame (:class:`~pipelines.tracking.patches.FrameView`).
The thresholds are arguments, never module constants: numba's disk cache would keep a changed
constant's old value.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pipelines.tracking.kernels import appearance, refine, template_model

#: :func:`settle`'s verdicts per marker.
SETTLED, SLID, FADED = 0, 1, 2


@njit(cache=True)
def _clip01(x):
    """``np.clip(x, 0, 1)``, NaN kept."""
    return x if x != x else min(max(x, 0.0), 1.0)


@njit(cache=True)
def confidence(residual, contrast_ratio, max_residual, min_ratio, full_ratio):
    """:func:`pipelines.tracking.ssd_params.match_confidence` of one match, the thresholds given:
    ``(1 - (residual / max_residual)^2)`` times the contrast ramp from ``min_ratio`` to ``full_ratio``,
    both clipped to [0, 1]."""
    q = residual / max_residual
    return _clip01(1.0 - q * q) * _clip01((contrast_ratio - min_ratio) / (full_ratio - min_ratio))


@njit(cache=True)
def _window_inside(u, v, radius, width, height):
    """Whether the square window of ``radius`` px around ``(u, v)`` lies in the ``width x height``
    frame (:meth:`~pipelines.tracking.patches.FrameView.inside`; False for NaN)."""
    return (u - radius >= 0) and (u + radius <= width - 1) and (v - radius >= 0) and (v + radius <= height - 1)


@njit(cache=True)
def _refine_rows(img, uv, index, rows, t0, grad_w, hinv, std, w, max_shift, tol):
    """:func:`~pipelines.tracking.kernels.refine` (4 iterations) of the positions ``uv[index]``
    (frame px) with the template models of rows ``rows`` of ``t0 (K, P, P)``, ``grad_w (K, 2, P*P)``,
    ``hinv (K, 2, 2)``, ``std (K,)`` under unit weights ``w (P, P)``: positions (M, 2) frame px and
    residuals (M,)."""
    m = index.size
    pp = w.size
    start = np.empty((m, 2))
    for j in range(m):
        start[j, 0], start[j, 1] = uv[index[j], 0], uv[index[j], 1]
    return refine(img, start, t0[rows].reshape(m, pp), grad_w[rows], hinv[rows], std[rows], w.reshape(pp), 4,
                  max_shift, tol)


@njit(cache=True)
def quick(img, width, height, guess, rows, a_t0, a_grad_w, a_hinv, a_std, w, reach, max_shift,
          max_residual, tol):
    """The tracker's fast path (:func:`pipelines.tracking.ssd_follow.quick_match`) for N markers
    predicted at ``guess (N, 2)`` frame px: where the window of ``reach`` px around the rounded guess
    lies in the ``width x height`` frame, the anchor template of row ``rows (N,)`` of the model
    (``a_t0 (K, P, P)``, ``a_grad_w (K, 2, P*P)``, ``a_hinv``, ``a_std``, unit weights ``w (P, P)``) is
    aligned there (4 iterations, at most ``max_shift`` px); settled when its residual is at most
    ``max_residual``.  Returns done (N,) bool, uv (N, 2) frame px and residual (N,) (NaN / inf where
    not done)."""
    n = guess.shape[0]
    done = np.zeros(n, np.bool_)
    uv = np.full((n, 2), np.nan)
    res = np.full(n, np.inf)
    take = np.empty(n, np.int64)
    m = 0
    for k in range(n):
        if _window_inside(np.rint(guess[k, 0]), np.rint(guess[k, 1]), reach, width, height):
            take[m] = k
            m += 1
    if m == 0:
        return done, uv, res
    take = take[:m]
    pos, rr = _refine_rows(img, guess, take, rows[take], a_t0, a_grad_w, a_hinv, a_std, w, max_shift, tol)
    for j in range(m):
        if rr[j] <= max_residual:
            k = take[j]
            done[k] = True
            uv[k, 0], uv[k, 1], res[k] = pos[j, 0], pos[j, 1], rr[j]
    return done, uv, res


@njit(cache=True)
def settle(img, width, height, found, res, done, rows, a_t0, a_grad_w, a_hinv, a_std, tmpl, w,
           half, app_half, centre_i, near_i, ring_i, seed_contrast, ring_lim, drift, occlusion,
           drift_agree, max_residual, fallback, min_ratio, full_ratio, tol):
    """The end of one tracking step for N followed markers (:func:`pipelines.tracking.ssd_follow.follow`):
    sub-pixel refinement of the block-matched ones, confidence and verdict.

    ``found (N, 2)`` frame px and ``res (N,)``: the fast path's results where ``done (N,)``,
    block-match positions elsewhere; ``rows (N,)`` the markers' rows in the anchor model ``a_t0
    (K, P, P)``, ``a_grad_w (K, 2, P*P)``, ``a_hinv (K, 2, 2)``, ``a_std (K,)``
    (:func:`~pipelines.tracking.kernels.template_model`); ``tmpl (N, P, P)`` the previous-frame
    templates; ``w (P, P)`` unit weights; ``half`` the template half width; ``app_half`` and the three
    masks: :func:`~pipelines.tracking.kernels.appearance`'s; ``seed_contrast (K,)``, ``ring_lim (K,)``
    by row.  With ``drift``, a block match is refined against its anchor (4 iterations, 2 px at most)
    and kept when it lands within ``drift_agree`` px with a residual at most ``max_residual``;
    otherwise (and for every block match without ``drift``) it is refined against its previous-frame
    template and its confidence is multiplied by ``fallback`` (with ``drift`` only).  Confidence:
    :func:`confidence`.  Verdict: ``SLID`` when the window leaves the frame or (``occlusion``) the
    residual exceeds ``max_residual`` or the ring is darker than its limit, ``FADED`` when
    (``occlusion``) the darkness fell below ``min_ratio`` of the seed's (the frame test wins), else
    ``SETTLED``.  Returns found (N, 2) frame px, res (N,), confidence (N,), verdict (N,) int64."""
    n = found.shape[0]
    factor = np.ones(n)
    redo = np.zeros(n, np.bool_)
    searched = np.flatnonzero(~done)
    if drift and searched.size:
        pos, res_a = _refine_rows(img, found, searched, rows[searched], a_t0, a_grad_w, a_hinv, a_std, w,
                                  2.0, tol)
        for j in range(searched.size):
            k = searched[j]
            if np.hypot(pos[j, 0] - found[k, 0], pos[j, 1] - found[k, 1]) <= drift_agree and res_a[j] <= max_residual:
                found[k, 0], found[k, 1], res[k] = pos[j, 0], pos[j, 1], res_a[j]
            else:
                redo[k] = True
                factor[k] = fallback
    elif searched.size:
        redo[searched] = True
    again = np.flatnonzero(redo)
    if again.size:  # unconfirmed by the anchor: judged frame to frame (appearance may change)
        t0, _, hinv, grad_w, std = template_model(tmpl[again].astype(np.float64), w)
        pos, res_p = _refine_rows(img, found, again, np.arange(again.size), t0, grad_w, hinv, std, w, 2.0,
                                  tol)
        for j in range(again.size):
            k = again[j]
            found[k, 0], found[k, 1], res[k] = pos[j, 0], pos[j, 1], res_p[j]
    ok = np.empty(n, np.bool_)
    at = np.empty((n, 2))
    for k in range(n):
        ok[k] = _window_inside(found[k, 0], found[k, 1], half, width, height)
        at[k, 0], at[k, 1] = (found[k, 0], found[k, 1]) if ok[k] else (0.0, 0.0)
    contrast, ring = appearance(img, at, app_half, centre_i, near_i, ring_i)
    conf = np.empty(n)
    verdict = np.full(n, SETTLED, np.int64)
    for k in range(n):
        ratio = contrast[k] / seed_contrast[rows[k]]
        conf[k] = factor[k] * confidence(res[k], ratio, max_residual, min_ratio, full_ratio)
        if occlusion:
            if res[k] > max_residual or ring[k] > ring_lim[rows[k]]:
                verdict[k] = SLID
            if ratio < min_ratio:
                verdict[k] = FADED
        if not ok[k]:
            verdict[k] = SLID
    return found, res, conf, verdict
