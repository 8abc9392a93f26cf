"""The Mandarin phone inventory: the 408 toneless consonant-vowel syllables.

A *phone* here is what the paper calls one (NOTES.md section 1): a toneless
pinyin syllable such as ``ba``, ``zhuang``, ``yuan`` or ``lv`` (ü written
``v``, and only where pinyin itself writes ü: ``lv lve nv nve``; after
j q x y pinyin writes ``u``: ``ju xue yuan``).

How the 408 are derived (typed in by hand: only the exclusions of steps 3 and 4):

1. Every reading of every character in pypinyin's own dictionary
   (``pypinyin.pinyin_dict``), tone stripped with ``Style.NORMAL``: 426 toneless
   readings with pypinyin 0.55.
2. Keep a reading only if it is the reading of at least one character of
   GB 2312-80, the national standard set of the 6763 common characters: 413.
   This drops readings that exist only for rare, dialect or historical
   characters (biang, bong, cei, den, din, eng, fiao, hm, nia, nun, rua, wong, ê).
3. Drop the syllabic nasals ``hng m n ng`` (:data:`SYLLABIC_NASALS`, which
   also names ``hm``): interjections with no vowel, so not consonant-vowel
   syllables and nothing for a viseme to show: 409.
4. Drop ``len`` (:data:`CURATED_EXCLUSIONS`): its only common character is
   啉, which the standard dictionaries read ``lín`` only; ``lèn`` is a
   historical Unihan reading and ``len`` is in no standard syllable table: 408.

Initial and final come from pypinyin (``Style.INITIALS`` / ``Style.FINALS``,
``strict=True``): y and w are not initials (``yan`` = "" + ``ian``), finals are
written in full (``iou uei uen`` for ``iu ui un``; ``v ve van vn`` for ü after
j q x y and for ``yu yue yuan yun``).  One fix: pypinyin gives ``yo`` the final
``o``, which would make it the same phone as ``o``; we write it ``io``.
:func:`spell` recombines an initial and a final into the syllable with the
pinyin spelling rules, and the tests check every phone round-trips.

Consonant classes follow the six places of articulation of NOTES.md section 1,
except that NOTES groups b p m f as one place "bilabial/labiodental": we keep
``b p m`` (lip closure) and ``f`` (lower lip to upper teeth) as separate
classes because they look different on the face.
"""

from __future__ import annotations

import csv
import difflib
import unicodedata
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from db.errors import InputError

CONSONANT_CLASSES = ("bilabial", "labiodental", "dental_alveolar", "velar", "alveolo_palatal",
                     "retroflex", "apical_dental", "none")

#: Initial -> consonant class (NOTES.md section 1; "" is the zero initial).
INITIAL_CLASS: dict[str, str] = {
    "b": "bilabial", "p": "bilabial", "m": "bilabial",
    "f": "labiodental",
    "d": "dental_alveolar", "t": "dental_alveolar", "n": "dental_alveolar", "l": "dental_alveolar",
    "g": "velar", "k": "velar", "h": "velar",
    "j": "alveolo_palatal", "q": "alveolo_palatal", "x": "alveolo_palatal",
    "zh": "retroflex", "ch": "retroflex", "sh": "retroflex", "r": "retroflex",
    "z": "apical_dental", "c": "apical_dental", "s": "apical_dental",
    "": "none",
}

#: Vowels of class U1 (NOTES.md section 4, the paper's eq. 4-5 discussion): the
#: mouth shape must be kept.  As syllables (zero initial) ...
U1_ZERO_INITIAL_SYLLABLES = frozenset({"an", "en", "yan", "yin", "wan", "wen", "yuan", "yun"})
#: ... and as pypinyin strict finals (an en ian in uan uen van vn).
U1_FINALS = frozenset({"an", "en", "ian", "in", "uan", "uen", "van", "vn"})

#: Finals that are one vowel (including er and the apical -i of zhi/zi).
SINGLE_FINALS = frozenset({"a", "o", "e", "i", "u", "v", "er", "ê"})
#: Finals ending in a nasal consonant.
NASAL_FINALS = frozenset({"an", "en", "ang", "eng", "ong", "ian", "in", "iang", "ing", "iong",
                          "uan", "uen", "uang", "ueng", "van", "vn"})
#: Everything else is a diphthong (triphthongs iao iou uai uei count as diphthongs).
DIPHTHONG_FINALS = frozenset({"ai", "ei", "ao", "ou", "ia", "ie", "io", "ua", "uo", "ve",
                              "iao", "iou", "uai", "uei"})

#: Vowelless interjections (syllabic nasals): not CV syllables of the table.
SYLLABIC_NASALS = frozenset({"hm", "hng", "m", "n", "ng"})
#: Readings of common characters that no standard syllable table has (see module doc).
CURATED_EXCLUSIONS = {"len": "啉 is read lín in the standard dictionaries; lèn is a historical Unihan reading"}

#: The number of phones the paper groups into visemes (NOTES.md section 1).
PHONE_COUNT = 408


@dataclass(frozen=True)
class Phone:
    """One toneless Mandarin syllable and its visual classes.

    ``syllable``: toneless pinyin, ü written ``v`` ("ba", "zhuang", "lv", "yuan").
    ``initial``: the consonant, "" for zero-initial syllables (y/w are not initials).
    ``final``: pypinyin strict final ("uang", "ian", "iou", "v", "ve", "van", "vn").
    ``consonant_class``: one of :data:`CONSONANT_CLASSES`.
    ``vowel_type``: "single" | "diphthong" | "nasal" (of the final).
    ``start_class`` / ``end_class``: "U1" | "U2" (NOTES.md section 4).
    """

    syllable: str
    initial: str
    final: str
    consonant_class: str
    vowel_type: str
    start_class: str
    end_class: str


def normalize_syllable(text: str) -> str:
    """Toneless lowercase pinyin with ü written ``v`` where pinyin writes ü.

    Strips tone digits (0-5) and tone marks, maps ``ü``, ``u:`` and ``v`` to
    ``v``, and writes ü after j q x y as ``u`` (pinyin's own spelling):
    ``"lü3" -> "lv"``, ``"Zhuàng" -> "zhuang"``, ``"jü" -> "ju"``, ``"nu:e4" -> "nve"``.
    Does not check that the result is a known syllable (:func:`is_syllable`).
    """
    s = unicodedata.normalize("NFD", str(text).strip().lower())
    s = s.replace("u\u0308", "v").replace("u:", "v").replace("e\u0302", "ê")
    s = "".join(ch for ch in s if not unicodedata.combining(ch))
    s = s.rstrip("012345")
    if s[:1] in ("j", "q", "x", "y") and s[1:2] == "v":
        s = s[0] + "u" + s[2:]
    return s


def spell(initial: str, final: str) -> str:
    """The pinyin spelling of ``initial`` + strict ``final`` (ü as ``v``).

    Rules: zero initial writes i- as y- (``i in ing`` keep the i: yi yin ying),
    u- as w- (``u`` -> wu), ü- as yu-; after a consonant ``iou uei uen`` contract
    to ``iu ui un``; after j q x ü is written u.  ``spell(p.initial, p.final) ==
    p.syllable`` for every phone.
    """
    if initial == "":
        if final.startswith("i"):
            return "y" + (final if final in ("i", "in", "ing") else final[1:])
        if final.startswith("u"):
            return "wu" if final == "u" else "w" + final[1:]
        if final.startswith("v"):
            return "yu" + final[1:]
        return final
    body = {"iou": "iu", "uei": "ui", "uen": "un"}.get(final, final)
    if initial in ("j", "q", "x") and body.startswith("v"):
        body = "u" + body[1:]
    return initial + body


def _vowel_type(final: str) -> str:
    if final in SINGLE_FINALS:
        return "single"
    if final in NASAL_FINALS:
        return "nasal"
    if final in DIPHTHONG_FINALS:
        return "diphthong"
    raise ValueError(f"final {final!r} is not classified in db.phones")  # a new pypinyin final


def _make_phone(syllable: str) -> Phone:
    from pypinyin import Style
    from pypinyin.style import convert

    initial = convert(syllable, Style.INITIALS, strict=True)
    final = convert(syllable, Style.FINALS, strict=True)
    if initial == "" and syllable.startswith("y") and not final.startswith(("i", "v")):
        final = "i" + final  # pypinyin: yo -> "o", which would collide with the syllable o
    if initial:
        start = "U1"
    else:
        start = "U1" if syllable in U1_ZERO_INITIAL_SYLLABLES else "U2"
    return Phone(syllable=syllable, initial=initial, final=final,
                 consonant_class=INITIAL_CLASS[initial], vowel_type=_vowel_type(final),
                 start_class=start, end_class="U1" if final in U1_FINALS else "U2")


def _is_common_character(ch: str) -> bool:
    try:
        ch.encode("gb2312")
    except UnicodeEncodeError:
        return False
    return True


@lru_cache(maxsize=1)
def pypinyin_syllables(common_only: bool = False) -> frozenset[str]:
    """Every toneless reading in pypinyin's dictionary (``common_only``: only of
    GB 2312 characters), normalized with :func:`normalize_syllable`."""
    from pypinyin import Style
    from pypinyin.pinyin_dict import pinyin_dict
    from pypinyin.style import convert

    readings: set[str] = set()
    for codepoint, value in pinyin_dict.items():
        if common_only and not _is_common_character(chr(codepoint)):
            continue
        readings.update(value.split(","))
    return frozenset(normalize_syllable(convert(r, Style.NORMAL, strict=True)) for r in readings)


def derive_phones() -> tuple[Phone, ...]:
    """The inventory derived from pypinyin's dictionary (about 0.5 s): the source of
    ``db/data/phones.csv``, which a test keeps equal to it."""
    names = pypinyin_syllables(common_only=True) - SYLLABIC_NASALS - set(CURATED_EXCLUSIONS)
    phones = tuple(_make_phone(s) for s in sorted(names))
    if len(phones) != PHONE_COUNT:  # a pypinyin upgrade changed its dictionary
        raise RuntimeError(f"db.phones derived {len(phones)} syllables from pypinyin, expected "
                           f"{PHONE_COUNT}; review the exclusions in db/phones.py")
    return phones


#: The derived inventory as shipped (``python -m db.derived_tables`` rewrites it from :func:`derive_phones`).
PHONES_CSV = Path(__file__).parent / "data" / "phones.csv"
PHONE_FIELDS = ("syllable", "initial", "final", "consonant_class", "vowel_type", "start_class", "end_class")


def _load_phones() -> tuple[Phone, ...]:
    """The shipped inventory (fast: the GUI and every command import this), else the derivation."""
    if not PHONES_CSV.is_file():
        return derive_phones()
    with open(PHONES_CSV, encoding="utf-8", newline="") as fh:
        return tuple(Phone(**row) for row in csv.DictReader(fh))


PHONES: tuple[Phone, ...] = _load_phones()
_BY_SYLLABLE: dict[str, Phone] = {p.syllable: p for p in PHONES}
_NAMES: tuple[str, ...] = tuple(_BY_SYLLABLE)


def is_syllable(s: str) -> bool:
    """True if ``s`` (after :func:`normalize_syllable`) is one of the 408 phones."""
    return normalize_syllable(s) in _BY_SYLLABLE


def nearest_syllables(s: str, n: int = 3) -> list[str]:
    """The ``n`` known syllables most similar to ``s`` (difflib ratio, ties by name)."""
    key = normalize_syllable(s)
    scored = sorted(_NAMES, key=lambda name: (-difflib.SequenceMatcher(None, key, name).ratio(), name))
    return scored[:n]


def phone(syllable: str) -> Phone:
    """The :class:`Phone` for ``syllable`` (normalized first: "lü3" finds ``lv``).

    Raises :class:`InputError` naming the syllable and the three nearest ones.
    """
    key = normalize_syllable(syllable)
    found = _BY_SYLLABLE.get(key)
    if found is None:
        near = ", ".join(nearest_syllables(key))
        raise InputError(f"unknown syllable {syllable!r}: not one of the {PHONE_COUNT} toneless Mandarin "
                         f"syllables; did you mean {near}?")
    return found
