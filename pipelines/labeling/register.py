"""Labeling, step 2: register the layout's neutral template to the views.

A rigid pose on the 2D detections of all views (iteratively reweighted Gauss-Newton with one-to-one
assignment per view and a shrinking gate) from several starts around "facing the front camera" (the
lips are a repetitive ring: one start can slide by a marker), the best kept; then an affine fit (the
speaker's proportions) and a smooth non-rigid correction on the 3D candidates.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipelines.labeling.views import Views, hungarian

#: Head frame -> front camera frame when the speaker faces the front camera (y up -> down, z out of the face).
HEAD_FACING_FRONT = np.diag([1.0, -1.0, -1.0])
#: Pose fit on the 2D detections: gates (px) from coarse to fine, Gauss-Newton iterations per gate.
POSE_GATES_PX = (40.0, 20.0, 10.0, 5.0, 3.0)
POSE_ITERATIONS = 3
#: Pose starts: head yaw and pitch offsets from facing the front camera (deg); face points' weight.
START_YAW_DEG = (-16.0, -8.0, 0.0, 8.0, 16.0)
START_PITCH_DEG = (-10.0, 0.0, 10.0)
FACE_WEIGHT = 3.0
#: Non-rigid refinement: each marker moves by the Gaussian-weighted (DEFORM_SIGMA_MM, over layout
#: distances) mean residual of its assigned neighbours, shrunk by DEFORM_PRIOR (weight of "no move").
DEFORM_SIGMA_MM = 6.0
DEFORM_PRIOR = 0.5
DEFORM_ROUNDS = 3
#: Scale of the fit is kept within this range (a face is a face).
SCALE_RANGE = (0.75, 1.35)
#: A marker faces a camera when cos(outward normal, direction to the camera) exceeds this.  The
#: outward normal is estimated from HEAD_CENTRE_MM (head frame) to the marker.
VISIBLE_COS = 0.1
HEAD_CENTRE_MM = np.array([0.0, -40.0, 0.0])


def _rotation(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """Head-frame rotation by yaw (about y) then pitch (about x)."""
    a, b = np.radians(yaw_deg), np.radians(pitch_deg)
    yaw = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    pitch = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    return yaw @ pitch


def _pose_terms(v: Views, template: np.ndarray, weight: np.ndarray, rot: np.ndarray, t: np.ndarray,
                scale: float, gate_px: float):
    """Project the posed template into every view, match each marker facing the camera to its nearest
    detection within ``gate_px``; returns the Gauss-Newton terms (7x7, 7) of the pose update
    (rotation increment, translation, log scale) and the inlier count and squared residual sum."""
    x0 = scale * (template - template.mean(axis=0)) @ rot.T  # about the centroid: t is its position
    xyz = x0 + t
    normals = (template - HEAD_CENTRE_MM) @ rot.T
    jac_pose = np.zeros((len(template), 3, 7))
    jac_pose[:, 0, 1], jac_pose[:, 0, 2] = x0[:, 2], -x0[:, 1]  # d(w x X0)/dw = -[X0]x
    jac_pose[:, 1, 0], jac_pose[:, 1, 2] = -x0[:, 2], x0[:, 0]
    jac_pose[:, 2, 0], jac_pose[:, 2, 1] = x0[:, 1], -x0[:, 0]
    jac_pose[:, :, 3:6] = np.eye(3)
    jac_pose[:, :, 6] = x0
    h, g, inliers, sq = np.zeros((7, 7)), np.zeros(7), 0, 0.0
    for c, cam in enumerate(v.cams):
        to_cam = cam.centre_mm - xyz
        faces = (normals * to_cam).sum(axis=1) / np.linalg.norm(normals, axis=1) / np.linalg.norm(to_cam, axis=1)
        vis = np.flatnonzero(faces > VISIBLE_COS)
        if v.trees[c] is None or len(vis) == 0:
            continue
        proj, jac = cam.project_with_jacobian(xyz[vis])
        idx = hungarian(proj, v.uv[c], np.zeros(len(v.uv[c])), gate=gate_px)  # one-to-one: no collapse
        ok = idx >= 0
        if not ok.any():
            continue
        dist = np.where(ok, np.linalg.norm(v.uv[c][np.maximum(idx, 0)] - proj, axis=1), np.inf)
        r = v.uv[c][idx[ok]] - proj[ok]
        j = jac[ok] @ jac_pose[vis[ok]]  # (n, 2, 7)
        w = weight[vis[ok]] * np.minimum(1.0, (gate_px / 3) / np.maximum(dist[ok], 1e-9))  # Huber
        h += np.einsum("n,nai,naj->ij", w, j, j)
        g += np.einsum("n,nai,na->i", w, j, r)
        inliers += int(ok.sum())
        sq += float((dist[ok] ** 2).sum())
    return h, g, inliers, sq


def _fit_pose(v: Views, template: np.ndarray, weight: np.ndarray, rot: np.ndarray, t: np.ndarray,
              gates: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Iteratively reweighted Gauss-Newton of the rigid pose on the 2D detections of every view, with a
    shrinking gate (scale held at 1: the affine step fits size); returns rot, t, scale and a score
    (inliers minus normalized residual)."""
    scale = 1.0
    for gate in gates:
        for _ in range(POSE_ITERATIONS):
            h, g, n, _ = _pose_terms(v, template, weight, rot, t, scale, gate)
            if n < 4:
                return rot, t, scale, -np.inf
            h[6], h[:, 6], g[6], h[6, 6] = 0.0, 0.0, 0.0, 1.0  # scale held at 1: depth and size trade off
            step = np.linalg.solve(h + 1e-6 * np.trace(h) * np.eye(7), g)
            rot = cv2.Rodrigues(step[:3])[0] @ rot
            t = t + step[3:6]
            scale = float(np.clip(scale * np.exp(step[6]), *SCALE_RANGE))
    _, _, n, sq = _pose_terms(v, template, weight, rot, t, scale, gates[-1])
    return rot, t, scale, n - sq / gates[-1] ** 2


def register(v: Views, template: np.ndarray, rigid: np.ndarray, cloud: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fit the template (K, 3) to the views: a similarity pose on the 2D detections of all views from
    several starts around "facing the front camera" (the lips are a repetitive ring: one start can
    slide by a marker), the best kept; then an affine fit and a smooth non-rigid correction on the 3D
    candidates ``cloud (N, 3)`` with one-to-one assignment.  Returns the fitted template (K, 3) and the
    linear part of the fit (3, 3), for normals.  ``rigid (K,)`` markers (sparse, distinctive face
    points) weigh FACE_WEIGHT."""
    weight = np.where(rigid, FACE_WEIGHT, 1.0)
    front = v.uv[0] if len(v.uv[0]) else np.vstack([u for u in v.uv if len(u)])
    depth = float(np.median(v.cams[0].to_camera(cloud)[:, 2]))  # the candidates crowd on the face
    ray = v.cams[0].ray(np.median(front, axis=0))[1]
    best = (None, None, 1.0, -np.inf)
    for yaw in START_YAW_DEG:
        for pitch in START_PITCH_DEG:
            rot = HEAD_FACING_FRONT @ _rotation(yaw, pitch)
            t = v.cams[0].centre_mm + ray * depth / (v.cams[0].R @ ray)[2]
            fit = _fit_pose(v, template, weight, rot, t, POSE_GATES_PX)
            if fit[3] > best[3]:
                best = fit
    rot, t, scale, _ = best
    fitted = scale * (template - template.mean(axis=0)) @ rot.T + t
    linear = scale * rot
    for _ in range(2):  # affine: the speaker's proportions
        assign = hungarian(fitted, cloud, np.zeros(len(cloud)))
        ok = assign >= 0
        if ok.sum() < 6:
            break
        src = np.hstack([template[ok], np.ones((ok.sum(), 1))])
        sw = np.sqrt(weight[ok])[:, None]
        aff, *_ = np.linalg.lstsq(src * sw, cloud[assign[ok]] * sw, rcond=None)
        fitted = np.hstack([template, np.ones((len(template), 1))]) @ aff
        linear = aff[:3].T
    d2 = ((template[:, None] - template[None]) ** 2).sum(-1)
    near = np.exp(-d2 / (2 * DEFORM_SIGMA_MM**2))
    np.fill_diagonal(near, 0.0)  # leave-one-out: a marker is predicted from its neighbours only
    for _ in range(DEFORM_ROUNDS):  # smooth non-rigid part: this face is not the layout's
        assign = hungarian(fitted, cloud, np.zeros(len(cloud)))
        ok = assign >= 0
        resid = np.where(ok[:, None], cloud[np.maximum(assign, 0)] - fitted, 0.0)
        w = near * ok[None]
        fitted = fitted + (w @ resid) / (w.sum(axis=1) + DEFORM_PRIOR)[:, None]
    return fitted, linear


