"""Surface shading for the preview: per-frame vertex normals, skin and lip colours, the mouth cavity.

Vertex normals are recomputed every frame (a deformed face must be lit as deformed), but only where
the mesh moves: the triangles around the deformer's moving vertices.  Colours are fixed per vertex:
skin, blended to a lip colour inside the neutral outer lip contour (front-plane test, feathered).
"""

from __future__ import annotations

import numpy as np
from matplotlib.path import Path as PolygonPath
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree

from synthesis.preview.roles import MarkerRoles

#: Skin and lip base colours (linear RGB, 0..1): a light warm skin and a muted lip red.
SKIN_RGB = (0.90, 0.72, 0.61)
LIP_RGB = (0.74, 0.42, 0.42)
#: Inside of the mouth: very dark red.
MOUTH_RGB = (0.16, 0.03, 0.04)
#: The lip colour fades in over this distance (mm) across the outer lip contour.
LIP_FEATHER_MM = 1.5
#: Only vertices this close (mm) to a lip marker are tinted (keeps the back of the head skin-coloured).
LIP_TINT_RADIUS_MM = 14.0
#: Share of the surface (by area) that must face away from the centroid for back faces to be culled.
OUTWARD_CONSISTENT = 0.8
#: The mouth cavity sits this far (mm) behind the inner lip markers.
CAVITY_DEPTH_MM = 20.0


class VertexNormals:
    """Area-weighted vertex normals of a triangle mesh, updated only around ``moving`` vertices.

    faces (T, 3) int; n_vertices V; moving (V,) bool.  ``__call__(vertices (V, 3), out (V, 3))``
    writes unit normals into ``out`` (all of them the first time, then only the affected rows).
    """

    def __init__(self, faces: np.ndarray, n_vertices: int, moving: np.ndarray | None = None):
        self.faces = np.asarray(faces, dtype=np.int64)
        t = len(self.faces)
        incidence = csr_matrix((np.ones(3 * t), (self.faces.ravel(), np.repeat(np.arange(t), 3))),
                               shape=(n_vertices, t))
        self._all = incidence
        moving = np.ones(n_vertices, dtype=bool) if moving is None else np.asarray(moving, dtype=bool)
        touched = np.flatnonzero(np.any(moving[self.faces], axis=1))
        affected = np.zeros(n_vertices, dtype=bool)
        affected[self.faces[touched].ravel()] = True
        self.affected = np.flatnonzero(affected)
        sub = incidence[self.affected]
        needed = np.flatnonzero(np.diff(sub.tocsc().indptr) > 0)
        self._sub = sub[:, needed].tocsr()
        self._corners = [np.ascontiguousarray(self.faces[needed, i]) for i in range(3)]
        self._initialised = False

    @staticmethod
    def _cross_edges(vertices: np.ndarray, i0: np.ndarray, i1: np.ndarray, i2: np.ndarray) -> np.ndarray:
        a = vertices[i0]
        u, v = vertices[i1] - a, vertices[i2] - a
        out = np.empty_like(u)
        out[:, 0] = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
        out[:, 1] = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
        out[:, 2] = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
        return out

    @staticmethod
    def _unit(n: np.ndarray) -> np.ndarray:
        length = np.sqrt(np.einsum("ij,ij->i", n, n))[:, None]
        return np.divide(n, length, out=np.tile(np.array([0.0, 0.0, 1.0], n.dtype), (len(n), 1)), where=length > 0)

    def __call__(self, vertices: np.ndarray, out: np.ndarray) -> None:
        if not self._initialised:
            f = self.faces
            out[:] = self._unit(self._all @ self._cross_edges(vertices, f[:, 0], f[:, 1], f[:, 2]))
            self._initialised = True
        elif len(self.affected):
            out[self.affected] = self._unit(self._sub @ self._cross_edges(vertices, *self._corners))


def outward_faces(vertices_mm: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, bool]:
    """(faces wound to face outwards (T, 3), whether the winding is consistent enough to cull back faces).

    Outward is judged against the mesh's centroid, area-weighted: a mesh wound inwards is flipped; one
    with mixed winding (under OUTWARD_CONSISTENT of the area agreeing) is left as it is, not culled."""
    tri = vertices_mm[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    facing = np.sign(np.einsum("ij,ij->i", normal, tri.mean(axis=1) - vertices_mm.mean(axis=0)))
    area = np.linalg.norm(normal, axis=1)
    agree = float(np.sum(area * (facing > 0)) / max(np.sum(area), 1e-12))
    if agree < 0.5:
        faces, agree = faces[:, [0, 2, 1]], 1.0 - agree
    return faces, agree >= OUTWARD_CONSISTENT


def _distance_to_polyline(points: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """(P,) distance (mm) from 2-D points (P, 2) to a closed polyline (L, 2)."""
    a, b = loop, np.roll(loop, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("pld,ld->pl", points[:, None] - a[None], ab) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
    nearest = a[None] + t[..., None] * ab[None]
    return np.min(np.linalg.norm(points[:, None] - nearest, axis=-1), axis=1)


def vertex_colours(vertices_mm: np.ndarray, roles: MarkerRoles, lip_tint: bool = True) -> np.ndarray:
    """(V, 3) uint8 RGB per vertex: skin, lip-tinted inside the neutral outer lip contour."""
    skin = np.asarray(SKIN_RGB)
    colours = np.tile(skin, (len(vertices_mm), 1))
    outer = [c for c in roles.contours if roles.group[c[0]] == "lip_outer"] or list(roles.contours[:1])
    if lip_tint and outer:
        loop = roles.neutral_mm[list(outer[0]), :2]
        near = cKDTree(roles.neutral_mm[list(outer[0])]).query(vertices_mm)[0] < LIP_TINT_RADIUS_MM
        pts = vertices_mm[near, :2]
        inside = PolygonPath(loop).contains_points(pts)
        signed = _distance_to_polyline(pts, loop) * np.where(inside, 1.0, -1.0)
        w = np.clip((signed + LIP_FEATHER_MM) / (2 * LIP_FEATHER_MM), 0.0, 1.0)
        w = w * w * (3 - 2 * w)
        colours[near] = (1 - w[:, None]) * skin + w[:, None] * np.asarray(LIP_RGB)
    return np.round(colours * 255).astype(np.uint8)


def mouth_cavity(roles: MarkerRoles):
    """A dark closed ellipsoid behind the lips (``pyvista.PolyData``) that fills the open mouth, or
    None when the layout has no mouth."""
    import pyvista as pv

    if not roles.has_mouth:
        return None
    x_right, x_left = roles.corner_x_mm
    lips = roles.neutral_mm[roles.is_lip]
    centre = (0.5 * (x_right + x_left), float(np.mean(roles.slit_y_mm)), float(np.max(lips[:, 2])) - CAVITY_DEPTH_MM)
    half_width = 0.45 * (x_left - x_right)
    cavity = pv.ParametricEllipsoid(half_width, 0.65 * half_width, 0.45 * half_width, u_res=24, v_res=16)
    return cavity.translate(centre, inplace=False)
