"""Which lip a vertex of a face mesh belongs to, where the mesh has its own mouth slit cut into it.

Between the mouth corners a mesh with a cut slit (boundary edges at the lips) splits by connection:
each vertex goes with the lip it is nearer to over the mesh's edges (:func:`side_by_connection`), so
the cut's two rows, which coincide at the neutral, move apart with their own lips.  A closed mesh
splits by the side of the neutral slit line, a vertex on it by its triangles
(:func:`one_ring_centroid_y`).  Used by :class:`synthesis.preview.deform.FaceDeformer`.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from synthesis.preview.roles import LOWER, UPPER, MarkerRoles

#: Over a mesh with a cut slit, graph distances are followed this far (mm) from the lip markers.
LIP_GRAPH_LIMIT_MM = 60.0
#: Near the lips: within this distance (mm) of a lip marker.  A boundary vertex this near is on the
#: cut; a triangle of a closed mesh joining upper and lower vertices, all this near, is the mouth opening.
MOUTH_NEAR_MM = 12.0


def mesh_edges(faces: np.ndarray) -> np.ndarray:
    """The (3T, 2) vertex pairs of the triangles' edges (each shared edge twice)."""
    return np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def mouth_cut_vertices(vertices: np.ndarray, faces: np.ndarray, roles: MarkerRoles) -> np.ndarray:
    """Vertices on mesh boundary edges near the lips: the rows of a slit cut into the mesh."""
    edges = np.sort(mesh_edges(faces), axis=1)
    unique, count = np.unique(edges, axis=0, return_counts=True)
    boundary = np.unique(unique[count == 1])
    if not len(boundary):
        return boundary
    lips = roles.neutral_mm[roles.is_lip]
    near = cKDTree(lips).query(vertices[boundary])[0] < MOUTH_NEAR_MM
    return boundary[near]


def side_by_connection(vertices: np.ndarray, faces: np.ndarray, roles: MarkerRoles,
                       fallback: np.ndarray, cut: np.ndarray) -> np.ndarray:
    """1 where a vertex is nearer (over the mesh edges) to an upper-lip marker than to a lower-lip
    one, 0 where nearer a lower one; ``fallback`` where neither lies within LIP_GRAPH_LIMIT_MM.
    ``cut``: the vertices of the mesh's own slit (:func:`mouth_cut_vertices`, not empty).

    The two rows of the cut coincide at the neutral, so the vertex nearest an inner-lip marker may be
    the other lip's copy of the slit row (a measured neutral is a fraction of a mm off; on a coarse
    mesh the slit row is the nearest row): each lip grows from the vertices nearest its markers on
    its own side of the cut, off the cut, and from the cut vertices whose triangles all lie on its side
    (an upper-lip copy has its triangles above it; the joined corners, with triangles on both sides,
    seed neither)."""
    edges = mesh_edges(faces)
    length = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1) + 1e-9
    v = len(vertices)
    graph = coo_matrix((length, (edges[:, 0], edges[:, 1])), shape=(v, v)).tocsr()
    off_cut = np.ones(v, dtype=bool)
    off_cut[cut] = False
    order = np.argsort(vertices[cut, 0], kind="stable")
    cut_y = np.interp(vertices[:, 0], vertices[cut[order], 0], vertices[cut[order], 1])
    height = vertices[:, 1] - cut_y  # above the mesh's own cut > 0
    tri_y = vertices[faces, 1].mean(axis=1)
    lowest = np.full(v, np.inf)
    highest = np.full(v, -np.inf)
    np.minimum.at(lowest, faces.ravel(), np.repeat(tri_y, 3))
    np.maximum.at(highest, faces.ravel(), np.repeat(tri_y, 3))
    cut_side = np.where(lowest[cut] > vertices[cut, 1], 1.0, np.where(highest[cut] < vertices[cut, 1], -1.0, 0.0))
    reach = []
    for code, sign in ((UPPER, 1.0), (LOWER, -1.0)):
        pool = np.flatnonzero(off_cut & (sign * height >= 0))
        nearest = pool[cKDTree(vertices[pool]).query(roles.neutral_mm[roles.lip_side == code])[1]]
        seeds = np.unique(np.concatenate([nearest, cut[cut_side == sign]]))
        reach.append(dijkstra(graph, directed=False, indices=seeds, min_only=True, limit=LIP_GRAPH_LIMIT_MM))
    up, lo = reach
    out = fallback.copy()
    known = np.isfinite(up) | np.isfinite(lo)
    out[known] = (up[known] <= lo[known]).astype(np.float64)
    return out


def one_ring_centroid_y(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V,) mean y of the centroids of the triangles around each vertex (the vertex's own y if none)."""
    cy = vertices[faces, 1].mean(axis=1)
    total = np.bincount(faces.ravel(), weights=np.repeat(cy, 3), minlength=len(vertices))
    count = np.bincount(faces.ravel(), minlength=len(vertices))
    return np.where(count > 0, total / np.maximum(count, 1), vertices[:, 1])
