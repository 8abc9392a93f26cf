"""The straightforward robust and duration selections (one unit rescored with arrays after each
removal, an array dynamic programme) that synthesis' faster code replaces: the tests check both
return the same indices.  The robust reference is the per-unit implementation as it was before the
units of a sentence were run together, its Gram matrices included."""

from __future__ import annotations

import numpy as np

from db.direction_change import direction_change_per_marker
from synthesis.selection import frame_times, segment_errors


def grams_reference(xyz: np.ndarray) -> np.ndarray:
    """(K, N, N) per-marker Gram matrices of ``xyz`` (N, K, 3) centred per marker."""
    finite = np.isfinite(xyz)
    mean = np.where(finite, xyz, 0.0).sum(axis=0) / np.maximum(finite.sum(axis=0), 1)
    centred = xyz - mean
    return np.matmul(centred.transpose(1, 0, 2), centred.transpose(1, 2, 0))


def scores_reference(gram: np.ndarray, prev: np.ndarray, t: np.ndarray, nxt: np.ndarray,
                     floor_mm: float) -> np.ndarray:
    """(P,) motion-weighted direction change of sets ``t`` between ``prev`` and ``nxt``, six
    separate gathers from the (K, N, N) Gram matrices."""
    g = gram
    tt, aa_, bb_ = g[:, t, t], g[:, prev, prev], g[:, nxt, nxt]
    ta, tb, ab_ = g[:, t, prev], g[:, t, nxt], g[:, prev, nxt]
    aa = tt + aa_ - 2.0 * ta
    bb = bb_ + tt - 2.0 * tb
    ab = tb - tt - ab_ + ta
    with np.errstate(invalid="ignore"):
        theta = np.arctan2(np.sqrt(np.maximum(aa * bb - ab * ab, 0.0)), ab)
        weight = np.sqrt(np.maximum(np.minimum(aa, bb), 0.0)) - floor_mm
        term = direction_change_per_marker(theta) * weight
        return np.sum(np.where(weight > 0, term, 0.0), axis=0)


def robust_reference(xyz_mm: np.ndarray, m: int, noise_floor_mm: float) -> np.ndarray:
    """Greedy removal, the two neighbours rescored with :func:`scores_reference` after each removal.
    ``xyz_mm`` (N, K, 3) -> (M,) float indices."""
    xyz = np.asarray(xyz_mm, dtype=np.float64)
    n = len(xyz)
    gram = grams_reference(xyz)
    inner = np.arange(1, n - 1)
    score = [float("inf")] * n
    for i, s in zip(inner, scores_reference(gram, inner - 1, inner, inner + 1, noise_floor_mm)):
        score[i] = float(s)
    if m == 1:
        return np.array([inner[int(np.argmax([score[i] for i in inner]))] if n > 2 else 0], dtype=np.float64)
    kept = list(range(n))
    while len(kept) > m:
        inner_scores = [score[i] for i in kept[1:-1]]
        pos = 1 + inner_scores.index(min(inner_scores))
        del kept[pos]
        around = [p for p in (pos - 1, pos) if 0 < p < len(kept) - 1]
        if around:
            mid = np.array([kept[p] for p in around])
            new = scores_reference(gram, np.array([kept[p - 1] for p in around]), mid,
                                 np.array([kept[p + 1] for p in around]), noise_floor_mm)
            for i, s in zip(mid, new):
                score[i] = float(s)
    return np.asarray(kept, dtype=np.float64)


def duration_reference(xyz_mm: np.ndarray, m: int, max_lag_frames: float,
                       timing_weight_mm2: float) -> np.ndarray:
    """The lag-bounded dynamic programme over whole arrays of candidates.  ``xyz_mm`` (N, K, 3) ->
    (M,) float indices."""
    xyz = np.asarray(xyz_mm, dtype=np.float64)
    n = len(xyz)
    if m == 1:
        return np.array([(n - 1) // 2], dtype=np.float64)
    ideal = frame_times(n, m)
    lo = np.clip(np.ceil(ideal - max_lag_frames - 1e-9).astype(int), 0, n - 1)
    hi = np.clip(np.floor(ideal + max_lag_frames + 1e-9).astype(int), 0, n - 1)
    lo[0], hi[0], lo[-1], hi[-1] = 0, 0, n - 1, n - 1
    errors = segment_errors(xyz)
    prev = np.arange(lo[0], hi[0] + 1)
    cost = np.zeros(len(prev))
    back = []
    for j in range(1, m):
        cur = np.arange(lo[j], hi[j] + 1)
        total = cost[:, None] + errors[np.ix_(prev, cur)]
        best = np.argmin(total, axis=0)
        cost = total[best, np.arange(len(cur))] + timing_weight_mm2 * (cur - ideal[j]) ** 2
        back.append(prev[best])
        prev = cur
    path = [n - 1]
    for j in range(m - 2, -1, -1):
        path.append(int(back[j][path[-1] - lo[j + 1]]))
    return np.asarray(path[::-1], dtype=np.float64)
