"""Frame selection: which of a unit's N recorded parameter sets the M animation frames show.

M comes from the syllable's duration and the output frame rate (M = round(duration * fps)).
Output frame j is played at the time the speaker was at source frame t_j = j (N-1)/(M-1) of the
unit (NOTES.md section 7).  Five methods:

``anchored`` (the default; docs/synthesis.md has the evidence) Every frame shows the unit at its
             own time t_j (interpolated between the two recorded sets around it), so the
             played-back timing error is zero; then the extremes of the key signals (the lip
             aperture's widest and narrowest pose, :func:`synthesis.face_measures.key_signals`)
             are moved onto their nearest frame when that is at most ``anchor_lag_s``
             (:data:`ANCHOR_MAX_LAG_S`, 30 ms, under the ~45 ms at which a viewer notices speech
             ahead of the picture) from it.  The first and last frame may be anchored too: a unit's
             extreme at its very edge is where the speaker's mouth is as the syllable starts or ends.
``mdc``      The paper's maximum direction change, as written: the measure s_t of eq. 2 is
             computed once on the full sequence (or taken from the database's ``importance``),
             then the set with the smallest s_t is removed until M remain; first and last are
             always kept.  s is not recomputed (the paper's text does not); ties (frequent: a
             straight-moving marker makes s_t = 0) are removed lowest index first.
``robust``   Direction change that survives static and straight-moving markers: the score of a
             frame is the sum over markers of s_t^k weighted by how far that marker moves around
             it, w = max(0, min(|p_t - p_prev|, |p_next - p_t|) - noise floor) in mm; after each
             removal the two neighbours are rescored against their new kept neighbours.
``uniform``  Evenly spaced recorded sets, the nearest to t_j (the baseline).
``duration`` Dynamic programming over kept recorded sets minimising the shape loss (squared
             distance, all markers, between the unit and the piecewise-linear path through the
             kept sets) under a hard bound on the timing error: frame j shows a set within
             ``max_lag_frames`` source frames of t_j.

When M >= N (slow speech) no frame is dropped: every recorded set is shown at the output frame
nearest its own time and the M - N extra frames are linear interpolations (fractional indices);
M == N is the identity.  NaN in gives NaN out.  Section 7's measures are in
:mod:`synthesis.selection_metrics`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from db.direction_change import direction_change
from db.errors import InputError
from synthesis.face_measures import principal_motion
from synthesis.robust_selection import ROBUST_NOISE_FLOOR_MM, robust_indices_many

METHODS = ("anchored", "mdc", "robust", "uniform", "duration")
#: The selection ``workbench synth`` and the GUI use (docs/synthesis.md: closest to the real speaker).
DEFAULT_SELECT = "anchored"
#: anchored: a key pose moves onto its nearest output frame when it is at most this far (s) from the
#: frame's own time.  Chosen on the Haskins EMA fixture F01 (every bound from 26 to 38 ms meets both
#: of docs/synthesis.md's criteria there); below the ~45 ms a viewer detects speech ahead of the
#: picture (ITU-R BT.1359).
ANCHOR_MAX_LAG_S = 0.030
#: Frame rate of the recorded units when the caller does not say (the paper's and the sample's).
DEFAULT_SOURCE_FPS = 25.0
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


def frame_times(n: int, m: int) -> np.ndarray:
    """(M,) t_j = j (N-1)/(M-1): where in the unit (source frames) the speaker is at output frame j.
    The product j (N-1) is taken before the division, so every t_j is the correctly rounded quotient:
    the last is exactly N-1 and a whole time is exactly whole (with the step (N-1)/(M-1) first,
    n=24, m=22 ended at 23.000000000000004, past the unit's last frame)."""
    if m == 1:
        return np.array([(n - 1) / 2.0])
    return np.arange(m) * float(n - 1) / (m - 1)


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


def anchored_indices(n: int, m: int, signals: np.ndarray, max_lag_frames: float) -> np.ndarray:
    """(M,) indices: each frame at its own time t_j, then the largest and smallest value of each
    signal of ``signals`` (S, N) (most important first) moved onto its nearest frame when that frame
    is at most ``max_lag_frames`` source frames from it, is not yet anchored and keeps the indices
    increasing."""
    t = frame_times(n, m)
    idx = t.copy()
    if m < 2 or n < 3:
        return idx
    spacing = (n - 1) / (m - 1)
    taken = np.zeros(m, dtype=bool)
    for sig in np.atleast_2d(np.asarray(signals, dtype=np.float64)):
        if not np.isfinite(sig).any():
            continue
        for p in (int(np.nanargmax(sig)), int(np.nanargmin(sig))):
            j = int(round(p / spacing))
            if taken[j] or idx[j] == p or abs(t[j] - p) > max_lag_frames + 1e-9:
                continue
            if (j > 0 and idx[j - 1] >= p) or (j < m - 1 and idx[j + 1] <= p):
                continue
            idx[j] = p
            taken[j] = True
    return idx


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


def robust_indices(xyz_mm: np.ndarray, m: int, noise_floor_mm: float = ROBUST_NOISE_FLOOR_MM) -> np.ndarray:
    """Greedy removal by motion-weighted direction change, neighbours rescored after each removal
    (:mod:`synthesis.robust_selection`).  ``xyz_mm`` (N, K, 3) -> (M,) float indices (both ends kept
    when M >= 2)."""
    return robust_indices_many([xyz_mm], [m], noise_floor_mm)[0]


@lru_cache(maxsize=64)
def _triples(n: int) -> tuple[np.ndarray, ...]:
    """Every (a, t, b) with a < t < b < n, the weight w = (t-a)/(b-a) and the pair's flat index a*n+b
    (:func:`segment_errors`)."""
    a, t, b = (g.ravel() for g in np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij"))
    keep = (a < t) & (t < b)
    a, t, b = a[keep], t[keep], b[keep]
    w = (t - a) / (b - a)
    for arr in (a, t, b, w):
        arr.flags.writeable = False
    return a, t, b, w, a * n + b


@lru_cache(maxsize=64)
def _no_segment(n: int) -> np.ndarray:
    """(N*N,) 0 where a < b (a segment), +inf elsewhere: the start of :func:`segment_errors`."""
    out = np.full((n, n), np.inf)
    out[np.triu_indices(n, k=1)] = 0.0
    out = out.ravel()
    out.flags.writeable = False
    return out


def segment_errors(xyz_mm: np.ndarray) -> np.ndarray:
    """Shape loss of every straight segment: E[a, b] (N, N), for a < b, the squared distance (mm^2,
    summed over markers and frames a+1 .. b-1) between the unit and the straight path from set a
    to set b; +inf elsewhere.  Computed from the Gram matrix of the frames (O(N^3) scalars after one
    O(N^2 K) product).  Markers with a NaN anywhere in the unit are left out (all NaN: zeros)."""
    xyz = np.asarray(xyz_mm, dtype=np.float64)
    n = len(xyz)
    finite = np.isfinite(xyz).all(axis=(0, 2))
    x = xyz[:, finite].reshape(n, -1)
    x = x - x.mean(axis=0) if x.size else np.zeros((n, 1))
    g = x @ x.T
    a, t, b, w, pair = _triples(n)
    v = 1.0 - w
    err = (g[t, t] + v * v * g[a, a] + w * w * g[b, b] - 2.0 * v * g[t, a] - 2.0 * w * g[t, b]
           + 2.0 * v * w * g[a, b])
    out = _no_segment(n) + np.bincount(pair, weights=np.maximum(err, 0.0), minlength=n * n)
    return out.reshape(n, n)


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
    ideal = frame_times(n, m).tolist()
    lo = [min(max(math.ceil(c - max_lag_frames - 1e-9), 0), n - 1) for c in ideal]
    hi = [min(max(math.floor(c + max_lag_frames + 1e-9), 0), n - 1) for c in ideal]
    lo[0], hi[0], lo[-1], hi[-1] = 0, 0, n - 1, n - 1
    errors = segment_errors(xyz).tolist()
    cost = {0: 0.0}
    back: list[dict[int, int]] = []
    for j in range(1, m):
        new_cost: dict[int, float] = {}
        links: dict[int, int] = {}
        for i in range(lo[j], hi[j] + 1):
            row = [(c + errors[a][i], a) for a, c in cost.items() if a < i]
            if row:
                best, links[i] = min(row)
                new_cost[i] = best + timing_weight_mm2 * (i - ideal[j]) ** 2
        cost = new_cost
        back.append(links)
    path = [n - 1]
    for j in range(m - 2, -1, -1):
        path.append(back[j][path[-1]])
    return np.asarray(path[::-1], dtype=np.float64)


@dataclass(frozen=True)
class UnitToSelect:
    """One unit of :func:`select_frames_each`: ``xyz_mm`` (N, K, 3), ``m`` output frames, and
    ``importance`` (N,) and ``key_signals`` (S, N) as :func:`select_frames` takes them."""

    xyz_mm: np.ndarray
    m: int
    importance: np.ndarray | None = None
    key_signals: np.ndarray | None = None


def select_frames(
    xyz_mm: np.ndarray,
    m: int,
    method: str = DEFAULT_SELECT,
    *,
    importance: np.ndarray | None = None,
    key_signals: np.ndarray | None = None,
    source_fps: float = DEFAULT_SOURCE_FPS,
    anchor_lag_s: float = ANCHOR_MAX_LAG_S,
    max_lag_frames: float = DEFAULT_MAX_LAG_FRAMES,
    noise_floor_mm: float = ROBUST_NOISE_FLOOR_MM,
) -> SelectedFrames:
    """Choose the M frames an animation shows from one unit's N parameter sets.

    Parameters
    ----------
    xyz_mm : (N, K, 3) the unit's marker positions in mm (normalized head frame), NaN unmeasured.
    m : output frames, >= 0.
    method : one of :data:`METHODS` (see the module docstring).
    importance : (N,) the unit's stored direction change measure (eq. 2), used by "mdc"; computed
        from ``xyz_mm`` when omitted.
    key_signals : (S, N) or (N,) "anchored" only: the signals whose extremes are kept
        (:func:`synthesis.face_measures.key_signals`); the unit's principal motion when omitted.
    source_fps : frame rate of the unit (the database's), for ``anchor_lag_s``.
    anchor_lag_s : "anchored" only: the most a key pose may be moved in time, s.
    max_lag_frames : "duration" only: bound on the played-back timing error, source frames.
    noise_floor_mm : "robust" only: motion below this is noise.

    Returns
    -------
    SelectedFrames with (M,) indices and (M, K, 3) positions.  M >= N adds interpolated frames.
    """
    return select_frames_each([UnitToSelect(xyz_mm, m, importance, key_signals)], method, source_fps=source_fps,
                              anchor_lag_s=anchor_lag_s, max_lag_frames=max_lag_frames,
                              noise_floor_mm=noise_floor_mm)[0]


def select_frames_each(
    units: Sequence[UnitToSelect],
    method: str = DEFAULT_SELECT,
    *,
    source_fps: float = DEFAULT_SOURCE_FPS,
    anchor_lag_s: float = ANCHOR_MAX_LAG_S,
    max_lag_frames: float = DEFAULT_MAX_LAG_FRAMES,
    noise_floor_mm: float = ROBUST_NOISE_FLOOR_MM,
) -> list[SelectedFrames]:
    """:func:`select_frames` for each of ``units`` (a sentence's), with the same settings: the same
    selections as one call per unit, every unit checked before any work.  "robust" removes from all
    the units together (:func:`synthesis.robust_selection.robust_indices_many`: one batch of array
    operations per removal step for the sentence instead of one per unit and step)."""
    units = [_checked(u, method) for u in units]
    indices: list[np.ndarray | None] = []
    for u in units:
        xyz, m, n = u.xyz_mm, u.m, len(u.xyz_mm)
        if m >= n:
            indices.append(upsample_indices(n, m) if m > n else np.arange(n, dtype=np.float64))
        elif m == 0:
            indices.append(np.zeros(0))
        elif method == "anchored":
            indices.append(anchored_indices(n, m, u.key_signals, anchor_lag_s * source_fps))
        elif method == "uniform":
            indices.append(uniform_indices(n, m))
        elif method == "mdc":
            indices.append(mdc_indices(u.importance, m))
        elif method == "duration":
            indices.append(duration_indices(xyz, m, max_lag_frames))
        else:
            indices.append(None)  # robust: below, all units together
    together = [i for i, idx in enumerate(indices) if idx is None]
    chosen = robust_indices_many([units[i].xyz_mm for i in together], [units[i].m for i in together], noise_floor_mm)
    for i, idx in zip(together, chosen):
        indices[i] = idx
    return [SelectedFrames(indices=idx, xyz_mm=frames_at(u.xyz_mm, idx), method=method)
            for u, idx in zip(units, indices)]


def _checked(unit: UnitToSelect, method: str) -> UnitToSelect:
    """``unit`` with a float (N, K, 3) array, an int M and what ``method`` needs of it (the
    importance for "mdc", the key signals (S, N) for "anchored"); InputError for bad input."""
    xyz = np.asarray(unit.xyz_mm, dtype=np.float64)
    if xyz.ndim != 3 or xyz.shape[2] != 3 or len(xyz) == 0:
        raise InputError(f"a unit must be an (N, K, 3) array with N >= 1 frames, got shape {xyz.shape}: "
                         "rebuild the database unit")
    if method not in METHODS:
        raise InputError(f"unknown frame selection {method!r}: use one of {', '.join(METHODS)}")
    m = int(unit.m)
    if m < 0:
        raise InputError(f"cannot select {m} frames: the frame count must be 0 or more")
    n = len(xyz)
    importance, signals = unit.importance, unit.key_signals
    if method == "anchored" and 0 < m < n:
        if signals is None:
            signals = principal_motion(xyz)
        signals = np.atleast_2d(np.asarray(signals, dtype=np.float64))
        if signals.shape[1] != n:
            raise InputError(f"key signals have {signals.shape[1]} samples but the unit has {n} frames: "
                             "compute them from the same unit")
    if method == "mdc" and 0 < m < n:
        importance = direction_change(xyz) if importance is None else np.asarray(importance, dtype=np.float64)
        if importance.shape != (n,):
            raise InputError(f"importance has shape {importance.shape} but the unit has {n} frames: "
                             "rebuild the database")
    return UnitToSelect(xyz, m, importance, signals)
