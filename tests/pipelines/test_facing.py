"""pipelines.geometry.facing: marker normals from layout neighbours, edge-on views left out of points
where two others agree, their larger pixel error in the uncertainty."""

from __future__ import annotations

import numpy as np

from pipelines.geometry.cameras import Camera, CameraSet
from pipelines.geometry.facing import (
    MAX_VIEW_ANGLE_DEG,
    edge_on_views,
    layout_neighbours,
    marker_normals,
    triangulate_facing,
    view_angles_deg,
)
from pipelines.geometry.triangulation import point_uncertainty_mm, triangulate, without_views

CENTRE = np.array([0.0, 0.0, 700.0])  # the head's centre, in front of the front camera
RADIUS_MM = 60.0


def _camera(name: str, azimuth_deg: float) -> Camera:
    a = np.radians(azimuth_deg)
    centre = CENTRE + 650.0 * np.array([np.sin(a), 0.0, -np.cos(a)])
    z = (CENTRE - centre) / np.linalg.norm(CENTRE - centre)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    K = np.array([[1200.0, 0.0, 640.0], [0.0, 1200.0, 360.0], [0.0, 0.0, 1.0]])
    return Camera(name, K, np.zeros(5), R, -R @ centre, (1280, 720))


RIG = CameraSet((_camera("front", 0.0), _camera("left", -50.0), _camera("right", 50.0)))


def _sphere_markers() -> tuple[np.ndarray, np.ndarray]:
    """(K, 3) markers on a sphere's cap facing the cameras (10 deg apart, ~10 mm) and their normals."""
    az, el = np.meshgrid(np.radians(np.arange(-40, 41, 10)), np.radians(np.arange(-30, 31, 10)))
    n = np.stack([np.sin(az) * np.cos(el), np.sin(el), -np.cos(az) * np.cos(el)], axis=-1).reshape(-1, 3)
    return CENTRE + RADIUS_MM * n, n


def _true_angles(xyz: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(C, K) angle (deg) between each marker's true normal and the direction to each camera."""
    return view_angles_deg(RIG, xyz[None], normals[None])[:, 0]


def test_layout_neighbours_start_with_the_marker_and_skip_markers_without_position():
    neutral = np.array([[0.0, 0, 0], [1, 0, 0], [5, 0, 0], [np.nan, 0, 0], [2, 0, 0]])
    nb = layout_neighbours(neutral, count=2)
    assert nb.shape == (5, 3)
    np.testing.assert_array_equal(nb[0], [0, 1, 4])
    np.testing.assert_array_equal(nb[2], [2, 4, 1])
    assert (nb[3] == -1).all()  # no position, no neighbours
    assert 3 not in nb  # and it is nobody's neighbour
    # fewer markers than asked for: the rest is -1
    assert (layout_neighbours(neutral[:2], count=4)[:, 2:] == -1).all()


def test_normals_from_neighbours_match_the_surface_and_face_the_cameras():
    xyz, true_n = _sphere_markers()
    nb = layout_neighbours(xyz)
    toward = np.mean([c.centre_mm for c in RIG], axis=0)
    n = marker_normals(xyz[None], nb, toward)[0]
    angle = np.degrees(np.arccos(np.clip((n * true_n).sum(axis=1), -1, 1)))
    # a plane through a curved cap's neighbours: within a degree inside the grid, up to ~14 deg on its
    # border (neighbours on one side only)
    inner = np.zeros((7, 9), bool)
    inner[1:-1, 1:-1] = True
    assert angle[inner.ravel()].max() < 1.0 and angle.max() < 16.0
    # NaN in, NaN out: a marker without a point has no normal; its neighbours still have one
    gone = xyz.copy()
    gone[30] = np.nan
    n2 = marker_normals(gone[None], nb, toward)[0]
    assert np.isnan(n2[30]).all() and np.isfinite(np.delete(n2, 30, axis=0)).all()


def test_an_edge_on_view_off_by_a_pixel_is_left_out_where_two_others_agree():
    xyz, true_n = _sphere_markers()
    nb = layout_neighbours(xyz)
    angles = _true_angles(xyz, true_n)
    edge_on = angles > MAX_VIEW_ANGLE_DEG + 5  # (C, K) clearly edge-on
    assert edge_on.any(axis=0).sum() >= 5 and (edge_on.sum(axis=0) <= 1).all()
    uv = RIG.project(xyz[None])  # (C, 1, K, 2)
    # the tracker follows a dark edge 1.5 px off: within the 3 px outlier distance
    uv[edge_on[:, None, :]] += np.array([1.2, 0.9])
    plain = triangulate(uv, RIG)
    faced = triangulate_facing(uv, RIG, nb)
    hit = edge_on.any(axis=0)
    err_plain = np.linalg.norm(plain.xyz_mm[0] - xyz, axis=1)
    err_faced = np.linalg.norm(faced.xyz_mm[0] - xyz, axis=1)
    assert plain.used[:, 0, hit].all() and err_plain[hit].min() > 0.05  # kept, and it pulls the point
    assert err_faced[hit].max() < 1e-6  # the two facing views alone: exact
    assert not faced.used[:, 0][edge_on].any() and (faced.used[:, 0, hit].sum(axis=0) == 2).all()
    # the left-out view's error against the new point is still reported (the 1.5 px it is off)
    np.testing.assert_allclose(faced.per_view_err_px[:, 0][edge_on], 1.5, atol=1e-6)
    # markers every camera faces keep all their views and the very same point
    calm = angles.max(axis=0) < MAX_VIEW_ANGLE_DEG - 10
    assert faced.used[:, 0, calm].all()
    np.testing.assert_array_equal(faced.xyz_mm[0, calm], plain.xyz_mm[0, calm])


def test_a_view_is_never_left_out_at_the_cost_of_a_point():
    xyz, true_n = _sphere_markers()
    nb = layout_neighbours(xyz)
    edge_on = _true_angles(xyz, true_n) > MAX_VIEW_ANGLE_DEG + 5
    hit = np.flatnonzero(edge_on.any(axis=0))
    uv = RIG.project(xyz[None])
    # a marker that only its edge-on view and one other see: two views, the point is kept as made
    k = hit[0]
    other = np.flatnonzero(~edge_on[:, k])
    uv[other[0], 0, k] = np.nan
    faced = triangulate_facing(uv, RIG, nb)
    assert np.isfinite(faced.xyz_mm[0, k]).all() and faced.used[:, 0, k].sum() == 2
    # the two views left would disagree (here: any residual above 1e-9 px): the three-view point stays
    noisy = RIG.project(xyz[None]) + np.random.default_rng(1).normal(0.0, 0.3, (3, 1, len(xyz), 2))
    first = triangulate(noisy, RIG)
    strict = without_views(first, noisy, RIG, edge_on[:, None, :], outlier_px=1e-9)
    np.testing.assert_array_equal(strict.xyz_mm, first.xyz_mm)
    np.testing.assert_array_equal(strict.used, first.used)
    loose = without_views(first, noisy, RIG, edge_on[:, None, :])
    assert (loose.used[:, 0, hit].sum(axis=0) == 2).all()


def test_an_edge_on_view_kept_makes_the_point_less_certain():
    xyz, true_n = _sphere_markers()
    nb = layout_neighbours(xyz)
    tri = triangulate(RIG.project(xyz[None]), RIG)
    edge = edge_on_views(RIG, tri.xyz_mm, tri.used, nb)
    hit = edge.any(axis=0)[0]
    assert hit.any() and edge[:, 0, ~hit].sum() == 0
    one = point_uncertainty_mm(RIG, tri.xyz_mm, tri.used, tri.reproj_err_px, 0.15)
    # one sigma per view, all the same: the same figure as one sigma for all
    same = point_uncertainty_mm(RIG, tri.xyz_mm, tri.used, tri.reproj_err_px, np.full(tri.used.shape, 0.15))
    np.testing.assert_allclose(same, one, rtol=1e-12)
    per_view = point_uncertainty_mm(RIG, tri.xyz_mm, tri.used, tri.reproj_err_px, np.where(edge, 1.5, 0.15))
    assert (per_view[0, hit] > 1.05 * one[0, hit]).all()
    np.testing.assert_allclose(per_view[0, ~hit], one[0, ~hit], rtol=1e-12)
