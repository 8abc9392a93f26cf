"""The schema's one table of datasets agrees with the writer, the module docstring and the docs."""

from __future__ import annotations

import re

import h5py

from db import schema
from db.schema import DATASETS, match_shape
from db.writer import write_database
from tests.conftest import ROOT
from tests.db.fakes import make_database


def _template(path: str) -> str:
    """``units/ba/xyz`` -> ``/units/{unit}/xyz``."""
    for group, key in (("units", "unit"), ("sentences", "sentence"), ("calibration", "camera")):
        path = re.sub(rf"^{group}/[^/]+/", f"{group}/{{{key}}}/", path)
    return "/" + path


def test_writer_writes_exactly_the_specified_datasets(tmp_path):
    path = write_database(make_database(), tmp_path / "full.h5")
    found: set[str] = set()
    with h5py.File(path) as f:
        f.visititems(lambda name, obj: found.add(_template(name)) if isinstance(obj, h5py.Dataset) else None)
    assert found == set(DATASETS)


def test_module_docstring_lists_every_dataset():
    lines = schema.__doc__.splitlines()
    for spec in DATASETS.values():
        row = [line for line in lines if line.strip().startswith(spec.display_path + " ")]
        assert len(row) == 1, spec.display_path
        assert f" {spec.shape_text()} " in row[0] and f" {spec.dtype} " in row[0], row[0]
        assert row[0].split()[-2:] == ["yes" if spec.nan_ok else "no", "yes" if spec.required else "ext"], row[0]


def test_docs_table_is_the_schema():
    doc = (ROOT / "docs" / "database.md").read_text(encoding="utf-8")
    missing = [spec.doc_row() for spec in DATASETS.values() if spec.doc_row() not in doc]
    assert not missing, "docs/database.md lacks rows (regenerate from db.schema.DATASETS):\n" + "\n".join(missing)


def test_shape_matching_binds_letters_once():
    xyz, raw, bounds = DATASETS["/units/{unit}/xyz"], DATASETS["/units/{unit}/raw_xyz"], \
        DATASETS["/sentences/{sentence}/boundaries_s"]
    dims = {"K": 56}
    assert match_shape(xyz, (25, 56, 3), dims) and dims == {"K": 56, "N": 25}
    assert not match_shape(raw, (24, 56, 3), dims) and match_shape(raw, (25, 56, 3), dims)
    assert not match_shape(xyz, (25, 55, 3), {"K": 56}) and not match_shape(xyz, None, {})
    assert xyz.shape_text({"K": 56}) == "(N, 56, 3)" and bounds.shape_text({"S": 2}) == "(3,)"
    dims = {"S": 2}
    assert match_shape(bounds, (3,), dims) and not match_shape(bounds, (2,), {"S": 2})
    assert not match_shape(DATASETS["/face/vertices_mm"], (schema.MAX_DIM + 1, 3), {})
