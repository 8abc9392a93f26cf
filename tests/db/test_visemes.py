"""The viseme grouping: the default 105, validation, CSV round trip, examples."""

from __future__ import annotations

import csv
from collections import Counter
from dataclasses import replace

import pytest

from db.errors import InputError
from db.phones import PHONES, phone
from db.visemes import (
    CSV_COLUMNS,
    Grouping,
    GroupingRow,
    default_grouping,
    example_character,
    final_distance,
    read_grouping_csv,
    read_grouping_csv_lenient,
    recording_script,
    validate,
    write_grouping_csv,
)


@pytest.fixture(scope="module")
def g() -> Grouping:
    return default_grouping()


def test_default_has_105_visemes_covering_408_once(g):
    assert len(g.visemes()) == 105
    assert sorted(r.phone for r in g.rows) == sorted(p.syllable for p in PHONES)
    assert validate(g) == []
    assert len(g.units()) == 105 and len(set(g.units())) == 105


def test_each_unit_belongs_to_its_viseme(g):
    for v in g.visemes():
        assert g.unit_of_viseme(v) in g.members(v)
        assert g.viseme_of(g.unit_of_viseme(v)) == v


def test_consonant_classes_never_share_a_viseme(g):
    for v in g.visemes():
        assert len({phone(s).consonant_class for s in g.members(v)}) == 1, v


def test_merges_follow_the_mouth(g):
    # -n and -ng look alike and merge; open a and spread i never do.
    assert g.viseme_of("ban") == g.viseme_of("bang")
    assert g.viseme_of("ba") != g.viseme_of("bi")
    assert g.viseme_of("zhuan") == g.viseme_of("zhuang")
    assert g.viseme_of("da") != g.viseme_of("du")
    assert final_distance("an", "ang") < final_distance("an", "i")
    assert final_distance("u", "u") == 0.0


def test_viseme_ids_are_readable_and_stable(g):
    assert g.viseme_of("ba").startswith("V001_bilabial_")
    assert g.viseme_of("yuan").startswith("V1") and "_zero_" in g.viseme_of("yuan")
    assert g.unit_for("lǘ") == g.unit_of_viseme(g.viseme_of("lv"))


def test_lookups_reject_unknowns(g):
    with pytest.raises(InputError, match="unknown syllable 'bx'"):
        g.viseme_of("bx")
    with pytest.raises(InputError, match="unknown viseme 'V999'"):
        g.unit_of_viseme("V999")
    partial = Grouping([r for r in g.rows if r.phone != "ba"])
    with pytest.raises(InputError, match="not in this grouping"):
        partial.viseme_of("ba")


def test_csv_round_trip(g, tmp_path):
    path = tmp_path / "grouping.csv"
    write_grouping_csv(g, path)
    with open(path, encoding="utf-8", newline="") as fh:
        assert next(csv.reader(fh)) == list(CSV_COLUMNS)
    back = read_grouping_csv(path)
    assert back.rows == g.rows


def _write_rows(path, rows):
    with open(path, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        w.writerows((r.phone, r.initial, r.final, r.viseme, r.unit) for r in rows)


def _edited(g, tmp_path, edit):
    rows = list(g.rows)
    edit(rows)
    path = tmp_path / "edited.csv"
    _write_rows(path, rows)
    return read_grouping_csv_lenient(path)[1], rows


def test_duplicate_phone_reported_on_its_row(g, tmp_path):
    problems, rows = _edited(g, tmp_path, lambda rows: rows.insert(5, rows[0]))
    assert [(p.row, "twice" in p.message) for p in problems] == [(7, True)]


def test_missing_phone_is_file_level(g, tmp_path):
    problems, _ = _edited(g, tmp_path, lambda rows: rows.pop(rows.index(next(r for r in rows if r.phone == "xue"))))
    assert len(problems) == 1 and problems[0].row == 0 and "xue" in problems[0].message


def test_unknown_phone_reported_with_suggestions(g, tmp_path):
    def edit(rows):
        rows.append(GroupingRow("bx", "b", "x", rows[0].viseme, rows[0].unit))
    problems, rows = _edited(g, tmp_path, edit)
    assert [p.row for p in problems] == [len(rows) + 1]
    assert "unknown phone 'bx'" in problems[0].message and "did you mean" in problems[0].message


def test_viseme_with_two_units(g, tmp_path):
    v = g.viseme_of("ba")
    rows_of_v = [i for i, r in enumerate(g.rows) if r.viseme == v]
    other = next(s for s in g.members(v) if s != g.unit_of_viseme(v))

    def edit(rows):
        rows[rows_of_v[1]] = replace(rows[rows_of_v[1]], unit=other)
    problems, _ = _edited(g, tmp_path, edit)
    assert [p.row for p in problems] == [rows_of_v[1] + 2]
    assert "same unit" in problems[0].message


def test_unit_not_in_its_viseme(g, tmp_path):
    v = g.viseme_of("ga")
    idx = [i for i, r in enumerate(g.rows) if r.viseme == v]

    def edit(rows):
        for i in idx:
            rows[i] = replace(rows[i], unit="ba")
    problems, _ = _edited(g, tmp_path, edit)
    assert [p.row for p in problems] == [idx[0] + 2]
    assert "not one of its phones" in problems[0].message


def test_wrong_initial_and_final(g, tmp_path):
    i = next(i for i, r in enumerate(g.rows) if r.phone == "zhuang")

    def edit(rows):
        rows[i] = replace(rows[i], initial="z", final="uan")
    problems, _ = _edited(g, tmp_path, edit)
    assert [p.row for p in problems] == [i + 2, i + 2]
    assert "initial 'z', expected 'zh'" in problems[0].message
    assert "final 'uan', expected 'uang'" in problems[1].message


def test_validate_numbers_rows_like_a_csv(g):
    rows = list(g.rows)
    rows[0] = replace(rows[0], viseme="")
    assert [p.row for p in validate(Grouping(rows))] == [2]


def test_strict_reader_summarizes_problems(g, tmp_path):
    rows = list(g.rows)
    rows[3] = replace(rows[3], initial="q")
    rows.append(rows[10])
    path = tmp_path / "bad.csv"
    _write_rows(path, rows)
    with pytest.raises(InputError, match=r"has 2 problem\(s\): row 5: .*; row 410: .*visemes check"):
        read_grouping_csv(path)


def test_reader_bad_files(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        read_grouping_csv(tmp_path / "nope.csv")
    bad = tmp_path / "header.csv"
    bad.write_text("phone,viseme\nba,V1\n", encoding="utf-8")
    with pytest.raises(InputError, match="lacks column.*initial, final, unit"):
        read_grouping_csv(bad)
    latin = tmp_path / "latin.csv"
    latin.write_bytes("phone,initial,final,viseme,unit\nl\xfc,l,v,V,lv\n".encode("latin-1"))
    with pytest.raises(InputError, match="not UTF-8"):
        read_grouping_csv(latin)


def test_reader_tolerates_bom_blank_lines_and_u_umlaut(g, tmp_path):
    path = tmp_path / "excel.csv"
    write_grouping_csv(g, path)
    text = path.read_text(encoding="utf-8").replace("\nlv,", "\n\nlü,", 1)
    path.write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    back, problems = read_grouping_csv_lenient(path)
    assert problems == [] and back.rows == g.rows


def test_example_characters_are_read_as_their_syllable():
    from pypinyin import Style, pinyin

    assert example_character("ba") == "八"
    assert example_character("lǚ") == example_character("lv")
    chars = Counter()
    for p in PHONES:
        ch = example_character(p.syllable)
        readings = {r for r in pinyin(ch, style=Style.NORMAL, heteronym=True, v_to_u=False)[0]}
        assert p.syllable in {r.replace("ü", "v") for r in readings}, (p.syllable, ch, readings)
        chars[ch] += 1
    assert max(chars.values()) <= 2  # 得 de/dei at most shares


def test_recording_script_one_entry_per_viseme(g):
    script = recording_script(g)
    assert len(script) == 105
    assert sum(len(e.phones) for e in script) == 408
    assert all(e.unit in e.phones for e in script)
