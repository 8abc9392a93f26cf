"""FaceDeformer: exact at the neutral, follows markers, leaves far vertices, opens the mouth."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from db.errors import InputError
from db.layout import load_layout
from synthesis.preview.deform import DEFAULT_INFLUENCE_MM, FaceDeformer
from synthesis.preview.roles import LOWER, UPPER
from synthesis.preview.standin import standin_head

LAYOUT = load_layout("paper56")
NAMES = LAYOUT.names
INDEX = {n: i for i, n in enumerate(NAMES)}


@pytest.fixture(scope="module")
def head():
    return standin_head(LAYOUT.neutral_mm, NAMES, grid=(100, 110))


@pytest.fixture(scope="module")
def deformer(head):
    return FaceDeformer(head.mesh.vertices_mm, head.neutral_mm, marker_names=NAMES, faces=head.mesh.faces)


@pytest.fixture(scope="module")
def probe(head):
    """A deformer whose vertices are the mesh's plus the markers themselves and the mirror images
    of the one-sided face markers (appended at the end, not part of any triangle)."""
    extra = np.vstack([head.neutral_mm, head.neutral_mm[[INDEX["jaw_l"]]] * [-1, 1, 1]])
    verts = np.vstack([head.mesh.vertices_mm, extra])
    d = FaceDeformer(verts, head.neutral_mm, marker_names=NAMES, faces=head.mesh.faces)
    return d, len(head.mesh.vertices_mm)


def jaw_open(neutral: np.ndarray, opening_mm: float = 10.0) -> np.ndarray:
    """Lower lip down by up to ``opening_mm`` (tapering to 0 at the corners), chin and jaw with it."""
    xyz = neutral.copy()
    side = np.array([LOWER if "_lower_" in n else UPPER if "_upper_" in n else 0 for n in NAMES])
    profile = np.clip(1 - (neutral[:, 0] / 27.0) ** 2, 0, 1)
    xyz[side == LOWER, 1] -= opening_mm * profile[side == LOWER]
    xyz[INDEX["chin_c"], 1] -= 1.2 * opening_mm
    xyz[INDEX["jaw_l"], 1] -= 0.8 * opening_mm
    return xyz


def test_neutral_gives_the_neutral_vertices_exactly(head, deformer):
    out = deformer.deform(head.neutral_mm)
    assert np.array_equal(out, head.mesh.vertices_mm)
    frames = deformer.deform(np.stack([head.neutral_mm] * 3))
    assert frames.shape == (3, *head.mesh.vertices_mm.shape)
    assert np.array_equal(frames[2], head.mesh.vertices_mm)


def test_each_moving_marker_carries_the_vertex_at_its_position(head, probe):
    d, v = probe
    step = np.array([1.5, -2.0, 3.0])
    for k, name in enumerate(NAMES):
        xyz = head.neutral_mm.copy()
        xyz[k] += step
        moved = d.deform(xyz)[v + k] - head.neutral_mm[k]
        expected = np.zeros(3) if LAYOUT.markers[k].rigid else step
        np.testing.assert_allclose(moved, expected, atol=1e-6, err_msg=name)


def test_mirrored_face_marker_moves_the_other_side_mirrored(head, probe):
    d, v = probe
    xyz = head.neutral_mm.copy()
    xyz[INDEX["jaw_l"]] += (2.0, -6.0, 1.0)
    mirror_vertex = v + len(NAMES)
    moved = d.deform(xyz)[mirror_vertex] - d.vertices_mm[mirror_vertex]
    np.testing.assert_allclose(moved, (-2.0, -6.0, 1.0), atol=1e-6)


def test_vertices_beyond_the_influence_never_move(head, deformer):
    dist = np.min(np.linalg.norm(head.mesh.vertices_mm[:, None] - deformer.centres_mm[None], axis=-1), axis=1)
    far = dist > DEFAULT_INFLUENCE_MM
    assert far.sum() > len(far) // 3  # the back of the head
    rng = np.random.default_rng(3)
    xyz = head.neutral_mm + rng.normal(0, 4.0, head.neutral_mm.shape)
    out = deformer.deform(xyz)
    assert np.array_equal(out[far], head.mesh.vertices_mm[far])
    assert np.abs(out[~far] - head.mesh.vertices_mm[~far]).max() > 1.0


@settings(max_examples=25, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.integers(0, 2**31))
def test_deformation_is_linear_in_the_displacement(a, b, seed):
    """Linear while the lips do not cross (lip markers move in x and z only here; crossing lips are
    met half-way, which is not linear)."""
    d, neutral, base = _small()
    rng = np.random.default_rng(seed)
    u, w = rng.normal(0, 2, neutral.shape), rng.normal(0, 2, neutral.shape)
    lip = d.roles.is_lip
    u[lip, 1] = w[lip, 1] = 0.0
    lhs = d.deform(neutral + a * u + b * w) - base
    rhs = a * (d.deform(neutral + u) - base) + b * (d.deform(neutral + w) - base)
    np.testing.assert_allclose(lhs, rhs, atol=1e-8)


_SMALL = {}


def _small():
    if not _SMALL:
        h = standin_head(LAYOUT.neutral_mm, NAMES, grid=(60, 70))
        _SMALL["d"] = FaceDeformer(h.mesh.vertices_mm, h.neutral_mm, marker_names=NAMES, faces=h.mesh.faces)
        _SMALL["n"], _SMALL["v"] = h.neutral_mm, h.mesh.vertices_mm
    return _SMALL["d"], _SMALL["n"], _SMALL["v"]


def test_mouth_opens_instead_of_stretching(head, deformer):
    verts = head.mesh.vertices_mm
    out = deformer.deform(jaw_open(head.neutral_mm, 10.0))
    moved = np.linalg.norm(out - verts, axis=1)
    lips = (np.abs(verts[:, 0]) < 15) & (verts[:, 2] > 85)
    upper_lip = lips & (verts[:, 1] > -64) & (verts[:, 1] < -52)
    lower_lip = lips & (verts[:, 1] < -66) & (verts[:, 1] > -78)
    assert upper_lip.sum() > 20 and lower_lip.sum() > 20
    assert moved[upper_lip].max() < 0.5  # the upper lip stays
    assert moved[lower_lip].min() > 6.0  # the lower lip goes down with its markers
    # the triangles across the slit are the opening; no kept triangle between the lips is stretched
    assert deformer.mouth_faces.sum() > 10
    kept = head.mesh.faces[~deformer.mouth_faces]
    near_mouth = np.all(np.abs(verts[kept][:, :, 0]) < 15, axis=1) & np.all(np.abs(verts[kept][:, :, 1] + 65) < 6,
                                                                           axis=1)
    edge = lambda v, f: np.max(np.linalg.norm(v[f] - v[np.roll(f, 1, axis=1)], axis=-1), axis=1)  # noqa: E731
    assert np.max(edge(out, kept[near_mouth]) - edge(verts, kept[near_mouth])) < 1.5


def test_an_unmeasured_marker_is_taken_from_its_mirror_partner(head, deformer):
    xyz = jaw_open(head.neutral_mm)
    left, right = INDEX["lip_inner_lower_l2"], INDEX["lip_inner_lower_r2"]
    mirrored = xyz.copy()
    mirrored[left] = head.neutral_mm[left] + (xyz[right] - head.neutral_mm[right]) * [-1, 1, 1]
    xyz[left] = np.nan
    out, missing = deformer.deform_with_missing(xyz)
    assert np.array_equal(np.flatnonzero(missing), [left])
    np.testing.assert_allclose(out, deformer.deform(mirrored), atol=1e-9)


def test_an_unmeasured_midline_marker_is_interpolated_from_its_lip_not_frozen(head, probe):
    d, n = probe
    xyz = jaw_open(head.neutral_mm)
    k = INDEX["lip_outer_lower_c"]  # on the midline: its own partner, so interpolated
    truth = xyz[k].copy()
    xyz[k] = np.nan
    filled = d.deform(xyz)[n + k]
    assert np.linalg.norm(filled - truth) < 1.0  # the lower lip's own motion (10 mm down), not the neutral
    assert np.linalg.norm(filled - head.neutral_mm[k]) > 8.0


def test_lips_that_would_cross_meet_half_way(head, deformer):
    xyz = head.neutral_mm.copy()
    lower = np.array(["_lower_" in n for n in NAMES])
    xyz[lower, 1] += 6.0  # the lower lip pushed up through the upper one
    disp, _ = deformer.marker_displacements(xyz)
    y = head.neutral_mm[:, 1] + disp[:, 1]
    pairs = deformer.roles.lip_pairs
    assert len(pairs) >= 15
    assert np.all(y[pairs[:, 0]] >= y[pairs[:, 1]] - 1e-9)
    out = deformer.deform(xyz)
    verts = head.mesh.vertices_mm
    x_right, x_left = deformer.roles.corner_x_mm
    rows = (np.abs(verts[:, 1] - deformer.roles.slit_y_at(verts[:, 0])) < 1.5) & (verts[:, 0] > x_right + 3) & (
        verts[:, 0] < x_left - 3) & (verts[:, 2] > 80)  # the lips' edges along the slit, front of the face
    column = np.round(verts[:, 0]).astype(int)
    checked = 0
    for c in np.unique(column[rows]):
        up = rows & (column == c) & (deformer.upperness > 0.5)
        lo = rows & (column == c) & (deformer.upperness < 0.5)
        if up.any() and lo.any():
            assert out[lo, 1].max() <= out[up, 1].min() + 0.3, f"the lips cross at x = {c} mm"
            checked += 1
    assert checked >= 20


def _cut_plane():
    """A flat face-sized sheet at z = 95 mm with the mouth slit cut at y = -65 mm (coincident rows)."""
    xs, ys = np.linspace(-70, 70, 71), np.linspace(-115, 45, 81)  # 2 mm grid, a row at y = -65
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    verts = np.column_stack([grid, np.full(len(grid), 95.0)])
    idx = np.arange(len(grid)).reshape(len(xs), len(ys))
    slit_row = int(np.argmin(np.abs(ys + 65)))
    cut = (np.abs(xs) < 25)
    dup = {int(idx[i, slit_row]): len(verts) + n for n, i in enumerate(np.flatnonzero(cut))}
    verts = np.vstack([verts, verts[list(dup)]])
    faces = []
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            a, b, c, d = idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]
            if j + 1 == slit_row:  # the row below the slit uses the lower copies
                c, d = dup.get(int(c), c), dup.get(int(d), d)
            faces += [(a, b, c), (a, c, d)]
    return verts, np.array(faces), np.array(list(dup)), np.array(list(dup.values()))


def test_a_mesh_with_its_own_slit_splits_along_it():
    verts, faces, upper_row, lower_row = _cut_plane()
    neutral = LAYOUT.neutral_mm.copy()
    neutral[:, 2] = 95.0
    d = FaceDeformer(verts, neutral, marker_names=NAMES, faces=faces)
    inside = np.abs(verts[upper_row, 0]) < 20
    assert np.all(d.upperness[upper_row[inside]] == 1.0)
    assert np.all(d.upperness[lower_row[inside]] == 0.0)
    assert not d.mouth_faces.any()  # nothing to hide: the mesh is already cut
    out = d.deform(jaw_open(neutral, 8.0))
    centre = np.argmin(np.abs(verts[upper_row, 0]))
    gap = out[upper_row[centre], 1] - out[lower_row[centre], 1]
    assert gap > 5.0


def test_bad_inputs_are_input_errors(head):
    with pytest.raises(InputError, match="does not fit the markers"):
        FaceDeformer(head.mesh.vertices_mm / 1000.0, head.neutral_mm, marker_names=NAMES)
    with pytest.raises(InputError, match="kernel"):
        FaceDeformer(head.mesh.vertices_mm, head.neutral_mm, marker_names=NAMES, kernel="cubic")
    with pytest.raises(InputError, match="influence_mm"):
        FaceDeformer(head.mesh.vertices_mm, head.neutral_mm, marker_names=NAMES, influence_mm=0)
    d = FaceDeformer(head.mesh.vertices_mm, head.neutral_mm, marker_names=NAMES, split_lips=False)
    with pytest.raises(InputError, match="expected"):
        d.deform(head.neutral_mm[:10])


def test_gaussian_kernel_also_interpolates_the_markers(head):
    verts = np.vstack([head.mesh.vertices_mm, head.neutral_mm])
    d = FaceDeformer(verts, head.neutral_mm, marker_names=NAMES, faces=head.mesh.faces, kernel="gaussian")
    xyz = jaw_open(head.neutral_mm)
    out = d.deform(xyz)[len(head.mesh.vertices_mm):]
    moving = ~LAYOUT.rigid_mask
    np.testing.assert_allclose(out[moving], xyz[moving], atol=1e-5)


def test_a_cut_slit_splits_right_when_inner_lip_markers_sit_next_to_it():
    """A measured neutral puts the inner-lip markers a fraction of a mm from the slit, where the two
    coincident rows of the cut are the nearest vertices: each lip must still get its own copy (else
    one lip's edge moves with the other and a flap tears across the open mouth)."""
    verts, faces, upper_row, lower_row = _cut_plane()
    neutral = LAYOUT.neutral_mm.copy()
    neutral[:, 2] = 95.0
    for k, name in enumerate(NAMES):
        if name.startswith("lip_inner_upper"):
            neutral[k, 1] = -65.0 + 0.4
        elif name.startswith("lip_inner_lower"):
            neutral[k, 1] = -65.0 - 0.4
    d = FaceDeformer(verts, neutral, marker_names=NAMES, faces=faces)
    inside = np.abs(verts[upper_row, 0]) < 20
    assert np.all(d.upperness[upper_row[inside]] == 1.0)
    assert np.all(d.upperness[lower_row[inside]] == 0.0)
