"""Frame selection: which of a unit's N recorded parameter sets the M animation frames show.

M comes from the syllable's duration and the output frame rate (M = round(duration * fps)).
Four methods (NOTES.md sections 3 and 7):

``mdc``      The paper's maximum direction change, as written: the measure s_t of eq. 2 is
             computed once on the full sequence (or taken from the database's ``importance``),
             then the set with the smallest s_t is removed until M remain; first and last are
             always kept.  Because s is not recomputed, removing a frame does not change its
             neighbours' scores (the paper's text does not recompute; we follow it).  Ties
             (frequent: a straight-moving marker makes s_t = 0) are removed lowest index first,
             which is what "remove the smallest" does when scanning in order.
``robust``   Direction change that survives static and straight-moving markers: the score of a
             frame is the sum over markers of s_t^k weighted by how far that marker moves around
             it, w = max(0, min(|p_t - p_prev|, |p_next - p_t|) - noise floor) in mm.  A static
             marker has no angle and no weight (instead of NaN); a straight-moving one adds 0
             (instead of zeroing the product); the lips that move most dominate.  After each
             removal the two neighbours are rescored against their new kept neighbours, so the
             measure describes the sequence that will actually be shown.
``uniform``  Evenly spaced indices (the baseline: almost no timing error, drops extremes).
``duration`` Answers the paper's open problem (its conclusion): dynamic programming over kept
             indices minimising the shape loss (squared distance, all markers, between the unit
             and the piecewise-linear path through the kept sets) under a hard bound on the
             played-back timing error: output frame j shows a set within ``max_lag_frames``
             source frames of where the speaker was, j * (N-1) / (M-1).

When M >= N (slow speech) no frame is dropped: every recorded set is shown and the M - N extra
frames are linear interpolations placed evenly between them (fractional indices); M == N is the
identity.  NaN in gives NaN out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from db.direction_change import direction_change, direction_change_per_marker
from db.errors import InputError

METHODS = ("mdc", "robust", "uniform", "duration")
#: robust: marker motion below this (mm per frame step) is tracking noise, not movement.
ROBUST_NOISE_FLOOR_MM = 0.05
#: duration: default bound on the played-back timing error, in source (database) frames.
DEFAULT_MAX_LAG_FRAMES = 1.0
#: duration: weight of the squared timing error (mm^2 per frame^2); a tie-breaker between equally
#: good shapes, small enough that shape decides inside the bound.
DEFAULT_TIMING_WEIGHT_MM2 = 1e-3


@dataclass(frozen=True)
class SelectedFrames:
    """The M frames chosen from a unit of N parameter sets.

    indices : (M,) float, increasing; the source set each output frame shows.  Integers when a
        recorded set is shown, fractional for a set interpolated between two recorded ones.
    xyz_mm : (M, K, 3) the shown marker positions (NaN where the source is NaN).
    method : the selection method used.
    """

    indices: np.ndarray
    xyz_mm: np.ndarray
    method: str

    def __len__(self) -> int:
        return len(self.indices)


def frames_at(xyz_mm: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Marker positions at fractional frame indices by linear interpolation.

    ``xyz_mm`` (N, K, 3), ``indices`` (M,) in [0, N-1] -> (M, K, 3).  An integer index returns the
    recorded set exactly (its NaNs included, the neighbour's not)."""
    xyz = np.asarray(xyz_mm, dtype=np.float64)
    idx = np.asarray(indices, dtype=np.float64)
    whole = idx.astype(int)
    if np.array_equal(whole, idx):
        return xyz[whole]
    lo = np.clip(np.floor(idx).astype(int), 0, len(xyz) - 1)
    hi = np.minimum(lo + 1, len(xyz) - 1)
    w = (idx - lo)[:, None, None]
    mixed = xyz[lo] * (1.0 - w) + xyz[hi] * w
    return np.where(w == 0.0, xyz[lo], mixed)


def upsample_indices(n: int, m: int) -> np.ndarray:
    """(M,) fractional indices for M >= N: every recorded set appears once, at the output frame
    nearest its own time, and the frames between are evenly interpolated."""
    if n == 1:
        return np.zeros(m)
    anchors = np.rint(np.arange(n) * (m - 1) / (n - 1))  # strictly increasing because m > n
    return np.interp(np.arange(m), anchors, np.arange(n, dtype=np.float64))


def uniform_indices(n: int, m: int) -> np.ndarray:
    """(M,) evenly spaced integer indices including 0 and N-1 (M <= N)."""
    if m == 1:
        return np.array([(n - 1) // 2], dtype=np.float64)
    return np.rint(np.linspace(0.0, n - 1, m))


def mdc_indices(importance: np.ndarray, m: int) -> np.ndarray:
    """The paper's removal loop with s computed once: keep both ends and the M-2 inner sets of
    highest s; ties removed lowest index first.  ``importance`` (N,) -> (M,) float indices."""
    s = np.asarray(importance, dtype=np.float64)
    n = len(s)
    inner = np.arange(1, n - 1)
    inner_s = np.where(np.isnan(s[1:-1]), 0.0, s[1:-1])
    if m == 1:
        return np.array([inner[np.argmax(inner_s)] if n > 2 else 0], dtype=np.float64)
    order = np.argsort(inner_s, kind="stable")  # ascending s, ties by index: the removal order
    keep = np.ones(n, dtype=bool)
    keep[inner[order[: n - m]]] = False
    return np.flatnonzero(keep).astype(np.float64)


def _robust_scores(xyz: np.ndarray, prev: np.ndarray, t: np.ndarray, nxt: np.ndarray, floor_mm: float) -> np.ndarray:
    """Motion-weighted direction change of sets ``t`` (P,) between kept neighbours ``prev`` and
    ``nxt`` (P,): sum over markers of s^k (eq. 2 per marker) times max(0, min step - floor)."""
    a = xyz[t] - xyz[prev]  # (P, K, 3)
    b = xyz[nxt] - xyz[t]
    aa, bb, ab = np.sum(a * a, axis=-1), np.sum(b * b, axis=-1), np.sum(a * b, axis=-1)
    # |a x b| from Lagrange's identity: a score needs no better than ~1e-4 rad near 0 and pi
    theta = np.arctan2(np.sqrt(np.maximum(aa * bb - ab * ab, 0.0)), ab)
    weight = np.sqrt(np.minimum(aa, bb)) - floor_mm
    term = direction_change_per_marker(theta) * weight
    return np.sum(np.where(weight > 0, term, 0.0), axis=-1)  # NaN and static markers weigh nothing


def robust_indices(xyz_mm: np.ndarray, m: int, noise_floor_mm: float = ROBUST_NOISE_FLOOR_MM) -> np.ndarray:
    """Greedy removal by motion-weighted direction change, neighbours rescored after each removal.
    ``xyz_mm`` (N, K, 3) -> (M,) float indices (both ends kept when M >= 2)."""
    xyz = np.asarray(xyz_mm, dtype=np.float64)
    n = len(xyz)
    inner = np.arange(1, n - 1)
    score = np.full(n, np.inf)  # the ends are never removed
    score[inner] = _robust_scores(xyz, inner - 1, inner, inner + 1, noise_floor_mm)
    if m == 1:
        return np.array([inner[np.argmax(score[inner])] if n > 2 else 0], dtype=np.float64)
    kept = list(range(n))
    while len(kept) > m:
        pos = 1 + int(np.argmin(score[kept[1:-1]]))  # first of equal scores: lowest index
        score[kept[pos]] = np.inf
        del kept[pos]
        around = [p for p in (pos - 1, pos) if 0 < p < len(kept) - 1]
        if around:
            mid = np.array([kept[p] for p in around])
            score[mid] = _robust_scores(xyz, np.array([kept[p - 1] for p in around]), mid,
                                        np.array([kept[p + 1] for p in around]), noise_floor_mm)
    return np.asarray(kept, dtype=np.float64)


def segment_errors(xyz_mm: np.ndarray) -> np.ndarray:
    """Shape loss of every straight segment: E[a, b] (N, N), for a < b, the squared distance (mm^2,
    summed over markers and frames a+1 .. b-1) between the unit and the straight path from set a
    to set b; +inf elsewhere.  Prefix sums make it O(N^2 K).  Markers with a NaN anywhere in the
    unit are left out (all NaN: zeros)."""
    xyz = np.asarray(xyz_mm, dtype=np.float64)
    n = len(xyz)
    finite = np.isfinite(xyz).all(axis=(0, 2))
    x = xyz[:, finite].reshape(n, -1)
    x = x - x.mean(axis=0) if x.size else np.zeros((n, 1))
    t = np.arange(n, dtype=np.float64)
    p0 = np.vstack([np.zeros(x.shape[1]), np.cumsum(x, axis=0)])  # p0[i] = sum of x_t, t < i
    p1 = np.vstack([np.zeros(x.shape[1]), np.cumsum(t[:, None] * x, axis=0)])
    q = np.concatenate([[0.0], np.cumsum(np.sum(x * x, axis=1))])
    a, b = np.triu_indices(n, k=1)
    length = (b - a).astype(np.float64)
    s0, s1, sq = p0[b] - p0[a + 1], p1[b] - p1[a + 1], q[b] - q[a + 1]
    wx = (s1 - a[:, None] * s0) / length[:, None]  # sum of w_t x_t, w_t = (t - a) / (b - a)
    sw2 = (length - 1) * (2 * length - 1) / (6 * length)  # sum of w^2 = sum of (1 - w)^2
    sw1 = (length - 1) / 2  # sum of w = sum of (1 - w)
    xa, xb = x[a], x[b]
    err = (sq - 2 * (np.sum(xa * (s0 - wx), axis=1) + np.sum(xb * wx, axis=1))
           + np.sum(xa * xa, axis=1) * sw2 + 2 * np.sum(xa * xb, axis=1) * (sw1 - sw2) + np.sum(xb * xb, axis=1) * sw2)
    out = np.full((n, n), np.inf)
    out[a, b] = np.maximum(err, 0.0)
    return out


def duration_indices(
    xyz_mm: np.ndarray,
    m: int,
    max_lag_frames: float = DEFAULT_MAX_LAG_FRAMES,
    timing_weight_mm2: float = DEFAULT_TIMING_WEIGHT_MM2,
) -> np.ndarray:
    """Dynamic programming: M increasing indices from 0 to N-1, each within ``max_lag_frames`` of
    its ideal time j (N-1)/(M-1), minimising shape loss + ``timing_weight_mm2`` * lag^2.
    ``xyz_mm`` (N, K, 3) -> (M,) float indices.  Always feasible for ``max_lag_frames >= 0.5``."""
    if max_lag_frames < 0.5:
        raise InputError(
            f"max_lag_frames must be at least 0.5 source frames (got {max_lag_frames}): a smaller bound "
            "cannot always be met; use 0.5 or more"
        )
    xyz = np.asarray(xyz_mm, dtype=np.float64)
    n = len(xyz)
    if m == 1:
        return np.array([(n - 1) // 2], dtype=np.float64)
    ideal = np.arange(m) * (n - 1) / (m - 1)
    cands = [
        [i for i in range(int(np.ceil(c - max_lag_frames - 1e-9)), int(np.floor(c + max_lag_frames + 1e-9)) + 1)
         if 0 <= i < n]
        for c in ideal
    ]
    cands[0], cands[-1] = [0], [n - 1]
    errors = segment_errors(xyz)
    cost = {0: 0.0}
    back: list[dict[int, int]] = [{}]
    for j in range(1, m):
        new_cost: dict[int, float] = {}
        links: dict[int, int] = {}
        for i in cands[j]:
            lag_cost = timing_weight_mm2 * (i - ideal[j]) ** 2
            best = None
            for a, c in cost.items():
                if a < i:
                    total = c + errors[a, i] + lag_cost
                    if best is None or total < best:
                        best, links[i] = total, a
            if best is not None:
                new_cost[i] = best
        cost = new_cost
        back.append(links)
    path = [n - 1]
    for j in range(m - 1, 0, -1):
        path.append(back[j][path[-1]])
    return np.asarray(path[::-1], dtype=np.float64)


def select_frames(
    xyz_mm: np.ndarray,
    m: int,
    method: str = "mdc",
    *,
    importance: np.ndarray | None = None,
    max_lag_frames: float = DEFAULT_MAX_LAG_FRAMES,
    noise_floor_mm: float = ROBUST_NOISE_FLOOR_MM,
) -> SelectedFrames:
    """Choose the M frames an animation shows from one unit's N parameter sets.

    Parameters
    ----------
    xyz_mm : (N, K, 3) the unit's marker positions in mm (normalized head frame), NaN unmeasured.
    m : output frames, >= 0.
    method : "mdc" | "robust" | "uniform" | "duration" (see the module docstring).
    importance : (N,) the unit's stored direction change measure (eq. 2), used by "mdc"; computed
        from ``xyz_mm`` when omitted.
    max_lag_frames : "duration" only: bound on the played-back timing error, source frames.
    noise_floor_mm : "robust" only: motion below this is noise.

    Returns
    -------
    SelectedFrames with (M,) indices and (M, K, 3) positions.  M >= N adds interpolated frames.
    """
    xyz = np.asarray(xyz_mm, dtype=np.float64)
    if xyz.ndim != 3 or xyz.shape[2] != 3 or len(xyz) == 0:
        raise InputError(f"a unit must be an (N, K, 3) array with N >= 1 frames, got shape {xyz.shape}: "
                         "rebuild the database unit")
    if method not in METHODS:
        raise InputError(f"unknown frame selection {method!r}: use one of {', '.join(METHODS)}")
    m = int(m)
    if m < 0:
        raise InputError(f"cannot select {m} frames: the frame count must be 0 or more")
    n = len(xyz)
    if m >= n:
        idx = upsample_indices(n, m) if m > n else np.arange(n, dtype=np.float64)
    elif m == 0:
        idx = np.zeros(0)
    elif method == "uniform":
        idx = uniform_indices(n, m)
    elif method == "mdc":
        s = direction_change(xyz) if importance is None else np.asarray(importance, dtype=np.float64)
        if s.shape != (n,):
            raise InputError(f"importance has shape {s.shape} but the unit has {n} frames: rebuild the database")
        idx = mdc_indices(s, m)
    elif method == "robust":
        idx = robust_indices(xyz, m, noise_floor_mm)
    else:
        idx = duration_indices(xyz, m, max_lag_frames)
    return SelectedFrames(indices=idx, xyz_mm=frames_at(xyz, idx), method=method)


# --- section 7: measuring a selection honestly ------------------------------------------------

#: Markers whose distance is the lip aperture in the paper56 layout (inner contour, midline).
APERTURE_MARKERS = ("lip_inner_upper_c", "lip_inner_lower_c")


@dataclass(frozen=True)
class SelectionMetrics:
    """Both errors of a selection (NOTES.md section 7).

    range_loss_mm : range (max - min) of the signal over the unit minus its range over the
        shown frames; 0 keeps the extremes, NaN when the signal is all NaN.
    range_loss_frac : range_loss_mm / the unit's range (NaN for a constant signal).
    lag_rms_frames, lag_max_frames : played-back timing error in source frames: output frame j
        shows set idx_j while the speaker was at j (N-1)/(M-1).
    """

    range_loss_mm: float
    range_loss_frac: float
    lag_rms_frames: float
    lag_max_frames: float


def lip_aperture_mm(xyz_mm: np.ndarray, marker_names: list[str] | tuple[str, ...],
                    markers: tuple[str, str] = APERTURE_MARKERS) -> np.ndarray:
    """(N,) distance in mm between the two aperture markers of ``xyz_mm`` (N, K, 3)."""
    names = list(marker_names)
    missing = [name for name in markers if name not in names]
    if missing:
        raise InputError(f"the layout has no marker {missing[0]!r} for the lip aperture: name two lip markers")
    a, b = (names.index(name) for name in markers)
    xyz = np.asarray(xyz_mm, dtype=np.float64)
    return np.linalg.norm(xyz[:, a] - xyz[:, b], axis=-1)


def playback_lag_frames(indices: np.ndarray, n: int) -> np.ndarray:
    """(M,) shown set minus the speaker's position j (N-1)/(M-1), in source frames."""
    idx = np.asarray(indices, dtype=np.float64)
    m = len(idx)
    if m < 2:
        return idx - (n - 1) / 2.0
    return idx - np.arange(m) * (n - 1) / (m - 1)


def selection_metrics(signal: np.ndarray, selected: SelectedFrames) -> SelectionMetrics:
    """Shape and timing error of ``selected`` for a scalar ``signal`` (N,) of the unit (for
    example :func:`lip_aperture_mm`); the shown values are the signal at the selected indices
    (linearly interpolated at fractional ones)."""
    sig = np.asarray(signal, dtype=np.float64)
    n = len(sig)
    lag = playback_lag_frames(selected.indices, n)
    if not np.isfinite(sig).any() or len(selected) == 0:
        loss = frac = float("nan")
    else:
        shown = np.interp(selected.indices, np.arange(n), sig)
        full_range = float(np.nanmax(sig) - np.nanmin(sig))
        loss = full_range - float(np.nanmax(shown) - np.nanmin(shown)) if np.isfinite(shown).any() else float("nan")
        frac = loss / full_range if full_range > 0 else float("nan")
    return SelectionMetrics(
        range_loss_mm=loss,
        range_loss_frac=frac,
        lag_rms_frames=float(np.sqrt(np.mean(lag**2))) if len(lag) else float("nan"),
        lag_max_frames=float(np.max(np.abs(lag))) if len(lag) else float("nan"),
    )
