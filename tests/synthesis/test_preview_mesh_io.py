"""load_face_mesh: FaceMesh, PolyData and PLY/OBJ/STL files in; a checked FaceMesh in mm out."""

from __future__ import annotations

import numpy as np
import pytest

from db.errors import InputError
from db.records import FaceMesh
from synthesis.preview.mesh_io import load_face_mesh, to_polydata, write_face_mesh


@pytest.fixture(scope="module")
def tetra() -> FaceMesh:
    verts = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], dtype=np.float64)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)
    return FaceMesh(vertices_mm=verts, faces=faces)


def test_facemesh_and_duck_typed_meshes_pass_through(tetra):
    got = load_face_mesh(tetra)
    assert isinstance(got, FaceMesh)
    np.testing.assert_array_equal(got.vertices_mm, tetra.vertices_mm)
    np.testing.assert_array_equal(got.faces, tetra.faces)

    class Duck:
        vertices_mm = tetra.vertices_mm / 1000.0
        faces = tetra.faces

    np.testing.assert_allclose(load_face_mesh(Duck(), scale_to_mm=1000.0).vertices_mm, tetra.vertices_mm)


def test_ply_round_trip_keeps_vertices_and_triangles(tmp_path, tetra):
    path = write_face_mesh(tetra, tmp_path / "face_mesh.ply")
    assert path.is_file() and not list(tmp_path.glob(".*part"))
    got = load_face_mesh(path)
    np.testing.assert_allclose(got.vertices_mm, tetra.vertices_mm)
    np.testing.assert_array_equal(np.sort(got.faces, axis=1), np.sort(tetra.faces, axis=1))


def test_stl_corners_are_merged_and_quads_are_split(tmp_path):
    import pyvista as pv

    plane = pv.Plane(i_resolution=4, j_resolution=3)  # 20 points, 12 quads
    plane.save(str(tmp_path / "plane.stl"))  # STL: every triangle with its own corners
    got = load_face_mesh(tmp_path / "plane.stl")
    assert len(got.vertices_mm) == 20 and len(got.faces) == 24
    assert load_face_mesh(plane).faces.shape == (24, 3)


def test_obj_loads_in_metres_with_a_scale(tmp_path):
    import pyvista as pv

    pv.Sphere(radius=0.1).save(str(tmp_path / "head.obj"))
    got = load_face_mesh(tmp_path / "head.obj", scale_to_mm=1000.0)
    np.testing.assert_allclose(np.linalg.norm(got.vertices_mm, axis=1), 100.0, atol=0.5)


@pytest.mark.parametrize("name, content, message", [
    ("missing.ply", None, "is missing"),
    ("notes.txt", b"hello", "unknown type"),
    ("broken.ply", b"ply\nformat nonsense\n", "cannot be read|no faces"),
])
def test_bad_files_are_input_errors(tmp_path, name, content, message):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError, match=message):
        load_face_mesh(path)


def test_point_cloud_and_bad_arrays_are_input_errors(tmp_path, tetra):
    import pyvista as pv

    pv.PolyData(np.random.default_rng(0).normal(size=(30, 3))).save(str(tmp_path / "cloud.vtp"))
    with pytest.raises(InputError, match="no faces|no triangles"):
        load_face_mesh(tmp_path / "cloud.vtp")

    class Bad:
        vertices_mm = np.full((4, 3), np.nan)
        faces = tetra.faces

    with pytest.raises(InputError, match="NaN"):
        load_face_mesh(Bad())
    with pytest.raises(InputError, match="cannot use"):
        load_face_mesh(42)
    with pytest.raises(InputError, match="scale_to_mm"):
        load_face_mesh(tetra, scale_to_mm=0.0)


def test_to_polydata_uses_the_requested_triangles(tetra):
    poly = to_polydata(tetra, tetra.faces[:2], dtype=np.float32)
    assert poly.n_cells == 2 and poly.points.dtype == np.float32
