"""Triangulation of tracked markers from calibrated cameras.

For every frame and marker, from every camera that saw it (2 or 3 views):

1. Linear DLT on undistorted normalized coordinates, batched: all points
   seen by the same set of cameras are solved by one numpy SVD call.
2. Nonlinear refinement: Levenberg-Marquardt on the reprojection error in
   pixels through the full lens model (Jacobians from ``cv2.projectPoints``),
   vectorized over all points, a few iterations.
3. Outlier rejection: with 3 or more views, a view whose reprojection error
   exceeds ``outlier_px`` while the remaining views agree (all within
   ``outlier_px``) is dropped and the point solved again from the rest.  Views
   that still disagree (two views, or no agreeing subset) leave the point
   unmeasured: NaN, never a point that looks measured but is not.

:func:`without_views` solves points again without views known to be poor (a view that sees the
marker's surface at a grazing angle: :mod:`pipelines.geometry.facing`), where the views left
still agree.

NaN in ``uv_px`` means "not seen by that camera".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from db.progress import Progress, silent
from pipelines.geometry.cameras import CameraSet

#: Default outlier threshold, px: well above sub-pixel tracking noise, well
#: below a marker confused with its neighbour (markers are >= ~10 px apart).
OUTLIER_PX = 3.0
#: Levenberg-Marquardt iterations (DLT starts within a fraction of a pixel).
REFINE_ITERATIONS = 5
_LM_LAMBDA0 = 1e-3
#: Refinement stops when no point would move by more than this (mm).
CONVERGED_MM = 1e-7
#: A tracked position's one-sigma error (px, at the tracker's working size) that
#: :func:`point_uncertainty_mm` propagates when the point's own residual is smaller.
PIXEL_SIGMA_PX = 0.15


@dataclass(frozen=True, eq=False)
class Triangulation:
    """``xyz_mm`` (F, K, 3) world (front camera) mm, NaN where fewer than 2 good views;
    ``reproj_err_px`` (F, K) RMS reprojection error over the used views;
    ``per_view_err_px`` (C, F, K) each view's error against the final point
    (also for dropped views; NaN where not seen or no point); ``used`` (C, F, K)."""

    xyz_mm: np.ndarray
    reproj_err_px: np.ndarray
    per_view_err_px: np.ndarray
    used: np.ndarray


def _dlt(xy: np.ndarray, P: np.ndarray, use: np.ndarray, scale: float) -> np.ndarray:
    """Batched linear triangulation.  ``xy`` (C, N, 2) normalized, ``P`` (C, 3, 4)
    with translations divided by ``scale``, ``use`` (C, N); returns (N, 3) mm."""
    N = xy.shape[1]
    out = np.full((N, 3), np.nan)
    codes = (use.T * (1 << np.arange(use.shape[0]))).sum(1)
    for code in np.unique(codes):
        cams = [c for c in range(use.shape[0]) if code >> c & 1]
        if len(cams) < 2:
            continue
        idx = np.flatnonzero(codes == code)
        rows = []
        for c in cams:
            x, y = xy[c, idx, 0:1], xy[c, idx, 1:2]
            rows.append(x * P[c, 2] - P[c, 0])
            rows.append(y * P[c, 2] - P[c, 1])
        A = np.stack(rows, axis=1)  # (n, 2V, 4): A @ [X, 1] = 0
        A /= np.linalg.norm(A, axis=2, keepdims=True)
        # inhomogeneous DLT (Hartley & Zisserman 12.2): X4 = 1, least squares through the
        # 3 x 3 normal equations, batched (an order of magnitude faster than batched SVD)
        M, b = A[:, :, :3], -A[:, :, 3]
        MtM = np.matmul(M.transpose(0, 2, 1), M)
        Mtb = np.matmul(M.transpose(0, 2, 1), b[..., None])
        good = np.abs(np.linalg.det(MtM)) > 1e-12
        out[idx[good]] = np.linalg.solve(MtM[good], Mtb[good])[..., 0] * scale
    return out


def _residuals(cameras: CameraSet, xyz: np.ndarray, uv: np.ndarray, use: np.ndarray):
    """Pixel residuals (C, N, 2), Jacobians d(uv)/d(xyz) (C, N, 2, 3) (both 0 where unused) and
    cost (N,): the sum of squared residuals, inf where a used view sees the point behind it."""
    C, N = use.shape
    res = np.zeros((C, N, 2))
    J = np.zeros((C, N, 2, 3))
    behind = np.zeros(N, dtype=bool)
    finite = np.all(np.isfinite(xyz), axis=1)
    for c, cam in enumerate(cameras):
        m = use[c] & finite
        front = cam.to_camera(xyz[m])[:, 2] > 0
        behind[np.flatnonzero(m)[~front]] = True
        m[m] = front
        if not np.any(m):
            continue
        pred, J[c, m] = cam.project_with_jacobian(xyz[m])
        res[c, m] = pred - uv[c, m]
    cost = np.where(behind, np.inf, (res ** 2).sum((0, 2)))
    return res, J, cost


def _refine(cameras: CameraSet, xyz: np.ndarray, uv: np.ndarray, use: np.ndarray, iterations: int) -> np.ndarray:
    """Per-point Levenberg-Marquardt on the pixel reprojection error, vectorized over points."""
    xyz = xyz.copy()
    lam = np.full(len(xyz), _LM_LAMBDA0)
    res, J, cost = _residuals(cameras, xyz, uv, use)
    for _ in range(iterations):
        JtJ = (J[..., :, None] * J[..., None, :]).sum(axis=(0, 2))  # (N, 3, 3)
        Jtr = (J * res[..., None]).sum(axis=(0, 2))  # (N, 3)
        trace = np.trace(JtJ, axis1=1, axis2=2)
        ok = np.isfinite(cost) & (trace > 0)
        A = JtJ[ok] + (lam[ok] * trace[ok] / 3.0)[:, None, None] * np.eye(3)
        step = np.zeros_like(xyz)
        step[ok] = -np.linalg.solve(A, Jtr[ok][..., None])[..., 0]
        if not np.any(np.abs(step) > CONVERGED_MM):
            break
        trial = xyz + step
        res_t, J_t, cost_t = _residuals(cameras, trial, uv, use)
        better = ok & (cost_t < cost)
        xyz[better] = trial[better]
        res[:, better], J[:, better], cost[better] = res_t[:, better], J_t[:, better], cost_t[better]
        lam = np.where(better, lam * 0.3, lam * 10.0)
    return xyz


def _solve(cameras, xy, uv, use, P, scale, iterations) -> np.ndarray:
    """DLT + refinement (N, 3) mm for the points with >= 2 views in ``use`` (NaN for the others)."""
    return _refine(cameras, _dlt(xy, P, use, scale), uv, use, iterations)


def _projections(cameras: CameraSet) -> tuple[np.ndarray, float]:
    """The DLT's projection matrices (C, 3, 4), translations divided by the rig's size (mm), and that size."""
    centres = np.array([cam.centre_mm for cam in cameras])
    scale = max(float(np.linalg.norm(centres - centres.mean(0), axis=1).max()), 1.0)
    return np.stack([np.column_stack([cam.R, cam.t_mm / scale]) for cam in cameras]), scale


def _view_errors(cameras: CameraSet, xyz: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Reprojection error (C, N) px of every observation against ``xyz`` (NaN if unseen/no point)."""
    return np.stack([np.linalg.norm(cam.project(xyz) - uv[c], axis=1) for c, cam in enumerate(cameras)])


def triangulate(uv_px: np.ndarray, cameras: CameraSet, outlier_px: float = OUTLIER_PX,
                iterations: int = REFINE_ITERATIONS, progress: Progress = silent) -> Triangulation:
    """Triangulate ``uv_px`` (C, F, K, 2) (NaN = not seen) with the calibrated ``cameras``.

    See the module docstring.  Returns a :class:`Triangulation`; a marker with
    fewer than 2 views, or whose views disagree by more than ``outlier_px``,
    is NaN in that frame."""
    uv = np.asarray(uv_px, dtype=np.float64)
    if uv.ndim != 4 or uv.shape[-1] != 2 or uv.shape[0] != len(cameras):
        raise ValueError(f"uv_px must be (C={len(cameras)}, F, K, 2), got {uv.shape}")
    if not outlier_px > 0:
        raise ValueError(f"outlier_px must be positive, got {outlier_px}")
    C, F, K, _ = uv.shape
    stage = "triangulating"
    progress(stage, 0, 3)
    flat = uv.reshape(C, F * K, 2)
    seen = np.all(np.isfinite(flat), axis=2)
    xy = np.stack([cam.undistort_points(flat[c]) for c, cam in enumerate(cameras)])
    seen &= np.all(np.isfinite(xy), axis=2)
    P, scale = _projections(cameras)

    used = seen.copy()
    xyz = _solve(cameras, xy, flat, used, P, scale, iterations)
    progress(stage, 1, 3)
    err = np.where(used, _view_errors(cameras, xyz, flat), np.nan)

    # outlier rejection: leave one view out while views disagree and >= 3 remain
    while True:
        bad = np.any(used & (np.nan_to_num(err, nan=np.inf) > outlier_px), axis=0) & (used.sum(0) >= 3)
        if not np.any(bad):
            break
        idx = np.flatnonzero(bad)
        best_rms = np.full(len(idx), np.inf)
        best_xyz = np.full((len(idx), 3), np.nan)
        best_use = used[:, idx].copy()
        for c in range(C):
            cand = used[:, idx].copy()
            cand[c] = False
            has = used[c, idx]
            if not np.any(has):
                continue
            sub = idx[has]
            p = _solve(cameras, xy[:, sub], flat[:, sub], cand[:, has], P, scale, iterations)
            e = np.where(cand[:, has], _view_errors(cameras, p, flat[:, sub]), np.nan)
            agree = np.all(~cand[:, has] | (e <= outlier_px), axis=0)
            rms = np.sqrt((np.where(cand[:, has], e, 0.0) ** 2).sum(0) / cand[:, has].sum(0))
            rms = np.where(agree, rms, np.inf)
            win = rms < best_rms[has]
            pos = np.flatnonzero(has)[win]
            best_rms[pos], best_xyz[pos], best_use[:, pos] = rms[win], p[win], cand[:, has][:, win]
        found = np.isfinite(best_rms)
        # no agreeing subset: the point is not measured
        used[:, idx[~found]] = False
        xyz[idx[~found]] = np.nan
        xyz[idx[found]] = best_xyz[found]
        used[:, idx[found]] = best_use[:, found]
        err = np.where(used, _view_errors(cameras, xyz, flat), np.nan)
    progress(stage, 2, 3)

    # two views that disagree, or fewer than two views: not measured
    disagree = np.any(used & ~(err <= outlier_px), axis=0)
    lost = disagree | (used.sum(0) < 2) | ~np.all(np.isfinite(xyz), axis=1)
    xyz[lost] = np.nan
    used[:, lost] = False
    all_err = np.where(seen, _view_errors(cameras, xyz, flat), np.nan)
    with np.errstate(invalid="ignore"):
        rms = np.sqrt(np.nansum(np.where(used, all_err, 0.0) ** 2, axis=0) / used.sum(0))
    rms[lost] = np.nan
    progress(stage, 3, 3)
    return Triangulation(
        xyz_mm=xyz.reshape(F, K, 3),
        reproj_err_px=rms.reshape(F, K),
        per_view_err_px=all_err.reshape(C, F, K),
        used=used.reshape(C, F, K),
    )


def without_views(result: Triangulation, uv_px: np.ndarray, cameras: CameraSet, leave_out: np.ndarray,
                  outlier_px: float = OUTLIER_PX, iterations: int = REFINE_ITERATIONS) -> Triangulation:
    """``result`` (of :func:`triangulate` on the same ``uv_px (C, F, K, 2)``) with the views
    ``leave_out (C, F, K)`` left out of its points: a point is solved again from its other used views
    where at least two remain and all of them agree within ``outlier_px``; every other point is kept
    as it was (a view is never left out at the cost of a point).  ``per_view_err_px`` still reports
    the left-out view's error against the new point."""
    uv = np.asarray(uv_px, dtype=np.float64)
    C, F, K, _ = uv.shape
    flat = uv.reshape(C, F * K, 2)
    used = result.used.reshape(C, F * K)
    cand = used & ~np.asarray(leave_out, bool).reshape(C, F * K)
    idx = np.flatnonzero((cand != used).any(axis=0) & (cand.sum(axis=0) >= 2))
    xyz = result.xyz_mm.reshape(F * K, 3).copy()
    rms = result.reproj_err_px.reshape(F * K).copy()
    all_err = result.per_view_err_px.reshape(C, F * K).copy()
    used = used.copy()
    if len(idx):
        sub = flat[:, idx]
        xy = np.stack([cam.undistort_points(sub[c]) for c, cam in enumerate(cameras)])
        P, scale = _projections(cameras)
        use = cand[:, idx]
        p = _solve(cameras, xy, sub, use, P, scale, iterations)
        e = _view_errors(cameras, p, sub)
        agree = np.all(~use | (e <= outlier_px), axis=0) & np.all(np.isfinite(p), axis=1)
        win = idx[agree]
        xyz[win], used[:, win] = p[agree], use[:, agree]
        seen = np.all(np.isfinite(sub[:, agree]), axis=2)
        all_err[:, win] = np.where(seen, e[:, agree], np.nan)
        rms[win] = np.sqrt((np.where(use[:, agree], e[:, agree], 0.0) ** 2).sum(0) / use[:, agree].sum(0))
    return Triangulation(xyz.reshape(F, K, 3), rms.reshape(F, K), all_err.reshape(C, F, K), used.reshape(C, F, K))


def point_uncertainty_mm(cameras: CameraSet, xyz_mm: np.ndarray, used: np.ndarray, reproj_err_px: np.ndarray,
                         sigma_px: float | np.ndarray = PIXEL_SIGMA_PX) -> np.ndarray:
    """(F, K) one-sigma 3D uncertainty (mm) of triangulated points ``xyz_mm (F, K, 3)`` made from
    the views ``used (C, F, K)``: each view's pixel error (the larger of its ``sigma_px``, one figure
    or one per view ``(C, F, K)``, and the point's own RMS residual ``reproj_err_px (F, K)``) carried
    through the views' projection Jacobians, ``sqrt(trace((J^T W J)^-1))`` with ``W`` the views'
    ``1 / sigma^2``.  Two views meeting at a narrow angle, a marker whose views disagree, or a view
    trusted less (a larger ``sigma_px``) give a larger figure; NaN where there is no point."""
    xyz = np.asarray(xyz_mm, float)
    F, K = xyz.shape[:2]
    C = len(cameras)
    flat, use = xyz.reshape(-1, 3), np.asarray(used, bool).reshape(C, -1)
    ok = np.isfinite(flat).all(axis=1) & (use.sum(axis=0) >= 2)
    out = np.full(F * K, np.nan)
    if not ok.any():
        return out.reshape(F, K)
    _, J, _ = _residuals(cameras, flat[ok], np.zeros((C, int(ok.sum()), 2)), use[:, ok])
    view_sigma = np.broadcast_to(np.asarray(sigma_px, float), (C, F, K)).reshape(C, -1)[:, ok]
    sigma = np.maximum(view_sigma, np.nan_to_num(np.asarray(reproj_err_px, float).ravel()[ok])[None])
    jtj = np.einsum("cn,cnai,cnaj->nij", 1.0 / sigma ** 2, J, J)  # unused views: J = 0
    with np.errstate(invalid="ignore"):
        trace = np.trace(np.linalg.pinv(jtj), axis1=1, axis2=2)
    out[ok] = np.sqrt(np.maximum(trace, 0.0))
    return out.reshape(F, K)
