"""The paper's direction change measure (eq. 2): how sharply the markers turn at each frame.

For marker k with positions p_1 .. p_N in a unit, theta_t^k is the angle between the vectors
p_{t-1} -> p_t and p_t -> p_{t+1}, in [0, pi].  Eq. 2, read with a log base of (pi + 1) so the
measure lies in [0, 1] (NOTES.md section 3)::

    s_t^k = log_{pi+1}(theta_t^k + 1),   2 <= t <= N-1
    s_t   = prod_k s_t^k,                s_1 = s_N = 1

This is what the database stores as ``/units/<syllable>/importance`` and what the maximum
direction change selection ranks frames by.

Missing values: a NaN marker position, or a step shorter than ``min_step_mm`` (a marker that does
not move has no direction), gives a NaN angle.  NaN angles are *skipped* in the product (they carry
no information either way); a frame whose every angle is NaN gets s_t = 0 (nothing turned that we
could see).  A marker moving in a straight line gives s_t^k = 0 and so s_t = 0: that is the
paper's measure as written; ``synthesis.selection`` offers a robust variant.
"""

from __future__ import annotations

import math

import numpy as np

from db.errors import InputError

#: eq. 2: s = log_{DIRECTION_CHANGE_LOG_BASE}(theta + 1) maps theta in [0, pi] onto [0, 1].
DIRECTION_CHANGE_LOG_BASE = math.pi + 1.0
#: eq. 2: the first and last parameter sets are always kept: their measure is fixed at 1.
ENDPOINT_DIRECTION_CHANGE = 1.0
#: A step shorter than this (mm) counts as "did not move": no direction, NaN angle.  Numerical
#: zero only; genuinely small but real motion keeps its angle.
ZERO_STEP_MM = 1e-9


def _check_xyz(xyz_mm: np.ndarray) -> np.ndarray:
    xyz = np.asarray(xyz_mm, dtype=np.float64)
    if xyz.ndim != 3 or xyz.shape[2] != 3:
        raise InputError(
            f"marker positions must be an (N, K, 3) array in mm, got shape {xyz.shape}: "
            "pass one unit's xyz_mm (frames x markers x 3)"
        )
    return xyz


def direction_change_angles(xyz_mm: np.ndarray, min_step_mm: float = ZERO_STEP_MM) -> np.ndarray:
    """Angle theta_t^k between p_{t-1} -> p_t and p_t -> p_{t+1} for every frame and marker.

    Parameters
    ----------
    xyz_mm : (N, K, 3) marker positions in mm, NaN where not measured.
    min_step_mm : a step shorter than this has no direction (the angle is NaN).

    Returns
    -------
    theta_rad : (N, K) in [0, pi]; rows 0 and N-1 are NaN (no neighbour on one side); NaN where
        a position is NaN or either step is shorter than ``min_step_mm``.
    """
    xyz = _check_xyz(xyz_mm)
    n, k = xyz.shape[:2]
    theta = np.full((n, k), np.nan)
    if n < 3:
        return theta
    a = xyz[1:-1] - xyz[:-2]  # (N-2, K, 3) p_{t-1} -> p_t
    b = xyz[2:] - xyz[1:-1]  # (N-2, K, 3) p_t -> p_{t+1}
    # atan2(|a x b|, a . b) is accurate at every angle (arccos of the cosine is not near 0 and pi).
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.einsum("tki,tki->tk", a, b)
    with np.errstate(invalid="ignore"):
        inner = np.arctan2(cross, dot)
        moved = (np.linalg.norm(a, axis=-1) > min_step_mm) & (np.linalg.norm(b, axis=-1) > min_step_mm)
    theta[1:-1] = np.where(moved, inner, np.nan)  # NaN positions give NaN norms: not "moved"
    return theta


def direction_change_per_marker(theta_rad: np.ndarray) -> np.ndarray:
    """eq. 2, per marker: s_t^k = log_{pi+1}(theta_t^k + 1).  ``theta_rad`` (N, K) -> (N, K) in
    [0, 1], NaN where the angle is NaN."""
    theta = np.asarray(theta_rad, dtype=np.float64)
    return np.log1p(theta) / math.log(DIRECTION_CHANGE_LOG_BASE)


def direction_change(xyz_mm: np.ndarray, min_step_mm: float = ZERO_STEP_MM) -> np.ndarray:
    """The paper's direction change measure s_t of each frame (eq. 2), exactly as written.

    Parameters
    ----------
    xyz_mm : (N, K, 3) marker positions in mm of one unit, NaN where not measured.
    min_step_mm : see :func:`direction_change_angles`.

    Returns
    -------
    s : (N,) in [0, 1]; s[0] = s[N-1] = 1; inner frames are the product over markers of
        s_t^k, NaN angles skipped, 0 when every angle of the frame is NaN.
    """
    theta = direction_change_angles(xyz_mm, min_step_mm=min_step_mm)
    n = theta.shape[0]
    s = np.zeros(n)
    if n == 0:
        return s
    per_marker = direction_change_per_marker(theta[1:-1])  # (N-2, K)
    if per_marker.size:
        seen = np.isfinite(per_marker)
        prod = np.prod(np.where(seen, per_marker, 1.0), axis=1)
        s[1:-1] = np.where(seen.any(axis=1), prod, 0.0)
    s[0] = ENDPOINT_DIRECTION_CHANGE
    s[-1] = ENDPOINT_DIRECTION_CHANGE
    return s
