"""Atomic outputs: a failure never leaves a half file and never destroys the old one."""

import os
import stat

import pytest

from db.atomic import atomic_dir, atomic_path, write_text_atomic


def test_success_replaces_target_with_normal_permissions(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    write_text_atomic(target, "new")
    assert target.read_text() == "new"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_failure_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "db.h5"
    target.write_text("previous version")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            assert tmp.suffix == ".part" and tmp.name.startswith(".db.h5.")
            tmp.write_text("half")
            raise RuntimeError("crash mid-write")
    assert target.read_text() == "previous version"
    assert [p.name for p in tmp_path.iterdir()] == ["db.h5"]


def test_atomic_dir_swaps_in_a_complete_folder(tmp_path):
    target = tmp_path / "csv"
    target.mkdir()
    (target / "old.csv").write_text("x")
    with pytest.raises(ValueError):
        with atomic_dir(target) as tmp:
            (tmp / "half.csv").write_text("y")
            raise ValueError
    assert sorted(p.name for p in target.iterdir()) == ["old.csv"]
    with atomic_dir(target) as tmp:
        (tmp / "tracks.csv").write_text("z")
    assert sorted(p.name for p in target.iterdir()) == ["tracks.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["csv"]
