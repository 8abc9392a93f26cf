"""Text to syllables: Chinese characters, pinyin in every spelling, pauses and bad input."""

from __future__ import annotations

import pytest

from db.errors import InputError
from synthesis.text import syllables_from_text, syllables_of


def _syl(text):
    return [t.syllable for t in syllables_from_text(text)]


def test_chinese_characters_with_polyphones_resolved_by_phrase():
    assert _syl("重庆银行行长") == ["chong", "qing", "yin", "hang", "hang", "zhang"]
    assert _syl("长大") == ["zhang", "da"]
    assert _syl("绿女") == ["lv", "nv"]


@pytest.mark.parametrize("text", ["ni3 hao3", "ni hao", "nǐ hǎo", "ni3hao3", "NI3 HAO3", "nihao", "nǐhǎo"])
def test_pinyin_spellings(text):
    assert _syl(text) == ["ni", "hao"]


def test_u_umlaut_spellings_and_orthography():
    assert _syl("lü4 nu:3 nv3 ju xue") == ["lv", "nv", "nv", "ju", "xue"]
    assert _syl("xian") == ["xian"] and _syl("xi'an") == ["xi", "an"]


def test_tones_are_kept_on_the_side():
    assert [t.tone for t in syllables_from_text("你好吗")] == [3, 3, 5]
    assert [t.tone for t in syllables_from_text("ni3 hao ma0")] == [3, None, 5]
    assert [t.tone for t in syllables_from_text("nǐhǎo")] == [3, 3]


def test_punctuation_becomes_single_pauses_between_syllables():
    toks = syllables_from_text("“你好，，世界！”")
    assert [t.syllable for t in toks] == ["ni", "hao", None, "shi", "jie"]
    assert toks[2].source_text == "，，"
    assert _syl("ni hao, shi jie.") == ["ni", "hao", None, "shi", "jie"]
    assert syllables_of(toks) == ["ni", "hao", "shi", "jie"]
    assert toks[0].source_text == "你"


@pytest.mark.parametrize(("text", "match"), [
    ("", "empty"), ("   ", "empty"),
    ("。，！", "only punctuation"), ("...", "only punctuation"),
    ("nihoa", r"unknown syllable 'nihoa'.*did you mean"),
    ("ni3 xyz", r"unknown syllable 'xyz'"),
    ("嗯", r"unknown syllable 'n' \(from '嗯'\)"),
    ("我有3个", "number"), ("ni33", "tone"),
    ("ni $", r"cannot read '\$'"),
])
def test_bad_text(text, match):
    with pytest.raises(InputError, match=match):
        syllables_from_text(text)
