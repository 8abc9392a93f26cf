"""A stand-in head mesh for a database that has no face mesh of its own.

The head is an ellipsoidal skull (150 x 224 x 190 mm) whose front is replaced by a face height field
``z = f(x, y)``: a 2-D thin-plate spline through the neutral markers (mirrored to the side the layout
leaves out) and a few dozen hand-placed sculpt points (nose, eye sockets, brows, chin), blended into
the skull by an oval face mask.  The lips are closed; the deformer opens them along the slit.  The
markers are then snapped onto the surface along z, so the returned neutral lies on the mesh.

It looks like a face, not like the speaker: use the speaker's own mesh (``FaceMesh`` in the database,
or ``face_mesh.ply`` of a synthetic capture) whenever there is one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from db.layout import Layout
from db.records import FaceMesh
from synthesis.preview.roles import marker_roles

#: Skull semi-axes (mm): 150 mm wide, 224 mm tall, 190 mm deep, a typical adult head.
SKULL_SEMI_AXES_MM = (75.0, 112.0, 95.0)
#: Skull centre (mm) in the canonical head frame: below the eyes, forward of the ear line.
SKULL_CENTRE_MM = (0.0, -8.0, 9.0)
#: Face oval (mm): centre (x, y) and semi-axes of the region the height field replaces.
FACE_OVAL_MM = ((0.0, -35.0), (64.0, 98.0))
#: Grid resolution (rows from pole to pole, columns around): 6.4 k vertices, crowded at the mouth (rows
#: 0.6 mm, columns 1.5 mm apart there) and sparse on the skull: software OpenGL's frame time grows with
#: the triangles drawn, and the mouth opening's edge is where the eye sees the grid.
DEFAULT_GRID = (80, 80)
#: Grid crowding (width rad, extra density): rows around the mouth's height, columns around the front.
GRID_FOCUS_ROWS = (0.15, 12.0)
GRID_FOCUS_COLS = (0.4, 5.0)
#: Height (mm) of the mouth the rows crowd around.
MOUTH_HEIGHT_MM = -65.0
#: Height-field spline regularization (mm^2 kernel units): 0 would interpolate every point exactly.
FACE_SMOOTHING = 20.0

# Sculpt points (x, y, z) mm on the speaker's left side and the midline; mirrored to the right.
_SCULPT_MM = np.array([
    # nose: ridge, tip, underside, wings
    (0, -15, 112), (0, -25, 118), (0, -33, 124), (0, -40, 118), (0, -45, 106),
    (7, -8, 102), (9, -22, 108), (11, -32, 108), (15, -38, 101), (12, -43, 101),
    # eyes: inner corner, eyeball, lids, outer corner; brow ridge; under the eye
    (15, -2, 96), (31, 0, 91), (31, 7, 91), (31, -7, 89), (46, 0, 79),
    (22, 4, 93), (40, 4, 87), (22, -5, 93), (40, -5, 86),
    (0, 14, 101), (28, 15, 98), (47, 12, 88), (30, -15, 91), (18, -14, 98),
    # forehead
    (28, 40, 91), (46, 32, 81), (0, 62, 91), (24, 62, 86),
    # cheeks and nasolabial fold
    (30, -32, 92), (27, -46, 93), (38, -42, 86), (58, -40, 62),
    # chin and under the lips
    (0, -86, 94), (14, -88, 92), (0, -112, 82), (20, -106, 84), (36, -104, 72),
], dtype=np.float64)


@dataclass(frozen=True)
class StandinHead:
    """The stand-in: ``mesh`` (a :class:`db.records.FaceMesh`, mm) and ``neutral_mm`` (K, 3) the
    markers snapped onto it, layout order."""

    mesh: FaceMesh
    neutral_mm: np.ndarray


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _tps2d(ctrl_xy: np.ndarray, ctrl_z: np.ndarray, smoothing: float):
    """A 2-D thin-plate spline z(x, y) through the control points; returns an evaluator."""

    def kernel(r: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(r > 0, r * r * np.log(r), 0.0)

    n = len(ctrl_xy)
    phi = kernel(np.linalg.norm(ctrl_xy[:, None] - ctrl_xy[None], axis=-1)) + smoothing * np.eye(n)
    p = np.hstack([np.ones((n, 1)), ctrl_xy])
    a = np.block([[phi, p], [p.T, np.zeros((3, 3))]])
    coef = np.linalg.solve(a, np.concatenate([ctrl_z, np.zeros(3)]))

    def evaluate(xy: np.ndarray) -> np.ndarray:
        out = np.empty(len(xy))
        for s in range(0, len(xy), 8192):
            block = xy[s:s + 8192]
            k = kernel(np.linalg.norm(block[:, None] - ctrl_xy[None], axis=-1))
            out[s:s + 8192] = k @ coef[:n] + coef[n] + block @ coef[n + 1:]
        return out

    return evaluate


def _warped(n: int, lo: float, hi: float, centre: float, width: float, gain: float) -> np.ndarray:
    """n samples over (lo, hi), denser by (1 + gain) around ``centre`` (Gaussian of ``width``)."""
    fine = np.linspace(lo, hi, 4097)
    density = 1.0 + gain * np.exp(-(((fine - centre) / width) ** 2))
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (density[1:] + density[:-1]) * np.diff(fine))])
    return np.interp(np.linspace(0.0, cdf[-1], n + 2)[1:-1], cdf, fine)


def _skull_grid(rows: int, cols: int) -> tuple[np.ndarray, np.ndarray]:
    """Ellipsoid vertices (rows * cols + 2, 3) with azimuth 0 facing +z, and triangles (T, 3).
    Rows crowd around the mouth's height and columns around the front (GRID_FOCUS)."""
    a, b, c = SKULL_SEMI_AXES_MM
    cx, cy, cz = SKULL_CENTRE_MM
    mouth_elev = float(np.arcsin((MOUTH_HEIGHT_MM - cy) / b))
    elev = _warped(rows, -np.pi / 2, np.pi / 2, mouth_elev, *GRID_FOCUS_ROWS)
    azim = _warped(cols + 1, -np.pi, np.pi, 0.0, *GRID_FOCUS_COLS)[:-1]
    e, az = np.meshgrid(elev, azim, indexing="ij")
    ring = np.stack([cx + a * np.cos(e) * np.sin(az), cy + b * np.sin(e), cz + c * np.cos(e) * np.cos(az)], -1)
    verts = np.vstack([ring.reshape(-1, 3), [(cx, cy - b, cz), (cx, cy + b, cz)]])
    idx = np.arange(rows * cols).reshape(rows, cols)
    nxt = np.roll(idx, -1, axis=1)
    quads_a = np.stack([idx[:-1], idx[1:], nxt[1:]], -1).reshape(-1, 3)
    quads_b = np.stack([idx[:-1], nxt[1:], nxt[:-1]], -1).reshape(-1, 3)
    south, north = rows * cols, rows * cols + 1
    cap_s = np.stack([np.full(cols, south), idx[0], nxt[0]], -1)
    cap_n = np.stack([np.full(cols, north), nxt[-1], idx[-1]], -1)
    faces = np.vstack([quads_a, quads_b, cap_s, cap_n]).astype(np.int64)
    return verts, _orient_outward(verts, faces)


def _orient_outward(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Wind every triangle counter-clockwise seen from outside (the skull grid is star-shaped)."""
    tri = verts[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    inward = np.sum(normal * (tri.mean(axis=1) - np.array(SKULL_CENTRE_MM)), axis=1) < 0
    out = faces.copy()
    out[inward] = out[inward][:, [0, 2, 1]]
    return out


def standin_head(neutral_mm: np.ndarray, marker_names: Sequence[str], layout: Layout | None = None,
                 grid: tuple[int, int] = DEFAULT_GRID) -> StandinHead:
    """Build the stand-in head for a layout's neutral markers (see the module docstring).

    neutral_mm (K, 3) mm, canonical head frame; marker_names (K,); layout: groups and rigid flags
    (default: the built-in paper56 when it has every name).  grid: (rows, cols) of the skull's
    latitude-longitude grid.  Returns the mesh (rows * cols + 2 vertices, mm) and the neutral markers
    snapped onto its surface (K, 3) mm.
    """
    roles = marker_roles(marker_names, neutral_mm, layout)
    verts, faces = _skull_grid(*grid)
    neutral = roles.neutral_mm
    mirror = neutral[roles.mirrored] * np.array([-1.0, 1.0, 1.0])
    sculpt_r = _SCULPT_MM[_SCULPT_MM[:, 0] > 0] * np.array([-1.0, 1.0, 1.0])
    (ox, oy), (rx, ry) = FACE_OVAL_MM
    a, b, c = SKULL_SEMI_AXES_MM
    cx, cy, cz = SKULL_CENTRE_MM
    # anchors on the skull just outside the oval tie the height field to the skull where they blend
    t = np.linspace(0, 2 * np.pi, 28, endpoint=False)
    ring_xy = np.stack([ox + 1.12 * rx * np.cos(t), oy + 1.12 * ry * np.sin(t)], -1)
    q = 1 - ((ring_xy[:, 0] - cx) / a) ** 2 - ((ring_xy[:, 1] - cy) / b) ** 2
    keep = q > 0.02
    ring = np.column_stack([ring_xy[keep], cz + c * np.sqrt(q[keep])])
    ctrl = np.vstack([neutral, mirror, _SCULPT_MM, sculpt_r, ring])
    height = _tps2d(ctrl[:, :2], ctrl[:, 2], FACE_SMOOTHING)

    rho = np.hypot((verts[:, 0] - ox) / rx, (verts[:, 1] - oy) / ry)
    front = _smoothstep(0.1, 0.45, (verts[:, 2] - cz) / c)
    blend = front * (1.0 - _smoothstep(0.85, 1.1, rho))
    on_face = blend > 0
    out = verts.copy()
    out[on_face, 2] += blend[on_face] * (height(verts[on_face, :2]) - verts[on_face, 2])
    snapped = neutral.copy()
    skull_q = 1 - ((neutral[:, 0] - cx) / a) ** 2 - ((neutral[:, 1] - cy) / b) ** 2
    inside = skull_q > 0
    skull_z = cz + c * np.sqrt(np.clip(skull_q, 0, None))
    rho_k = np.hypot((neutral[:, 0] - ox) / rx, (neutral[:, 1] - oy) / ry)
    blend_k = _smoothstep(0.1, 0.45, (skull_z - cz) / c) * (1.0 - _smoothstep(0.85, 1.1, rho_k))
    surface_z = skull_z + blend_k * (height(neutral[:, :2]) - skull_z)
    snapped[inside, 2] = surface_z[inside]
    return StandinHead(mesh=FaceMesh(vertices_mm=out, faces=faces), neutral_mm=snapped)
