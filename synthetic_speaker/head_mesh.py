"""The procedural head mesh of the synthetic speaker (canonical head frame, mm).

The skin is a (row, column) grid over :func:`head_shape.surface_points`: rows are
heights y (dense over the lips, coarse on the skull and neck), columns angles
around the vertical axis (dense over the mouth, coarse at the back).  The row of
the mouth slit is doubled: the upper copy belongs to the upper lip, the lower
copy to the lower lip, and within the slit's half-width the two are not joined,
so the mouth can open; beyond the corners they are one vertex.  Behind the slit
each lip curls inwards in a short strip (the lip's inner surface), and behind
them sit the upper and lower teeth and a dark closed mouth cavity.

Triangles are wound outwards (the renderer culls back faces); the lips' inner
surfaces and the teeth are two-sided, the cavity is wound inwards.  Every
vertex carries what the deformation needs: its ``part`` (skin, lip strip,
teeth, cavity), its ``side`` of the mouth (+1 upper, -1 lower, 0 on the joined
slit line) and a texture coordinate into the atlas of :mod:`texture`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synthetic_speaker import head_shape as hs

# vertex parts
SKIN, LIP_STRIP, TEETH_UPPER, TEETH_LOWER, CAVITY = 0, 1, 2, 3, 4
#: Depth of the lips' inner surfaces behind the slit, mm (sampled at these distances).
LIP_STRIP_DEPTHS_MM = (0.6, 1.6, 3.2, 5.5, 8.0)
#: Grid detail of the capture's ``face_mesh.ply`` (the skin the preview draws; the videos and the truth
#: use detail 1).  At 0.4 the rows over the lips are 2 mm apart, about 4 px in a 480 px preview: the
#: frames look the same as at detail 1 (docs/preview.md), with a sixth of the triangles, and software
#: OpenGL's time grows with the triangles drawn, not the pixels.
FACE_MESH_DETAIL = 0.4
#: Fraction of the skin texture's v range; the rest of the atlas holds solid patches.
SKIN_V_RANGE = 0.92
#: Atlas patches (u, v) at the centre of solid-colour squares in the top strip.
PATCH_UV = {"marker": (0.0625, 0.96), "cavity": (0.1875, 0.96), "strip": (0.3125, 0.96),
            "teeth": (0.4375, 0.96), "gum": (0.5625, 0.96)}


@dataclass(frozen=True)
class HeadMesh:
    """The neutral head: ``vertices_mm`` (V, 3), ``faces`` (T, 3) int, ``uv`` (V, 2)
    texture coordinates, ``part`` (V,) int8 (SKIN ... CAVITY), ``side`` (V,) int8
    (+1 upper lip side, -1 lower, 0 joined), ``skin_rows`` / ``skin_cols`` the grid
    axes (rows y_mm (R,), columns phi_rad (C,)) and ``grid_index`` (R, C) vertex
    of each grid node (the slit row appears twice in ``skin_rows``); ``shading_faces``
    (T,) bool: the triangles vertex normals are computed from (not the back copies of
    two-sided parts)."""

    vertices_mm: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    part: np.ndarray
    side: np.ndarray
    skin_rows: np.ndarray
    skin_cols: np.ndarray
    grid_index: np.ndarray
    slit_row: int
    shading_faces: np.ndarray

    @property
    def skin_faces(self) -> np.ndarray:
        """Mask (T,) of the triangles whose three vertices are skin."""
        return np.all(self.part[self.faces] == SKIN, axis=1)

    def skin_surface(self) -> tuple[np.ndarray, np.ndarray]:
        """The skin alone, compacted: vertices (Vs, 3) mm and triangles (Ts, 3) (for face_mesh.ply)."""
        faces = self.faces[self.skin_faces]
        used = np.unique(faces)
        remap = np.full(len(self.vertices_mm), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        return self.vertices_mm[used], remap[faces]

    def normals(self, vertices: np.ndarray, accumulate=None) -> np.ndarray:
        """Unit vertex normals (V, 3) of this mesh's topology at ``vertices`` (V, 3)."""
        return vertex_normals(vertices, self.faces[self.shading_faces], accumulate)


def face_mesh_surface() -> tuple[np.ndarray, np.ndarray]:
    """The skin written as a capture's ``face_mesh.ply``: vertices (V, 3) mm and triangles (T, 3) of
    the head at :data:`FACE_MESH_DETAIL` (the same surface as the speaker's, sampled more coarsely)."""
    return build_head(FACE_MESH_DETAIL).skin_surface()


def _axis(knots: list[tuple[float, float]], start: float, stop: float) -> np.ndarray:
    """Samples from ``start`` towards ``stop`` with the local step interpolated
    from ``knots`` [(position, step), ...] (positions ascending)."""
    kp, ks = np.array([k[0] for k in knots]), np.array([k[1] for k in knots])
    out = [start]
    direction = 1.0 if stop > start else -1.0
    while (stop - out[-1]) * direction > 0:
        step = float(np.interp(out[-1], kp, ks))
        out.append(out[-1] + direction * step)
    out[-1] = stop
    return np.array(out)


def grid_axes(detail: float = 1.0) -> tuple[np.ndarray, np.ndarray, int]:
    """Rows (y, descending, mm), columns (phi, ascending, rad) and the index of the
    upper slit row.  ``detail`` > 1 refines every step."""
    d = 1.0 / detail
    row_knots = [(-235.0, 14.0 * d), (-135.0, 7.0 * d), (-118.0, 2.0 * d), (-90.0, 1.2 * d), (-84.0, 0.8 * d),
                 (-46.0, 0.8 * d), (-40.0, 1.3 * d), (20.0, 1.8 * d), (40.0, 5.0 * d), (127.0, 6.0 * d)]
    upper = _axis(row_knots, hs.HEAD_TOP_Y_MM, hs.SLIT_Y_MM)
    lower = _axis(row_knots, hs.SLIT_Y_MM, hs.NECK_BOTTOM_Y_MM)
    rows = np.concatenate([upper, lower])  # the slit row twice: upper copy then lower copy
    col_knots = [(0.0, 0.0125 * d), (0.30, 0.0125 * d), (0.42, 0.024 * d), (1.15, 0.03 * d), (1.5, 0.1 * d),
                 (np.pi, 0.13 * d)]
    half = _axis(col_knots, 0.0, np.pi)
    cols = np.concatenate([-half[::-1], half[1:]])
    return rows, cols, len(upper) - 1


def _grid_faces(index: np.ndarray, skip_row: int, wrap: bool) -> np.ndarray:
    """Two triangles per grid quad of ``index`` (R, C), except between rows
    ``skip_row`` and ``skip_row + 1``; ``wrap`` joins the last column to the first."""
    R, C = index.shape
    cols = np.arange(C if wrap else C - 1)
    tris = []
    for r in range(R - 1):
        if r == skip_row:
            continue
        a, b = index[r, cols], index[r, (cols + 1) % C]
        c, d = index[r + 1, cols], index[r + 1, (cols + 1) % C]
        tris.append(np.stack([a, c, b], axis=1))
        tris.append(np.stack([b, c, d], axis=1))
    faces = np.concatenate(tris)
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return faces[keep]


def _ellipsoid(centre, axes, n_lon: int, n_lat: int) -> tuple[np.ndarray, np.ndarray]:
    lon = np.linspace(0.0, 2.0 * np.pi, n_lon, endpoint=False)
    lat = np.linspace(-np.pi / 2, np.pi / 2, n_lat)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    pts = np.stack([np.cos(la) * np.sin(lo), np.sin(la), np.cos(la) * np.cos(lo)], axis=-1)
    pts = pts * np.asarray(axes) + np.asarray(centre)
    idx = np.arange(n_lat * n_lon).reshape(n_lat, n_lon)
    return pts.reshape(-1, 3), _grid_faces(idx, -1, wrap=True)


def _teeth(top_y: float, bottom_y: float, z0: float, radius: float, n: int = 36) -> tuple[np.ndarray, np.ndarray]:
    """A curved band of teeth along the dental arch (x = R sin psi, z = z0 - R (1 - cos psi))."""
    psi = np.linspace(-1.05, 1.05, n)
    ys = np.linspace(top_y, bottom_y, 4)
    x = radius * np.sin(psi)
    z = z0 - radius * (1.0 - np.cos(psi))
    pts = np.stack([np.broadcast_to(x, (4, n)), np.broadcast_to(ys[:, None], (4, n)),
                    np.broadcast_to(z, (4, n))], axis=-1)
    # the biting edge leans back a little
    pts[..., 2] -= np.abs(ys - top_y)[:, None] * 0.0
    idx = np.arange(4 * n).reshape(4, n)
    return pts.reshape(-1, 3), _grid_faces(idx, -1, wrap=False)


def build_head(detail: float = 1.0) -> HeadMesh:
    """Build the neutral head mesh (deterministic; no randomness)."""
    rows, cols, slit = grid_axes(detail)
    grid = hs.surface_points(rows, cols)  # (R, C, 3)
    R, C = grid.shape[:2]
    index = np.arange(R * C).reshape(R, C)
    # join the two slit rows beyond the mouth corners
    slit_x = grid[slit, :, 0]
    open_cols = (np.abs(slit_x) < hs.SLIT_HALF_WIDTH_MM) & (grid[slit, :, 2] > 50.0)
    index[slit + 1, ~open_cols] = index[slit, ~open_cols]
    faces = [_grid_faces(index, slit, wrap=True)]
    shading = [np.ones(len(faces[0]), dtype=bool)]
    verts = [grid.reshape(-1, 3)]
    side = np.zeros((R, C), dtype=np.int8)
    side[:slit + 1] = 1
    side[slit + 1:] = -1
    side[slit, ~open_cols] = 0
    side[slit + 1, ~open_cols] = 0
    sides = [side.ravel()]
    parts = [np.full(R * C, SKIN, dtype=np.int8)]
    u_skin = np.broadcast_to(np.linspace(0.0, 1.0, C)[None, :], (R, C))
    v_skin = np.broadcast_to(np.linspace(SKIN_V_RANGE, 0.0, R)[:, None], (R, C))
    uvs = [np.stack([u_skin, v_skin], axis=-1).reshape(-1, 2)]
    n_total = R * C

    # the lips' inner surfaces: strips from the slit edge back into the mouth
    oc = np.flatnonzero(open_cols)
    span = np.concatenate([[oc[0] - 1], oc, [oc[-1] + 1]])  # include the joined corner columns
    edge = grid[slit, span]  # (S, 3)
    taper = hs.lip_profile(edge[:, 0]) ** 0.5
    for sgn, edge_index in ((1, index[slit, span]), (-1, index[slit + 1, span])):
        depth = np.asarray(LIP_STRIP_DEPTHS_MM)[:, None] * taper[None, :]
        pts = np.repeat(edge[None], len(LIP_STRIP_DEPTHS_MM), axis=0).copy()
        pts[..., 2] -= depth
        pts[..., 1] += sgn * 0.55 * depth * (1.0 - np.exp(-depth / 2.0))
        strip_idx = n_total + np.arange(pts.shape[0] * pts.shape[1]).reshape(pts.shape[:2])
        strip_idx[:, 0] = edge_index[0]
        strip_idx[:, -1] = edge_index[-1]
        full = np.vstack([edge_index[None], strip_idx])
        f = _grid_faces(full, -1, wrap=False)
        if sgn < 0:
            f = f[:, [0, 2, 1]]  # the lower lip's inner surface faces up
        faces.append(np.concatenate([f, f[:, [0, 2, 1]]]))  # seen from both sides (back faces are culled)
        shading.append(np.repeat([True, False], len(f)))
        verts.append(pts.reshape(-1, 3))
        sides.append(np.full(pts.shape[0] * pts.shape[1], sgn, dtype=np.int8))
        parts.append(np.full(pts.shape[0] * pts.shape[1], LIP_STRIP, dtype=np.int8))
        uvs.append(np.tile(PATCH_UV["strip"], (pts.shape[0] * pts.shape[1], 1)))
        n_total += pts.shape[0] * pts.shape[1]

    # teeth (upper fixed to the skull, lower on the jaw) and the dark cavity behind everything
    for part, (top, bottom, z0) in ((TEETH_UPPER, (-56.0, hs.SLIT_Y_MM - 1.2, 91.0)),
                                    (TEETH_LOWER, (hs.SLIT_Y_MM + 0.3, -75.0, 89.5))):
        pts, f = _teeth(top, bottom, z0, 26.0)
        faces.append(np.concatenate([f, f[:, [0, 2, 1]]]) + n_total)
        shading.append(np.repeat([True, False], len(f)))
        verts.append(pts)
        sides.append(np.full(len(pts), 1 if part == TEETH_UPPER else -1, dtype=np.int8))
        parts.append(np.full(len(pts), part, dtype=np.int8))
        uvs.append(np.tile(PATCH_UV["teeth"], (len(pts), 1)))
        n_total += len(pts)
    pts, f = _ellipsoid((0.0, hs.SLIT_Y_MM - 2.0, 66.0), (40.0, 16.0, 22.0), 28, 14)
    faces.append(f[:, [0, 2, 1]] + n_total)  # wound inwards: we look at its inside
    shading.append(np.ones(len(f), dtype=bool))
    verts.append(pts)
    sides.append(np.where(pts[:, 1] >= hs.SLIT_Y_MM, 1, -1).astype(np.int8))
    parts.append(np.full(len(pts), CAVITY, dtype=np.int8))
    uvs.append(np.tile(PATCH_UV["cavity"], (len(pts), 1)))

    vertices = np.concatenate(verts)
    all_faces = np.concatenate(faces).astype(np.int64)
    # drop grid vertices that the slit join left unused (keep indices stable: they stay, unreferenced)
    return HeadMesh(vertices_mm=vertices, faces=all_faces, uv=np.concatenate(uvs), part=np.concatenate(parts),
                    side=np.concatenate(sides), skin_rows=rows, skin_cols=cols, grid_index=index, slit_row=slit,
                    shading_faces=np.concatenate(shading))


def vertex_normals(vertices: np.ndarray, faces: np.ndarray, accumulate=None) -> np.ndarray:
    """Smooth (area-weighted) unit vertex normals (V, 3).  ``accumulate``: a
    precomputed sparse (V, T) incidence matrix from :func:`incidence` (faster)."""
    v0, v1, v2 = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    fn = np.cross(v1 - v0, v2 - v0)
    if accumulate is None:
        accumulate = incidence(faces, len(vertices))
    n = accumulate @ fn
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(norm > 0, norm, 1.0)


def incidence(faces: np.ndarray, n_vertices: int):
    """Sparse (V, T) matrix with a 1 where vertex v is a corner of triangle t."""
    from scipy.sparse import csr_matrix

    T = len(faces)
    rows = faces.ravel()
    cols = np.repeat(np.arange(T), 3)
    return csr_matrix((np.ones(3 * T), (rows, cols)), shape=(n_vertices, T))
