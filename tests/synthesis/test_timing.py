"""Timing: the record's checks, TextGrid and CSV files, constant rate."""

from __future__ import annotations

import numpy as np
import pytest
from praatio import textgrid

from db.errors import InputError
from synthesis.text import syllables_from_text
from synthesis.timing import file_timing
from synthesis.timing.base import SyllableTiming
from synthesis.timing.constant_rate import ConstantRateTiming
from synthesis.timing.csv_timing import CsvTiming
from synthesis.timing.textgrid import TextGridTiming

TEXT = syllables_from_text("你好，世界")


def _textgrid(path, tiers):
    tg = textgrid.Textgrid()
    end = max(e[1] for _, entries in tiers for e in entries) + 0.2
    for name, entries in tiers:
        tg.addTier(textgrid.IntervalTier(name, entries, 0.0, end))
    tg.addTier(textgrid.PointTier("events", [(0.05, "click")], 0.0, end))
    tg.save(str(path), format="long_textgrid", includeBlankSpaces=True)
    return path


SYLLABLE_TIER = [(0.10, 0.30, "ni3"), (0.30, 0.55, "hao3"), (0.70, 0.90, "shi4"), (0.90, 1.20, "jie4")]
PHONE_TIER = [(0.10, 0.18, "n"), (0.18, 0.30, "i3"), (0.30, 0.38, "h"), (0.38, 0.55, "ao3"), (0.55, 0.70, "sil"),
              (0.70, 0.80, "sh"), (0.80, 0.90, "i4"), (0.90, 1.00, "j"), (1.00, 1.20, "ie4")]


def test_record_checks_name_the_row():
    with pytest.raises(InputError, match=r"interval 2 .*overlaps interval 1"):
        SyllableTiming(("ni", "hao"), np.array([0.0, 0.1]), np.array([0.2, 0.3]))
    with pytest.raises(InputError, match="starts before 0"):
        SyllableTiming(("ni",), np.array([-0.1]), np.array([0.2]))
    with pytest.raises(InputError, match="zero length"):
        SyllableTiming(("ni", "hao"), np.array([0.0, 0.2]), np.array([0.2, 0.2]))
    with pytest.raises(InputError, match="ends before it starts"):
        SyllableTiming(("ni",), np.array([0.3]), np.array([0.2]))
    with pytest.raises(InputError, match="not a number"):
        SyllableTiming(("ni",), np.array([np.nan]), np.array([0.2]))


def test_contiguous_fills_gaps_with_pauses():
    t = SyllableTiming(("ni", None, "hao"), np.array([0.1, 0.3, 0.6]), np.array([0.3, 0.5, 0.8])).contiguous()
    assert t.syllables == (None, "ni", None, "hao")
    np.testing.assert_allclose(t.start_s, [0.0, 0.1, 0.3, 0.6])
    np.testing.assert_allclose(t.end_s, [0.1, 0.3, 0.6, 0.8])


def test_textgrid_syllable_tier(tmp_path):
    path = _textgrid(tmp_path / "s.TextGrid", [("syllables", SYLLABLE_TIER)])
    t = TextGridTiming(path).timing(TEXT)
    assert t.spoken == ["ni", "hao", "shi", "jie"]
    spoken = [i for i, s in enumerate(t.syllables) if s]
    np.testing.assert_allclose(t.start_s[spoken], [0.1, 0.3, 0.7, 0.9])
    np.testing.assert_allclose(t.end_s[spoken], [0.3, 0.55, 0.9, 1.2])


def test_textgrid_phone_tier_is_found_and_joined(tmp_path):
    path = _textgrid(tmp_path / "p.TextGrid", [("words", [(0.1, 1.2, "nihao shijie")]), ("phones", PHONE_TIER)])
    t = file_timing(path).timing(TEXT)
    assert t.spoken == ["ni", "hao", "shi", "jie"]
    spoken = [i for i, s in enumerate(t.syllables) if s]
    np.testing.assert_allclose(t.start_s[spoken], [0.1, 0.3, 0.7, 0.9])
    np.testing.assert_allclose(t.end_s[spoken], [0.3, 0.55, 0.9, 1.2])
    assert TextGridTiming(path, tier="phones").timing(TEXT).spoken == t.spoken


def test_textgrid_label_mismatch_names_label_and_time(tmp_path):
    wrong = [*SYLLABLE_TIER[:2], (0.70, 0.90, "ma"), SYLLABLE_TIER[3]]
    path = _textgrid(tmp_path / "w.TextGrid", [("syllables", wrong)])
    with pytest.raises(InputError, match=r"label 'ma' at 0\.700-0\.900 s .*differs from the text's syllable 3 'shi'"):
        TextGridTiming(path).timing(TEXT)
    short = _textgrid(tmp_path / "short.TextGrid", [("syllables", SYLLABLE_TIER[:3])])
    with pytest.raises(InputError, match="labels 3 syllables but the text has 4"):
        TextGridTiming(short).timing(TEXT)


def test_textgrid_bad_tier_and_file(tmp_path):
    path = _textgrid(tmp_path / "s.TextGrid", [("syllables", SYLLABLE_TIER)])
    with pytest.raises(InputError, match="no interval tier 'words'.*syllables"):
        TextGridTiming(path, tier="words").timing(TEXT)
    bad = tmp_path / "bad.TextGrid"
    bad.write_text("hello")
    with pytest.raises(InputError, match="not a readable Praat TextGrid"):
        TextGridTiming(bad).timing(TEXT)
    with pytest.raises(InputError, match="not found"):
        TextGridTiming(tmp_path / "none.TextGrid").timing(TEXT)


def _csv(path, rows):
    path.write_text("syllable,start_s,end_s\n" + "".join(f"{r}\n" for r in rows), encoding="utf-8")
    return path


def test_csv_timing(tmp_path):
    path = _csv(tmp_path / "t.csv", ["ni3,0.0,0.2", "hao,0.2,0.45", "sil,0.45,0.6", "世,0.6,0.8", "jie,0.8,1.0"])
    t = CsvTiming(path).timing(TEXT)
    assert t.syllables == ("ni", "hao", None, "shi", "jie")
    np.testing.assert_allclose(t.end_s, [0.2, 0.45, 0.6, 0.8, 1.0])


@pytest.mark.parametrize(("rows", "match"), [
    (["ni,0.0,0.3", "hao,0.2,0.4", "shi,0.4,0.6", "jie,0.6,0.8"], r"line 3 .*overlaps line 2"),
    (["ni,-0.1,0.3", "hao,0.3,0.4", "shi,0.4,0.6", "jie,0.6,0.8"], r"line 2 .*starts before 0"),
    (["ni,0.0,0.3", "hao,0.3,0.3", "shi,0.4,0.6", "jie,0.6,0.8"], r"line 3 .*zero length"),
    (["ni,0.0,x"], r"t\.csv:2: start_s and end_s must be numbers"),
    (["ni,0.0,0.3", "ma,0.3,0.4", "shi,0.4,0.6", "jie,0.6,0.8"], r"label 'ma' .*syllable 2 'hao'"),
])
def test_bad_csv(tmp_path, rows, match):
    with pytest.raises(InputError, match=match):
        CsvTiming(_csv(tmp_path / "t.csv", rows)).timing(TEXT)


def test_csv_header_and_suffix(tmp_path):
    bad = tmp_path / "h.csv"
    bad.write_text("a,b,c\nni,0,1\n")
    with pytest.raises(InputError, match="header must be syllable,start_s,end_s"):
        CsvTiming(bad).timing(TEXT)
    with pytest.raises(InputError, match=r"\.TextGrid or a \.csv"):
        file_timing(tmp_path / "t.json")


def test_constant_rate():
    t = ConstantRateTiming(4.0, pause_s=0.5).timing(TEXT)
    assert t.syllables == ("ni", "hao", None, "shi", "jie")
    np.testing.assert_allclose(t.end_s - t.start_s, [0.25, 0.25, 0.5, 0.25, 0.25])
    assert t.end_time_s == pytest.approx(1.5)
    with pytest.raises(InputError, match="speaking rate"):
        ConstantRateTiming(0.0).timing(TEXT)
