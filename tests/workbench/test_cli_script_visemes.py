"""``workbench script`` and ``workbench visemes``, run in-process."""

from __future__ import annotations

import csv
import re
from pathlib import Path

from db.visemes import default_grouping, read_grouping_csv, write_grouping_csv
from workbench.cli import main

DOC = Path(__file__).resolve().parents[2] / "docs" / "visemes.md"


def test_script_prints_105_units(capsys):
    assert main(["script"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 105
    units = [line.split()[1] for line in lines]
    assert units == default_grouping().units()
    assert re.match(r"\s*1\s+\w+\s+\S\s+V001_bilabial_", lines[0])


def test_script_csv_and_grouping(tmp_path, capsys):
    g = default_grouping()
    g.rows = [r if r.viseme != g.viseme_of("ba") else type(r)(r.phone, r.initial, r.final, r.viseme, "ma")
              for r in g.rows]
    grouping = tmp_path / "g.csv"
    write_grouping_csv(g, grouping)
    out = tmp_path / "script.csv"
    assert main(["script", "--grouping", str(grouping), "--csv", str(out)]) == 0
    capsys.readouterr()
    with open(out, encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 105
    assert rows[0]["unit"] == "ma" and rows[0]["character"] == "马"
    assert sum(len(r["phones"].split()) for r in rows) == 408


def test_docs_table_is_in_sync(capsys):
    assert main(["script", "--markdown"]) == 0
    table = capsys.readouterr().out
    doc = DOC.read_text(encoding="utf-8")
    inside = doc.split("<!-- table:start -->\n", 1)[1].split("<!-- table:end -->", 1)[0]
    assert inside == table, "docs/visemes.md is stale: regenerate its table with 'workbench script --markdown'"


def test_visemes_default_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "grouping.csv"
    assert main(["visemes", "default", "-o", str(out)]) == 0
    assert read_grouping_csv(out).rows == default_grouping().rows
    before = out.read_bytes()
    assert main(["visemes", "default", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "--force" in err
    assert out.read_bytes() == before
    assert main(["visemes", "default", "-o", str(out), "--force"]) == 0


def test_visemes_check_ok_and_broken(tmp_path, capsys):
    good = tmp_path / "good.csv"
    write_grouping_csv(default_grouping(), good)
    assert main(["visemes", "check", str(good)]) == 0
    assert capsys.readouterr().out.strip() == "ok: 408 phones, 105 visemes"

    lines = good.read_text(encoding="utf-8").splitlines()
    lines[2] = lines[2].replace(",ai,", ",ia,", 1)   # row 3: wrong final of 'ai'
    lines.append(lines[5])                            # duplicate phone on row 410
    broken = tmp_path / "broken.csv"
    broken.write_text("\n".join(lines) + "\n", encoding="utf-8")
    assert main(["visemes", "check", str(broken)]) == 2
    captured = capsys.readouterr()
    assert captured.out.splitlines()[0].startswith("row 3: phone 'ai' has final 'ia'")
    assert captured.out.splitlines()[1].startswith("row 410: ")
    err_lines = [line for line in captured.err.splitlines() if line.startswith("error:")]
    assert err_lines == [f"error: {broken} has 2 problems: fix the rows above"]


def test_visemes_check_missing_file(tmp_path, capsys):
    assert main(["visemes", "check", str(tmp_path / "none.csv")]) == 2
    assert "does not exist" in capsys.readouterr().err
