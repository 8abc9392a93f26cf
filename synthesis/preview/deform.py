"""Deform a neutral face mesh by the feature points: one precomputed linear map per mesh.

Method (docs/preview.md has the figures):

1. Centres.  The K neutral markers, plus a mirror image (-x, y, z) of every one-sided face marker
   (the paper's symmetry assumption: one side's face points stand for both, NOTES.md section 1).  A
   mirrored centre moves like its source with dx negated.  Rigid markers are centres whose
   displacement is held at zero (``pin_rigid``): in the canonical head frame the skull does not move,
   so they pin the forehead, nose and cheekbones.
2. Interpolants.  A radial basis function interpolant with a linear polynomial term,
   ``u(v) = sum_j a_j phi(|v - c_j|) + b0 + b . v`` with ``sum a_j = 0, sum a_j c_j = 0``, solved once on
   the centres for a unit displacement of each: thin-plate ``phi(r) = r^2 log r`` or Gaussian
   ``phi(r) = exp(-(r/w)^2)``; ``smoothing`` is added to the kernel diagonal (0 = exact interpolation).
   Evaluated at the vertices this is a matrix; it is the same for x, y and z.
3. Two lips.  An upper interpolant is fitted without the lower-lip markers and a lower one without
   the upper-lip markers.  Each vertex takes the upper one (``upperness`` 1) or the lower one (0).
   Between the mouth corners: on a mesh with its own cut slit (boundary edges at the lips), by which
   lip the vertex is connected to (graph distance over the mesh edges to the vertices nearest the
   upper and the lower lip markers on their own side of the cut, and to the cut's own two rows, told
   apart by the side their triangles lie on; so the mesh splits along its cut); on a closed mesh, by which side
   of the neutral slit line (midway between the inner upper and lower lip rows) it lies on.  Beyond
   the corners the two blend over a band that widens with the distance from the corner, so the cheeks
   stay whole.  Triangles of
   a closed mesh that join an upper to a lower vertex near the lips are the mouth opening
   (``mouth_faces``): the renderer leaves them out, so an open mouth is a hole, not a stretched sheet.
4. Influence.  Every vertex weight is multiplied by a taper of its distance to the nearest centre
   that can move (not a pinned rigid one): 1 within ``influence_mm / 2``, 0 beyond ``influence_mm``
   (smoothstep between), so the skull, the back of the head and the neck never move.

The result is ``W (V, J)`` over the J centres: ``vertex_displacement (V, 3) = W @ centre_displacement
(J, 3)``, with ``centre_displacement`` = marker displacement gathered and signed per axis.

A marker that is NaN in a frame (the database did not measure it) is taken from the face's model,
never frozen at the neutral (a frozen lip marker beside opening neighbours tears the lip into the
mouth): from its partner across the midline when that one is measured (the displacement mirrored,
dx negated), else from the deformation's own interpolation of the measured markers (the same
thin-plate interpolant, fitted without it, on its side of the mouth, evaluated at its neutral
position; one small matrix per pattern of missing markers, cached).  Then every upper/lower lip
pair of a contour (:attr:`MarkerRoles.lip_pairs`) that would cross is met half-way, and after the
deformation no lower-lip vertex between the corners rises above the upper lip's edge at its x (the
edge: the upper-side vertices along the neutral slit), so the lips close onto each other instead of
passing through.  :meth:`FaceDeformer.deform_with_missing` says which markers were filled.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from db.errors import InputError
from db.layout import Layout
from synthesis.preview.lip_split import MOUTH_NEAR_MM, mouth_cut_vertices, one_ring_centroid_y, side_by_connection
from synthesis.preview.roles import LOWER, NOT_LIP, UPPER, MarkerRoles, marker_roles

KERNELS = ("thin_plate", "gaussian")
#: Vertices farther than this (mm) from every moving centre do not move; full weight within half of it.
DEFAULT_INFLUENCE_MM = 60.0
#: Width w (mm) of the Gaussian kernel phi(r) = exp(-(r/w)^2).
GAUSSIAN_WIDTH_MM = 12.0
#: Beyond a mouth corner the upper/lower blend band widens by this many mm per mm from the corner ...
SLIT_FAN_SLOPE = 1.0
#: ... starting from this width (mm) at the corner.
SLIT_FAN_MIN_MM = 1.0
#: A vertex of a closed mesh this close (mm) to the slit line takes the side of its triangles' centroid.
SLIT_TIE_MM = 0.3
#: The upper lip's edge: upper-side vertices within this distance (mm) of the neutral slit line.
LIP_EDGE_MM = 1.5
#: A mesh whose vertices are this far (mm, median over markers) from the markers is not in their frame.
MAX_MARKER_TO_MESH_MM = 15.0


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _kernel(kind: str, r: np.ndarray) -> np.ndarray:
    if kind == "gaussian":
        return np.exp(-((r / GAUSSIAN_WIDTH_MM) ** 2))
    s = r / 100.0  # thin plate: scale-free up to a polynomial, scaled for conditioning
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(s > 0, s * s * np.log(s), 0.0)


def _rbf_weights(points: np.ndarray, centres: np.ndarray, kind: str, smoothing: float) -> np.ndarray:
    """(P, n): the value at each point of the interpolant of a unit displacement at each centre."""
    n = len(centres)
    phi = _kernel(kind, np.linalg.norm(centres[:, None] - centres[None], axis=-1)) + smoothing * np.eye(n)
    poly = np.hstack([np.ones((n, 1)), centres / 100.0])
    system = np.block([[phi, poly], [poly.T, np.zeros((4, 4))]])
    rhs = np.vstack([np.eye(n), np.zeros((4, n))])
    try:
        coef = np.linalg.solve(system, rhs)
    except np.linalg.LinAlgError:  # coplanar centres: the polynomial term is not determined
        coef = np.linalg.lstsq(system, rhs, rcond=None)[0]
    out = np.empty((len(points), n))
    for s in range(0, len(points), 4096):
        block = points[s:s + 4096]
        basis = np.hstack([_kernel(kind, np.linalg.norm(block[:, None] - centres[None], axis=-1)),
                           np.ones((len(block), 1)), block / 100.0])
        out[s:s + 4096] = basis @ coef
    return out


class FaceDeformer:
    """The linear map from marker displacements to vertex displacements (see the module docstring).

    vertices_mm (V, 3) neutral mesh, neutral_mm (K, 3) neutral markers, both mm in the canonical head
    frame; marker_names (K,) and ``layout`` give the markers' roles (``roles`` may be passed instead);
    faces (T, 3) the mesh's triangles (needed to split a cut slit by connectivity and to find the
    mouth opening of a closed mesh).

    Attributes: ``weights`` (V, J) over ``centres_mm`` (J, 3); ``upperness`` (V,) in [0, 1];
    ``mouth_faces`` (T,) bool, the opening of a closed mesh (all False for a mesh with its own cut
    slit, ``has_cut``, or without faces); ``moving`` (V,) bool, vertices with any weight.
    """

    def __init__(self, vertices_mm: np.ndarray, neutral_mm: np.ndarray, *,
                 marker_names: Sequence[str] | None = None, layout: Layout | None = None,
                 roles: MarkerRoles | None = None, faces: np.ndarray | None = None,
                 kernel: str = "thin_plate", smoothing: float = 0.0,
                 influence_mm: float = DEFAULT_INFLUENCE_MM, pin_rigid: bool = True, mirror: bool = True,
                 split_lips: bool = True):
        verts = np.asarray(vertices_mm, dtype=np.float64)
        neutral = np.asarray(neutral_mm, dtype=np.float64)
        if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) == 0 or not np.all(np.isfinite(verts)):
            raise InputError(f"face mesh vertices must be a finite (V, 3) array in mm (got shape {verts.shape}): "
                             "check the mesh file")
        if kernel not in KERNELS:
            raise InputError(f"unknown deformation kernel {kernel!r}: use one of {', '.join(KERNELS)}")
        if not (np.isfinite(influence_mm) and influence_mm > 0):
            raise InputError(f"influence_mm must be a positive number of mm (got {influence_mm})")
        if roles is None:
            names = marker_names if marker_names is not None else [f"m{k}" for k in range(len(neutral))]
            roles = marker_roles(names, neutral, layout)
        neutral = roles.neutral_mm
        self.vertices_mm = verts
        self.neutral_mm = neutral
        self.has_cut = False  # set when the mesh has its own mouth slit (boundary edges at the lips)
        self.roles = roles
        self.faces = None if faces is None else np.asarray(faces, dtype=np.int64)
        if self.faces is not None and self.faces.size and (self.faces.min() < 0 or self.faces.max() >= len(verts)):
            raise InputError(f"face mesh triangles index vertices outside 0..{len(verts) - 1}: the mesh is damaged")
        gap = float(np.median(cKDTree(verts).query(neutral)[0]))
        if gap > MAX_MARKER_TO_MESH_MM:
            raise InputError(
                f"the face mesh does not fit the markers (median marker-to-mesh distance {gap:.0f} mm): give "
                "the mesh in mm in the canonical head frame of the layout (x left, y up, z out of the face)"
            )

        k = len(neutral)
        mirrored = roles.mirrored if mirror else np.zeros(0, dtype=np.int64)
        self.centres_mm = np.vstack([neutral, neutral[mirrored] * np.array([-1.0, 1.0, 1.0])])
        #: (J,) marker each centre takes its displacement from; (J, 3) sign per axis (0: pinned).
        self.source = np.concatenate([np.arange(k), mirrored]).astype(np.int64)
        self.sign = np.ones((len(self.source), 3))
        self.sign[k:, 0] = -1.0
        if pin_rigid:
            self.sign[roles.rigid[self.source]] = 0.0
        side = roles.lip_side[self.source]

        free = np.any(self.sign != 0, axis=1)
        dist = cKDTree(self.centres_mm[free] if free.any() else self.centres_mm).query(verts)[0]
        taper = 1.0 - _smoothstep(0.5 * influence_mm, influence_mm, dist)
        self.moving = taper > 0
        pts = verts[self.moving]
        split = split_lips and roles.has_mouth
        self.upperness = self._upperness(verts) if split else np.ones(len(verts))
        weights = np.zeros((len(verts), len(self.source)))
        if split:
            s = self.upperness[self.moving, None]
            for keep, share in ((side != LOWER, s), (side != UPPER, 1.0 - s)):
                weights[np.ix_(self.moving, keep)] += share * _rbf_weights(
                    pts, self.centres_mm[keep], kernel, smoothing)
        else:
            weights[self.moving] = _rbf_weights(pts, self.centres_mm, kernel, smoothing)
        weights *= taper[:, None]
        self.weights = weights
        self._w_moving = np.ascontiguousarray(weights[self.moving])
        self._w_moving_t = np.ascontiguousarray(self._w_moving.T)
        self._base_moving = verts[self.moving]
        self.mouth_faces = self._mouth_faces() if split else np.zeros(0 if faces is None else len(faces), bool)
        self._kernel_kind, self._smoothing = kernel, smoothing
        self._fill_maps: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._edge, self._below = self._lip_guard(verts) if split else (np.zeros(0, np.int64), np.zeros(0, np.int64))
        position = np.cumsum(self.moving) - 1  # index of each moving vertex among the moving ones
        self._edge_m, self._below_m = position[self._edge], position[self._below]

    # -- construction helpers ------------------------------------------------------------------
    def _upperness(self, verts: np.ndarray) -> np.ndarray:
        roles = self.roles
        x, y = verts[:, 0], verts[:, 1]
        x_right, x_left = roles.corner_x_mm
        slit = roles.slit_y_at(x)
        above = (y >= slit).astype(np.float64)
        if self.faces is not None and len(self.faces):
            cut = mouth_cut_vertices(verts, self.faces, roles)
            self.has_cut = len(cut) > 0
            if self.has_cut:  # the mesh has its own slit: each vertex belongs to the lip it is connected to
                above = side_by_connection(verts, self.faces, roles, above, cut)
            else:  # a closed mesh: vertices on the slit line go by the triangles around them
                tie = np.abs(y - slit) < SLIT_TIE_MM
                centroid_y = one_ring_centroid_y(verts, self.faces)
                above[tie] = (centroid_y[tie] >= slit[tie]).astype(np.float64)
        beyond = np.maximum(x_right - x, x - x_left)
        fan = beyond > 0
        width = SLIT_FAN_MIN_MM + SLIT_FAN_SLOPE * beyond[fan]
        above[fan] = _smoothstep(-0.5, 0.5, (y[fan] - slit[fan]) / width)
        return above

    def _lip_guard(self, verts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(upper-lip edge vertices sorted by x, lower-lip vertices to keep below it): both between
        the mouth corners and near the lip markers, moving."""
        roles = self.roles
        x_right, x_left = roles.corner_x_mm
        lips = roles.neutral_mm[roles.lip_side != NOT_LIP]
        near = (cKDTree(lips).query(verts)[0] < MOUTH_NEAR_MM) & self.moving
        inside = (verts[:, 0] > x_right) & (verts[:, 0] < x_left) & near
        gap = np.abs(verts[:, 1] - roles.slit_y_at(verts[:, 0]))
        edge = np.flatnonzero(inside & (self.upperness > 0.5) & (gap < LIP_EDGE_MM))
        below = np.flatnonzero(inside & (self.upperness < 0.5))
        if len(edge) < 2:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return edge[np.argsort(verts[edge, 0], kind="stable")], below

    def _keep_apart(self, moved: np.ndarray, edge: np.ndarray, below: np.ndarray) -> None:
        """In place on deformed vertices ``moved`` (..., V', 3): no ``below`` vertex above the upper
        lip's ``edge`` curve at its x (linear between edge vertices, flat beyond)."""
        if not len(edge):
            return
        for frame in moved.reshape(-1, *moved.shape[-2:]):
            ex, ey = frame[edge, 0], frame[edge, 1]
            order = np.argsort(ex, kind="stable")
            limit = np.interp(frame[below, 0], ex[order], ey[order])
            frame[below, 1] = np.minimum(frame[below, 1], limit)

    def _mouth_faces(self) -> np.ndarray:
        if self.faces is None or not len(self.faces):
            return np.zeros(0, dtype=bool)
        if self.has_cut:  # the mesh brings its own opening
            return np.zeros(len(self.faces), dtype=bool)
        s = self.upperness[self.faces]
        mixed = (s.max(axis=1) - s.min(axis=1)) > 0.5
        lips = self.roles.neutral_mm[self.roles.lip_side != NOT_LIP]
        near = cKDTree(lips).query(self.vertices_mm)[0] < MOUTH_NEAR_MM
        return mixed & near[self.faces].all(axis=1)

    # -- filling unmeasured markers --------------------------------------------------------------
    def _fill_map(self, missing: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For one pattern of missing markers (K,) bool: (mirrored (A,) markers filled from their
        measured partner, interpolated (B,) the others, weights (B, K) over the measured markers)."""
        key = missing.tobytes()
        if key not in self._fill_maps:
            roles = self.roles
            partner = roles.partner if roles.partner is not None else np.full(len(missing), -1)
            lost = np.flatnonzero(missing)
            has = np.array([p >= 0 and p != k and not missing[p] for k, p in ((k, partner[k]) for k in lost)],
                           dtype=bool).reshape(-1)
            mirrored, rest = lost[has], lost[~has]
            weights = np.zeros((len(rest), len(missing)))
            known = ~missing
            for i, k in enumerate(rest):
                side = roles.lip_side[k]
                use = known & ((roles.lip_side != (LOWER if side == UPPER else UPPER)) if side in (UPPER, LOWER)
                               else known)
                if use.sum() >= 5:
                    w = _rbf_weights(self.neutral_mm[k][None], self.neutral_mm[use], self._kernel_kind, self._smoothing)
                    weights[i, use] = w[0]
            self._fill_maps[key] = (mirrored, rest, weights)
        return self._fill_maps[key]

    def _filled(self, disp: np.ndarray, missing: np.ndarray) -> np.ndarray:
        """disp (K, 3) with the missing rows (K,) taken from the face's model (module docstring)."""
        mirrored, rest, weights = self._fill_map(missing)
        out = np.where(missing[:, None], 0.0, disp)
        if len(mirrored):
            out[mirrored] = out[self.roles.partner[mirrored]] * np.array([-1.0, 1.0, 1.0])
        if len(rest):
            out[rest] = weights @ np.where(self.roles.rigid[:, None], 0.0, out)
        return out

    def _uncrossed(self, disp: np.ndarray) -> np.ndarray:
        """disp (..., K, 3) with every upper/lower lip pair that would cross met half-way in y."""
        pairs = self.roles.lip_pairs
        if pairs is None or not len(pairs):
            return disp
        up, lo = pairs[:, 0], pairs[:, 1]
        y_up = self.neutral_mm[up, 1] + disp[..., up, 1]
        y_lo = self.neutral_mm[lo, 1] + disp[..., lo, 1]
        crossed = y_up < y_lo
        if not np.any(crossed):
            return disp
        out = disp.copy()
        mid = 0.5 * (y_up + y_lo)
        out[..., up, 1] = np.where(crossed, mid - self.neutral_mm[up, 1], disp[..., up, 1])
        out[..., lo, 1] = np.where(crossed, mid - self.neutral_mm[lo, 1], disp[..., lo, 1])
        return out

    # -- per frame -----------------------------------------------------------------------------
    def marker_displacements(self, xyz_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """xyz_mm (K, 3) or (F, K, 3) markers, mm -> (displacements from the neutral (..., K, 3) mm with
        unmeasured markers filled and crossing lips met, missing (..., K) bool: the markers that were
        NaN and were filled)."""
        xyz = np.asarray(xyz_mm, dtype=np.float64)
        k = len(self.neutral_mm)
        if xyz.ndim not in (2, 3) or xyz.shape[-2:] != (k, 3):
            raise InputError(f"marker positions have shape {xyz.shape}, expected (K, 3) or (F, K, 3) with K = {k}: "
                             "render an animation made with the same layout")
        disp = xyz - self.neutral_mm
        missing = ~np.all(np.isfinite(disp), axis=-1)
        if np.any(missing):
            if disp.ndim == 2:
                disp = self._filled(disp, missing)
            else:
                disp = np.stack([self._filled(d, m) if m.any() else d for d, m in zip(disp, missing)])
        return self._uncrossed(disp), missing

    def centre_displacements(self, xyz_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """xyz_mm (K, 3) or (F, K, 3) markers, mm -> (centre displacements (..., J, 3) mm,
        missing (..., K) bool: the markers that were NaN and were filled)."""
        disp, missing = self.marker_displacements(xyz_mm)
        return disp[..., self.source, :] * self.sign, missing

    def deform_with_missing(self, xyz_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """xyz_mm (K, 3) or (F, K, 3) -> (vertices_mm (V, 3) or (F, V, 3), missing (K,) or (F, K) bool)."""
        centre, missing = self.centre_displacements(xyz_mm)
        out = np.broadcast_to(self.vertices_mm, centre.shape[:-2] + self.vertices_mm.shape).copy()
        out[..., self.moving, :] += self._w_moving @ centre
        self._keep_apart(out, self._edge, self._below)
        return out, missing

    def deform_moving(self, xyz_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The renderer's fast path: xyz_mm (K, 3) -> (the ``moving`` vertices only (M, 3) mm,
        missing (K,) bool).  The other vertices are the neutral ones."""
        centre, missing = self.centre_displacements(xyz_mm)
        out = self._base_moving.copy()
        for axis in range(3):  # einsum, not BLAS: OpenBLAS's spinning threads would starve the GL rasterizer
            out[:, axis] += np.einsum("jv,j->v", self._w_moving_t, centre[:, axis])
        self._keep_apart(out, self._edge_m, self._below_m)
        return out, missing

    def deform(self, xyz_mm: np.ndarray) -> np.ndarray:
        """The deformed mesh: xyz_mm (K, 3) or (F, K, 3) markers in mm -> vertices_mm (V, 3) or (F, V, 3).
        The neutral gives the neutral vertices exactly; NaN markers are filled (module docstring)."""
        return self.deform_with_missing(xyz_mm)[0]
