"""The phone inventory: 408 syllables derived from pypinyin, split and classed."""

from __future__ import annotations

import pytest

from db.errors import InputError
from db.phones import (
    CONSONANT_CLASSES,
    INITIAL_CLASS,
    PHONES,
    U1_FINALS,
    is_syllable,
    nearest_syllables,
    normalize_syllable,
    phone,
    pypinyin_syllables,
    spell,
)


def test_exactly_408_unique_sorted_syllables():
    names = [p.syllable for p in PHONES]
    assert len(names) == 408
    assert len(set(names)) == 408
    assert names == sorted(names)


def test_every_phone_is_a_pypinyin_reading_of_a_common_character():
    assert {p.syllable for p in PHONES} <= pypinyin_syllables(common_only=True)


@pytest.mark.parametrize("p", PHONES, ids=lambda p: p.syllable)
def test_initial_and_final_recombine_to_the_syllable(p):
    assert spell(p.initial, p.final) == p.syllable


def test_initial_final_pairs_are_unique():
    assert len({(p.initial, p.final) for p in PHONES}) == 408


def test_classes_in_range_and_consistent():
    for p in PHONES:
        assert p.consonant_class in CONSONANT_CLASSES
        assert p.consonant_class == INITIAL_CLASS[p.initial]
        assert p.vowel_type in ("single", "diphthong", "nasal")
        assert p.start_class in ("U1", "U2") and p.end_class in ("U1", "U2")
        assert (p.end_class == "U1") == (p.final in U1_FINALS)
        if p.initial:
            assert p.start_class == "U1"


def test_y_and_w_are_not_initials_and_u_umlaut_spelling():
    assert phone("yuan").initial == "" and phone("yuan").final == "van"
    assert phone("wu").initial == "" and phone("wu").final == "u"
    assert phone("ju").final == "v" and phone("xue").final == "ve"
    assert phone("liu").final == "iou" and phone("gui").final == "uei" and phone("lun").final == "uen"
    assert phone("yo").final == "io" and phone("o").final == "o"
    for s in ("lv", "nv", "lve", "nve", "ju", "yuan", "xue"):
        assert is_syllable(s)
    assert normalize_syllable("jv") == "ju" and normalize_syllable("yvan") == "yuan"
    assert not is_syllable("lue")  # lüe is spelled lve


def test_known_facts():
    ba = phone("ba")
    assert (ba.consonant_class, ba.start_class, ba.end_class, ba.vowel_type) == ("bilabial", "U1", "U2", "single")
    an = phone("an")
    assert (an.consonant_class, an.start_class, an.end_class) == ("none", "U1", "U1")
    zhuang = phone("zhuang")
    assert (zhuang.consonant_class, zhuang.vowel_type, zhuang.end_class) == ("retroflex", "nasal", "U2")
    assert phone("yun").end_class == "U1" and phone("yun").start_class == "U1"
    assert phone("ai").start_class == "U2"
    assert phone("fa").consonant_class == "labiodental"
    assert phone("si").consonant_class == "apical_dental"
    assert phone("qiong").consonant_class == "alveolo_palatal"
    assert phone("guai").vowel_type == "diphthong"


def test_u1_syllables_of_notes_section_4():
    for s in ("an", "en", "yan", "yin", "wan", "wen", "yuan", "yun"):
        assert phone(s).start_class == "U1" and phone(s).end_class == "U1", s
    for s in ("a", "ang", "ying", "wang", "yue", "ou"):
        assert phone(s).start_class == "U2", s


def test_excluded_readings():
    names = {p.syllable for p in PHONES}
    for s in ("hm", "hng", "ng", "m", "n", "ê", "len", "biang", "fiao"):
        assert s not in names
    assert {"hng", "ng", "len"} <= pypinyin_syllables(common_only=True)  # pypinyin has them; we exclude


@pytest.mark.parametrize("text, want", [("lü3", "lv"), ("Zhuàng", "zhuang"), ("lu:4", "lv"), ("nüè", "nve"),
                                        ("jü", "ju"), (" ba5 ", "ba"), ("XUÉ", "xue"), ("lv", "lv")])
def test_normalize_syllable(text, want):
    assert normalize_syllable(text) == want


def test_phone_normalizes_and_unknown_names_nearest():
    assert phone("lǘ").syllable == "lv"
    with pytest.raises(InputError, match=r"unknown syllable 'bx'.*did you mean ba, bi, bo\?"):
        phone("bx")
    assert nearest_syllables("zhuan", 1) == ["zhuan"]
    assert len(nearest_syllables("qqq", 5)) == 5
