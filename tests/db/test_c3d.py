"""C3D interchange: our files read back with ezc3d itself, and a real third-party file reads right."""

from __future__ import annotations

import ezc3d
import numpy as np
import pytest

from db.c3d_io import export_units_c3d, read_c3d, write_c3d
from db.errors import InputError
from tests.db.fakes import MARKERS, make_database

#: C3D float storage is 32-bit: about 7 significant digits, ~1e-4 mm at a metre.
FLOAT32_TOL_MM = 1e-3


@pytest.fixture
def xyz():
    rng = np.random.default_rng(4)
    data = rng.normal(0.0, 40.0, (9, len(MARKERS), 3)) + [0.0, 0.0, 600.0]
    data[3, 1] = np.nan
    data[0, 4] = np.nan
    return data


def test_written_file_read_by_ezc3d(tmp_path, xyz):
    path = write_c3d(tmp_path / "ba.c3d", xyz, MARKERS, 25.0)
    c3d = ezc3d.c3d(str(path))
    assert c3d["parameters"]["POINT"]["LABELS"]["value"] == list(MARKERS)
    assert c3d["parameters"]["POINT"]["UNITS"]["value"] == ["mm"]
    assert c3d["parameters"]["POINT"]["RATE"]["value"][0] == 25.0
    assert c3d["header"]["points"]["size"] == 5 and c3d["header"]["points"]["last_frame"] == 8
    points = c3d["data"]["points"][:3].transpose(2, 1, 0)  # (N, K, 3)
    residuals = c3d["data"]["meta_points"]["residuals"][0].T  # (N, K)
    invalid = np.isnan(xyz).any(axis=2)
    np.testing.assert_array_equal(residuals < 0, invalid)
    np.testing.assert_allclose(points[~invalid], xyz[~invalid], atol=FLOAT32_TOL_MM)


def test_round_trip_keeps_nan_where_nan(tmp_path, xyz):
    back = read_c3d(write_c3d(tmp_path / "ba.c3d", xyz, MARKERS, 25.0))
    assert back.labels == MARKERS and back.rate_hz == 25.0 and back.units == "mm"
    np.testing.assert_array_equal(np.isnan(back.xyz_mm), np.isnan(xyz))
    np.testing.assert_allclose(back.xyz_mm, xyz, atol=FLOAT32_TOL_MM)
    assert [p.name for p in tmp_path.iterdir()] == ["ba.c3d"]  # no temporary left


def test_metres_are_converted(tmp_path):
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = ["a"]
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["m"]
    c3d["data"]["points"] = np.array([[[0.5]], [[0.25]], [[1.0]], [[1.0]]])
    c3d.write(str(tmp_path / "m.c3d"))
    np.testing.assert_allclose(read_c3d(tmp_path / "m.c3d").xyz_mm[0, 0], [500.0, 250.0, 1000.0])


def test_optotrak_fixture(shared_fixtures):
    """The values ezc3d's own test asserts for this file (fixtures/c3d/README.md)."""
    data = read_c3d(shared_fixtures / "c3d" / "Optotrak.c3d")
    assert len(data.labels) == len(data.descriptions) == len(data.point_units) == 54
    assert data.rate_hz == 30.0 and data.n_frames == 29
    assert (data.first_frame, data.last_frame) == (0, 28)
    assert data.scale == pytest.approx(-7.8661418)
    assert len(data.groups) == 3 and data.units == "mm"
    invalid = data.residuals < 0
    np.testing.assert_array_equal(np.isnan(data.xyz_mm).any(axis=2), invalid)
    assert np.isnan(data.xyz_mm[invalid]).all() and np.isfinite(data.xyz_mm[~invalid]).all()
    assert invalid.mean() == pytest.approx(0.04, abs=0.01)


def test_bad_input(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_c3d(tmp_path / "none.c3d")
    (tmp_path / "x.c3d").write_bytes(b"not a c3d file at all")
    with pytest.raises(InputError, match="is not a readable C3D file"):
        read_c3d(tmp_path / "x.c3d")
    with pytest.raises(ValueError, match=r"expected \(N, 2, 3\)"):
        write_c3d(tmp_path / "y.c3d", np.zeros((3, 5, 3)), ["a", "b"], 25.0)


def test_export_units_in_either_frame(tmp_path):
    db = make_database()
    head = export_units_c3d(db, tmp_path / "head")
    assert sorted(p.name for p in head) == ["ba.c3d", "lv.c3d", "ma.c3d"]
    world = export_units_c3d(db, tmp_path / "world", units=["ma"], frame="world")
    np.testing.assert_allclose(read_c3d(head[1]).xyz_mm, db.units["ma"].xyz_mm, atol=FLOAT32_TOL_MM)
    np.testing.assert_allclose(read_c3d(world[0]).xyz_mm, db.units["ma"].raw_xyz_mm, atol=FLOAT32_TOL_MM)
    with pytest.raises(InputError, match="the database has no unit 'zi'"):
        export_units_c3d(db, tmp_path / "x", units=["zi"])
    with pytest.raises(InputError, match="unknown frame 'camera'"):
        export_units_c3d(db, tmp_path / "x", frame="camera")
