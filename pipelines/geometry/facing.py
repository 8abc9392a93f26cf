"""Which views face a marker: its surface normal from its layout neighbours, and views seeing it edge-on
left out of its 3D point.

A marker is a disc on the skin.  A camera that sees the skin around it at a grazing angle sees the disc
foreshortened to a sliver, or not at all (the lip turns away from the side cameras), and its tracker then
follows the sliver's edge or something dark near it: a position that agrees with the other views within
the outlier distance, yet pulls the point off by a few tenths of a millimetre.  Nothing in one view tells
this apart from a good position; the geometry does:

1. the marker's surface normal in a frame is the direction of least spread of its neighbours' positions
   in that frame (the :data:`NORMAL_NEIGHBOURS` nearest markers of the layout's neutral face, and the
   marker itself: a plane fitted to them), turned towards the cameras;
2. a view whose direction to the marker is more than :data:`MAX_VIEW_ANGLE_DEG` from that normal is left
   out of the point (:func:`pipelines.geometry.triangulation.without_views`) when the point has another
   two views and they agree; otherwise the point is kept as it was, never lost for it;
3. a view kept though edge-on (:func:`edge_on_views`) is trusted to :data:`EDGE_ON_SIGMA_PX` in the
   point's uncertainty (:func:`pipelines.geometry.triangulation.point_uncertainty_mm`), not to a facing
   view's sub-pixel error.

NaN in, NaN out: a marker without a point, or with fewer than :data:`MIN_PLANE_POINTS` neighbours
measured, has no normal, and its views are all kept.
"""

from __future__ import annotations

import numpy as np

from db.progress import Progress, silent
from pipelines.geometry.cameras import CameraSet
from pipelines.geometry.triangulation import OUTLIER_PX, Triangulation, triangulate, without_views

#: Layout neighbours in the plane fitted for a marker's normal: 8 spans a lip marker's own ring and
#: the rings beside it (the normals of 6 or of the frame's own nearest markers did as well or worse on
#: the held-out speakers, docs/geometry.md).
NORMAL_NEIGHBOURS = 8
#: Fewer measured points than this (the marker included) fit no plane worth a normal.
MIN_PLANE_POINTS = 4
#: A view farther than this from a marker's normal sees the disc at less than half its width
#: (cos 60 deg) and is left out where two other views agree.  The normal from the neighbours is a
#: plane's, not the disc's own (degrees off on the curved lips), so the limit sits below the angle at
#: which the synthetic cameras stop seeing a disc (70 deg): on the held-out speakers 90-95 % of the views that
#: cannot see their marker lie beyond 60 deg, and 3-5 % of those that can (docs/geometry.md).
MAX_VIEW_ANGLE_DEG = 60.0
#: The one-sigma error (px, at the tracker's working size) of a view kept though it sees its marker
#: edge-on (the point has no other two views that agree): ten times a facing view's
#: (:data:`pipelines.geometry.triangulation.PIXEL_SIGMA_PX`).  Views that cannot see their marker are
#: 0.35-0.44 px off at the median and 2.1-3.2 px at p95 on the held-out speakers, and the two-view
#: points made with an edge-on one 0.8-4.6 mm at the median; with 1.5 px 67-100 % of those are within
#: twice their uncertainty (15-34 % with 0.15 px) and most exceed synthesis's bound for a doubtful
#: point (docs/geometry.md).
EDGE_ON_SIGMA_PX = 1.5


def layout_neighbours(neutral_mm: np.ndarray, count: int = NORMAL_NEIGHBOURS) -> np.ndarray:
    """(K, count + 1) layout indices: each marker itself, then its ``count`` nearest markers on the
    layout's neutral face ``neutral_mm (K, 3)``; -1 where there are fewer, or the marker has no
    position (a NaN row: then the whole row is -1)."""
    neutral = np.asarray(neutral_mm, float)
    K = len(neutral)
    d = np.linalg.norm(neutral[:, None] - neutral[None], axis=-1)
    d = np.where(np.isfinite(d), d, np.inf)
    np.fill_diagonal(d, -1.0)  # the marker itself first
    order = np.argsort(d, axis=1, kind="stable")[:, :count + 1]
    near = np.take_along_axis(d, order, axis=1)
    out = np.where(np.isfinite(near), order, -1)
    out[~np.isfinite(neutral).all(axis=1)] = -1
    if count + 1 > K:
        out = np.pad(out, ((0, 0), (0, count + 1 - K)), constant_values=-1)
    return out


def marker_normals(xyz_mm: np.ndarray, neighbours: np.ndarray, toward_mm: np.ndarray) -> np.ndarray:
    """(F, K, 3) unit surface normals of the markers ``xyz_mm (F, K, 3)``: the least-spread direction of
    the points ``neighbours (K, n)`` (:func:`layout_neighbours`) of the same frame, turned to face the
    point ``toward_mm (3,)`` (the cameras' mean centre).  NaN where the marker has no point or fewer
    than :data:`MIN_PLANE_POINTS` of its neighbours have one."""
    xyz = np.asarray(xyz_mm, float)
    nb = np.asarray(neighbours, int)
    pts = np.where((nb >= 0)[None, :, :, None], xyz[:, np.maximum(nb, 0)], np.nan)  # (F, K, n, 3)
    ok = np.isfinite(pts).all(axis=-1)
    count = ok.sum(axis=-1)
    centred = np.where(ok[..., None], pts, 0.0)
    mean = centred.sum(axis=2) / np.maximum(count, 1)[..., None]
    dev = np.where(ok[..., None], pts - mean[:, :, None], 0.0)
    cov = np.einsum("fkni,fknj->fkij", dev, dev)
    good = (count >= MIN_PLANE_POINTS) & np.isfinite(xyz).all(axis=-1)
    cov[~good] = np.eye(3)
    normal = np.linalg.eigh(cov)[1][..., 0]  # eigenvalues ascending: the least spread first
    away = (normal * (np.asarray(toward_mm, float) - xyz)).sum(axis=-1) < 0
    normal = np.where(away[..., None], -normal, normal)
    normal[~good] = np.nan
    return normal


def view_angles_deg(cameras: CameraSet, xyz_mm: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(C, F, K) angle (deg) between each marker's normal ``normals (F, K, 3)`` and the direction from
    its point ``xyz_mm (F, K, 3)`` to each camera's centre; NaN where either is NaN."""
    xyz, n = np.asarray(xyz_mm, float), np.asarray(normals, float)
    out = []
    for cam in cameras:
        to_cam = cam.centre_mm - xyz
        to_cam = to_cam / np.linalg.norm(to_cam, axis=-1, keepdims=True)
        out.append(np.degrees(np.arccos(np.clip((n * to_cam).sum(axis=-1), -1.0, 1.0))))
    return np.stack(out)


def facing_angles_deg(cameras: CameraSet, xyz_mm: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """(C, F, K) :func:`view_angles_deg` of the points ``xyz_mm (F, K, 3)`` against the normals their
    ``neighbours`` give, turned towards the cameras' mean centre."""
    toward = np.mean([cam.centre_mm for cam in cameras], axis=0)
    return view_angles_deg(cameras, xyz_mm, marker_normals(xyz_mm, neighbours, toward))


def edge_on_views(cameras: CameraSet, xyz_mm: np.ndarray, used: np.ndarray, neighbours: np.ndarray,
                  max_angle_deg: float = MAX_VIEW_ANGLE_DEG) -> np.ndarray:
    """(C, F, K) bool: the views ``used (C, F, K)`` for the points ``xyz_mm (F, K, 3)`` that see their
    marker more than ``max_angle_deg`` from its normal (from ``neighbours``, :func:`layout_neighbours`);
    False where the marker has no normal."""
    return np.asarray(used, bool) & (facing_angles_deg(cameras, xyz_mm, neighbours) > max_angle_deg)


def worst_edge_on(cameras: CameraSet, xyz_mm: np.ndarray, used: np.ndarray, neighbours: np.ndarray,
                  max_angle_deg: float = MAX_VIEW_ANGLE_DEG) -> np.ndarray:
    """(C, F, K) bool: per point with at least three views ``used``, its one view farthest from the
    marker's normal when that is beyond ``max_angle_deg`` (as :func:`edge_on_views`)."""
    used = np.asarray(used, bool)
    angles = facing_angles_deg(cameras, xyz_mm, neighbours)
    angle = np.where(used & np.isfinite(angles), angles, -np.inf)
    worst = np.argmax(angle, axis=0)
    leave = (np.max(angle, axis=0) > max_angle_deg) & (used.sum(axis=0) >= 3)
    return (np.arange(len(used))[:, None, None] == worst[None]) & leave[None]


def triangulate_facing(uv_px: np.ndarray, cameras: CameraSet, neighbours: np.ndarray,
                       outlier_px: float = OUTLIER_PX, max_angle_deg: float = MAX_VIEW_ANGLE_DEG,
                       progress: Progress = silent) -> Triangulation:
    """:func:`~pipelines.geometry.triangulation.triangulate` ``uv_px (C, F, K, 2)``, then each point
    again without the view that sees its marker edge-on (the module docstring); ``neighbours (K, n)``
    from :func:`layout_neighbours`."""
    first = triangulate(uv_px, cameras, outlier_px=outlier_px, progress=progress)
    leave = worst_edge_on(cameras, first.xyz_mm, first.used, neighbours, max_angle_deg)
    return without_views(first, uv_px, cameras, leave, outlier_px=outlier_px)
