"""The ``robust`` frame selection (see :mod:`synthesis.selection`): greedy removal by motion-weighted
direction change.

The score of a kept set t between its kept neighbours a < t < b is the sum over markers of s^k
(eq. 2 per marker, the angle at p_t) times max(0, min(|p_t - p_a|, |p_b - p_t|) - noise floor) in mm;
static, NaN and straight-moving markers weigh nothing.  The inner set of lowest score is removed
(ties: the lowest index), its two kept neighbours are rescored against their new neighbours, until
M sets remain; both ends are always kept.

Several units run together (:func:`robust_indices_many`: a sentence's units): one removal step is
one batch of array operations for every unit still removing.  A step scores two sets, so its cost is
numpy's cost per call, not the arithmetic; run together, a sentence costs about as many batches as
its longest unit has removals instead of the sum over its units.  The scores are, bit for bit, those
of the unit scored alone: the same Gram entries in the same expression order, summed over the
markers in the same order (pairwise: the marker axis of the gathered (K, P) arrays is the
contiguous one, in a batch as in one unit's call), so ties fall the same way.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from db.direction_change import direction_change_per_marker

#: Marker motion below this (mm per frame step) is tracking noise, not movement.
ROBUST_NOISE_FLOOR_MM = 0.05


def marker_grams(xyz_mm: np.ndarray) -> np.ndarray:
    """(K, N, N) per-marker Gram matrices of the positions ``xyz_mm`` (N, K, 3) centred per marker:
    every squared step and dot product of the score is a sum of three of their entries (NaN where a
    position is NaN)."""
    finite = np.isfinite(xyz_mm)
    count = finite.sum(axis=0)
    mean = np.where(finite, xyz_mm, 0.0).sum(axis=0) / np.maximum(count, 1)
    centred = xyz_mm - mean
    # Contiguous copies: BLAS multiplies them about twice as fast as the strided views, same bits.
    return np.matmul(np.ascontiguousarray(centred.transpose(1, 0, 2)), np.ascontiguousarray(centred.transpose(1, 2, 0)))


def stacked_grams(units: Sequence[np.ndarray]) -> np.ndarray:
    """(U*N*N, K) the Gram matrices (:func:`marker_grams`) of ``units``, U arrays (N, K, 3), unit after
    unit, one row per entry: unit u's entry (x, y) of marker k is [u*N*N + x*N + y, k]."""
    u_count = len(units)
    n, k = units[0].shape[:2]
    # The markers of all units side by side: per marker the same Gram matrix as the unit alone.
    grams = marker_grams(np.concatenate(units, axis=1) if u_count > 1 else units[0])
    return grams.reshape(u_count, k, n * n).transpose(0, 2, 1).reshape(u_count * n * n, k)


def triple_scores(grams: np.ndarray, n: int, unit: np.ndarray, prev: np.ndarray, t: np.ndarray,
                  nxt: np.ndarray, floor_mm: float) -> np.ndarray:
    """(P,) score of set ``t`` between ``prev`` and ``nxt`` (P,) of unit ``unit`` (P,).

    ``grams`` (U*N*N, K): :func:`stacked_grams` of units of N sets."""
    p = len(t)
    x = np.concatenate([t, prev, nxt, t, t, prev])
    y = np.concatenate([t, prev, nxt, prev, nxt, nxt])
    g = grams[np.tile(unit * (n * n), 6) + x * n + y].T  # one gather of rows: (K, 6P), K contiguous
    tt, aa_, bb_ = g[:, :p], g[:, p:2 * p], g[:, 2 * p:3 * p]
    ta, tb, ab_ = g[:, 3 * p:4 * p], g[:, 4 * p:5 * p], g[:, 5 * p:]
    aa = tt + aa_ - 2.0 * ta  # |p_t - p_prev|^2, (K, P)
    bb = bb_ + tt - 2.0 * tb  # |p_next - p_t|^2
    ab = tb - tt - ab_ + ta  # (p_t - p_prev) . (p_next - p_t)
    theta = np.arctan2(np.sqrt(np.maximum(aa * bb - ab * ab, 0.0)), ab)
    weight = np.sqrt(np.maximum(np.minimum(aa, bb), 0.0)) - floor_mm
    term = np.where(weight > 0, direction_change_per_marker(theta) * weight, 0.0)  # NaN, static: 0
    return term.sum(axis=0)  # along the contiguous marker axis: pairwise


def robust_indices_many(units_xyz_mm: Sequence[np.ndarray], ms: Sequence[int],
                        noise_floor_mm: float = ROBUST_NOISE_FLOOR_MM) -> list[np.ndarray]:
    """The robust selection of M_i sets from each unit ``units_xyz_mm[i]`` (N_i, K_i, 3), run together.

    ``ms`` (1 <= M_i; M_i >= N_i keeps every set).  Returns one (M_i,) float index array per unit:
    both ends kept when M_i >= 2; for M_i == 1 the inner set of highest score."""
    out: list[np.ndarray] = [np.zeros(0)] * len(units_xyz_mm)
    groups: dict[tuple[int, int], list[int]] = {}
    for i, xyz in enumerate(units_xyz_mm):
        groups.setdefault(np.shape(xyz)[:2], []).append(i)
    with np.errstate(invalid="ignore"):
        for members in groups.values():
            xyz = [np.asarray(units_xyz_mm[i], dtype=np.float64) for i in members]
            for i, kept in zip(members, _remove_together(xyz, [int(ms[i]) for i in members], noise_floor_mm)):
                out[i] = kept
    return out


def _remove_together(units: list[np.ndarray], ms: list[int], floor_mm: float) -> list[np.ndarray]:
    """The greedy removal for units of one shape (N, K, 3), one batch of scores per step."""
    u_count = len(units)
    n, k = units[0].shape[:2]
    if n <= 2:
        return [np.zeros(1) if m == 1 else np.arange(n, dtype=np.float64) for m in ms]
    grams = stacked_grams(units)
    inner = np.arange(1, n - 1)
    unit = np.repeat(np.arange(u_count), n - 2)
    mid = np.tile(inner, u_count)
    score = np.full((u_count, n), np.inf)  # +inf: an end, or removed
    score[:, 1:-1] = triple_scores(grams, n, unit, mid - 1, mid, mid + 1, floor_mm).reshape(u_count, n - 2)
    m = np.asarray(ms)
    best = 1 + np.argmax(score[:, 1:-1], axis=1)  # for M == 1: first of equal scores
    left = np.where(m >= 2, n - m, 0)  # removals still to make
    # The kept sets as a linked list per unit; the ends link to themselves (never rescored).
    nxt = np.tile(np.minimum(np.arange(1, n + 1), n - 1), (u_count, 1))
    prv = np.tile(np.maximum(np.arange(-1, n - 1), 0), (u_count, 1))
    removed = np.zeros((u_count, n), dtype=bool)
    while (active := np.flatnonzero(left > 0)).size:
        r = np.argmin(score[active], axis=1)  # first of equal scores: lowest index
        p, q = prv[active, r], nxt[active, r]
        nxt[active, p] = q
        prv[active, q] = p
        score[active, r] = np.inf
        removed[active, r] = True
        left[active] -= 1
        # p rescored between its previous and q, q between p and its next; an end stays +inf.
        who, mid = np.concatenate([active, active]), np.concatenate([p, q])
        new = triple_scores(grams, n, who, np.concatenate([prv[active, p], p]), mid,
                            np.concatenate([q, nxt[active, q]]), floor_mm)
        inner = (mid > 0) & (mid < n - 1)
        score[who[inner], mid[inner]] = new[inner]
    return [np.array([best[i]], dtype=np.float64) if ms[i] == 1
            else np.flatnonzero(~removed[i]).astype(np.float64) for i in range(u_count)]
