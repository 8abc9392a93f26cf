"""The viseme grouping: which of the 408 phones share a viseme, and which
recorded syllable (the *unit*) stands for each viseme (NOTES.md section 1).

The grouping is the operator's to edit (a CSV file, columns
``phone,initial,final,viseme,unit``, one row per phone); the project ships a
default of :data:`DEFAULT_VISEME_COUNT` visemes made by :func:`default_grouping`
from what the mouth does (docs/visemes.md has the rule and the table):

1. A phone is seen as its consonant class (:data:`db.phones.CONSONANT_CLASSES`)
   and its final as three lip targets, start, peak and end, each a point
   (opening, rounding) from ``db/data/mouth_shapes.toml``.
2. Phones with the same consonant class and the same three targets share a
   viseme (160 of them).
3. While more than 105 remain, merge the two visemes of the same consonant class
   whose finals look most alike: the smallest complete-linkage distance, the
   distance of two finals being the sum of the Euclidean distances of their
   start, peak and end targets.  Ties go to the pair with the fewest phones,
   then to the alphabetically first phone.  Phones with different consonant
   classes never share a viseme.
4. The unit is the member whose final is nearest all the others (the medoid);
   ties go to the syllable most common characters are read as (GB 2312 level 1),
   then alphabetically.
"""

from __future__ import annotations

import csv
import itertools
import math
import os
import tomllib
from collections import Counter
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from db.atomic import atomic_path
from db.errors import InputError
from db.phones import CONSONANT_CLASSES, PHONE_COUNT, PHONES, is_syllable, nearest_syllables, normalize_syllable, phone

#: Visually distinct visemes the paper groups the 408 phones into (NOTES.md section 1).
DEFAULT_VISEME_COUNT = 105
CSV_COLUMNS = ("phone", "initial", "final", "viseme", "unit")
DATA_DIR = Path(__file__).parent / "data"
#: Short readable words for the consonant classes, used in viseme ids.
CLASS_WORDS = {"bilabial": "bilabial", "labiodental": "labiodental", "dental_alveolar": "alveolar",
               "velar": "velar", "alveolo_palatal": "palatal", "retroflex": "retroflex",
               "apical_dental": "dental", "none": "zero"}
_SHOWN_PROBLEMS = 5  # problems quoted in a strict reader's error message


@dataclass(frozen=True)
class GroupingRow:
    """One phone of a grouping: its syllable, initial, final, viseme id and the
    viseme's recorded unit (a syllable)."""

    phone: str
    initial: str
    final: str
    viseme: str
    unit: str


@dataclass(frozen=True)
class Problem:
    """What is wrong with a grouping.  ``row``: the 1-based CSV row (the header is
    row 1, so the first phone is row 2); 0 for the file as a whole."""

    row: int
    message: str

    def __str__(self) -> str:
        return f"row {self.row}: {self.message}" if self.row else f"file: {self.message}"


@dataclass
class Grouping:
    """Phones grouped into visemes: ``rows``, one :class:`GroupingRow` per phone."""

    rows: list[GroupingRow]

    def _row(self, syllable: str) -> GroupingRow:
        key = normalize_syllable(syllable)
        for row in self.rows:
            if row.phone == key:
                return row
        if is_syllable(key):
            raise InputError(f"syllable {syllable!r} is not in this grouping: add a row for it")
        phone(key)  # raises the "unknown syllable ... did you mean" error
        raise AssertionError("unreachable")

    def viseme_of(self, syllable: str) -> str:
        """The viseme id of ``syllable`` (normalized; unknown -> InputError)."""
        return self._row(syllable).viseme

    def unit_of_viseme(self, viseme: str) -> str:
        """The recorded unit of ``viseme`` (the most given one, if rows disagree)."""
        units = Counter(r.unit for r in self.rows if r.viseme == viseme)
        if not units:
            raise InputError(f"unknown viseme {viseme!r}: not in this grouping (it has "
                             f"{len(self.visemes())} visemes, e.g. {', '.join(self.visemes()[:3])})")
        return units.most_common(1)[0][0]

    def unit_for(self, syllable: str) -> str:
        """The recorded unit that stands for ``syllable``."""
        return self.unit_of_viseme(self.viseme_of(syllable))

    def visemes(self) -> list[str]:
        """The viseme ids, sorted."""
        return sorted({r.viseme for r in self.rows})

    def units(self) -> list[str]:
        """One unit per viseme, in the order of :meth:`visemes`."""
        return [self.unit_of_viseme(v) for v in self.visemes()]

    def members(self, viseme: str) -> list[str]:
        """The phones of ``viseme``, sorted (empty for an unknown id)."""
        return sorted(r.phone for r in self.rows if r.viseme == viseme)


# --- the default grouping ---------------------------------------------------------------------

@lru_cache(maxsize=1)
def _shapes() -> tuple[dict[str, tuple[float, float]], dict[str, tuple[str, str, str]]]:
    with open(DATA_DIR / "mouth_shapes.toml", "rb") as fh:
        data = tomllib.load(fh)
    targets = {k: (float(v["opening"]), float(v["rounding"])) for k, v in data["targets"].items()}
    finals = {k: tuple(v) for k, v in data["finals"].items()}
    return targets, finals


def final_distance(a: str, b: str) -> float:
    """Visual distance of two finals: sum over start, peak and end of the
    Euclidean distance of their (opening, rounding) lip targets (unitless)."""
    targets, finals = _shapes()
    return sum(math.dist(targets[x], targets[y]) for x, y in zip(finals[a], finals[b]))


@lru_cache(maxsize=1)
def _common_reading_counts() -> Counter:
    """Syllable -> number of GB 2312 level-1 characters (the 3755 most common) read so."""
    from pypinyin import Style
    from pypinyin.pinyin_dict import pinyin_dict
    from pypinyin.style import convert

    counts: Counter = Counter()
    for codepoint, value in pinyin_dict.items():
        try:
            level1 = 0xB0 <= chr(codepoint).encode("gb2312")[0] <= 0xD7
        except UnicodeEncodeError:
            continue
        if level1:
            counts.update({normalize_syllable(convert(r, Style.NORMAL, strict=True)) for r in value.split(",")})
    return counts


def _merge_clusters(target: int) -> list[list]:
    """Agglomerate phones into ``target`` clusters (rule in the module doc).
    Returns [consonant_class, finals (list), syllables (list)] per cluster."""
    _, finals = _shapes()
    start: dict[tuple, list] = {}
    for p in PHONES:
        key = (p.consonant_class, finals[p.final])
        cluster = start.setdefault(key, [p.consonant_class, [], []])
        if p.final not in cluster[1]:
            cluster[1].append(p.final)
        cluster[2].append(p.syllable)
    clusters = list(start.values())
    while len(clusters) > target:
        best = None
        for i, j in itertools.combinations(range(len(clusters)), 2):
            a, b = clusters[i], clusters[j]
            if a[0] != b[0]:
                continue
            link = max(final_distance(f, g) for f in a[1] for g in b[1])
            key = (round(link, 9), len(a[2]) + len(b[2]), min(a[2] + b[2]))
            if best is None or key < best[0]:
                best = (key, i, j)
        if best is None:
            raise RuntimeError(f"cannot merge below {len(clusters)} visemes within consonant classes")
        _, i, j = best
        clusters[i] = [clusters[i][0], clusters[i][1] + clusters[j][1], clusters[i][2] + clusters[j][2]]
        del clusters[j]
    return clusters


def _medoid(syllables: list[str]) -> str:
    freq = _common_reading_counts()
    fin = {s: phone(s).final for s in syllables}
    return min(syllables, key=lambda s: (round(sum(final_distance(fin[s], fin[m]) for m in syllables), 9),
                                         -freq[s], s))


def derive_default_rows() -> tuple[GroupingRow, ...]:
    """The default grouping computed by the rule of the module docstring (about 0.5 s): the source of
    ``db/data/default_grouping.csv``, which a test keeps equal to it."""
    _, finals = _shapes()
    order = list(finals)
    clusters = _merge_clusters(DEFAULT_VISEME_COUNT)
    for c in clusters:
        c[1].sort(key=order.index)
    clusters.sort(key=lambda c: (CONSONANT_CLASSES.index(c[0]), order.index(c[1][0])))
    rows = []
    for n, (cls, fins, syllables) in enumerate(clusters, start=1):
        viseme = f"V{n:03d}_{CLASS_WORDS[cls]}_{'-'.join(fins)}"
        unit = _medoid(syllables)
        rows += [GroupingRow(s, phone(s).initial, phone(s).final, viseme, unit) for s in syllables]
    return tuple(sorted(rows, key=lambda r: r.phone))


#: The default grouping as shipped (``python -m db.derived_tables`` rewrites it).
DEFAULT_GROUPING_CSV = Path(__file__).parent / "data" / "default_grouping.csv"


@lru_cache(maxsize=1)
def _default_rows() -> tuple[GroupingRow, ...]:
    if not DEFAULT_GROUPING_CSV.is_file():
        return derive_default_rows()
    with open(DEFAULT_GROUPING_CSV, encoding="utf-8", newline="") as fh:
        return tuple(GroupingRow(**row) for row in csv.DictReader(fh))


def default_grouping() -> Grouping:
    """The shipped grouping: all 408 phones in exactly 105 visemes (module doc)."""
    return Grouping(list(_default_rows()))


# --- validation and CSV -------------------------------------------------------------------------

def _problems(rows: list[GroupingRow], row_numbers: list[int]) -> list[Problem]:
    problems: list[Problem] = []
    seen: dict[str, int] = {}
    first_unit: dict[str, tuple[str, int]] = {}
    members: dict[str, set[str]] = {}
    for r, n in zip(rows, row_numbers):
        if not is_syllable(r.phone):
            near = ", ".join(nearest_syllables(r.phone))
            problems.append(Problem(n, f"unknown phone {r.phone!r}: not one of the {PHONE_COUNT} "
                                       f"syllables (did you mean {near}?)"))
        elif r.phone in seen:
            problems.append(Problem(n, f"phone {r.phone!r} is listed twice (also row {seen[r.phone]}): "
                                       "keep one row per phone"))
        else:
            seen[r.phone] = n
            want = phone(r.phone)
            for field, expected in (("initial", want.initial), ("final", want.final)):
                if getattr(r, field) != expected:
                    problems.append(Problem(n, f"phone {r.phone!r} has {field} {getattr(r, field)!r}, "
                                               f"expected {expected!r}"))
        if not r.viseme:
            problems.append(Problem(n, f"phone {r.phone!r} has no viseme: name one"))
            continue
        members.setdefault(r.viseme, set()).add(r.phone)
        if not r.unit:
            problems.append(Problem(n, f"phone {r.phone!r} has no unit: give its viseme's unit"))
        elif r.viseme not in first_unit:
            first_unit[r.viseme] = (r.unit, n)
        elif r.unit != first_unit[r.viseme][0]:
            unit, m = first_unit[r.viseme]
            problems.append(Problem(n, f"viseme {r.viseme!r} has unit {r.unit!r} here but {unit!r} on row "
                                       f"{m}: give every row of a viseme the same unit"))
    for viseme, (unit, n) in first_unit.items():
        if unit not in members[viseme]:
            some = ", ".join(sorted(members[viseme])[:4])
            problems.append(Problem(n, f"unit {unit!r} of viseme {viseme!r} is not one of its phones: "
                                       f"choose one of them ({some}...)"))
    missing = [p.syllable for p in PHONES if p.syllable not in seen]
    if missing:
        shown = ", ".join(missing[:10]) + (", ..." if len(missing) > 10 else "")
        problems.append(Problem(0, f"{len(missing)} phone(s) missing: {shown}: add a row for each"))
    return sorted(problems, key=lambda p: (p.row == 0, p.row))


def validate(g: Grouping) -> list[Problem]:
    """Everything wrong with ``g`` ([] when fine): every phone exactly once, no
    unknown phones, initial/final as in :mod:`db.phones`, each viseme with one
    unit that is one of its phones.  Rows are numbered as in a CSV (first row 2)."""
    return _problems(g.rows, list(range(2, len(g.rows) + 2)))


def _read(path: str | os.PathLike) -> tuple[Grouping, list[Problem]]:
    path = Path(path)
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            records = list(csv.reader(fh))
    except FileNotFoundError:
        raise InputError(f"grouping file {path} does not exist: check the path, or write the default "
                         "with 'workbench visemes default -o FILE'") from None
    except UnicodeDecodeError:
        raise InputError(f"grouping file {path} is not UTF-8 text: save it as CSV (UTF-8)") from None
    except (OSError, csv.Error) as exc:
        raise InputError(f"cannot read grouping file {path} ({exc}): check it is a CSV file") from None
    header = [h.strip().lower() for h in records[0]] if records else []
    absent = [c for c in CSV_COLUMNS if c not in header]
    if absent:
        raise InputError(f"grouping file {path} lacks column(s) {', '.join(absent)}: its first row must be "
                         f"{','.join(CSV_COLUMNS)}")
    index = [header.index(c) for c in CSV_COLUMNS]
    rows, numbers = [], []
    for n, rec in enumerate(records[1:], start=2):
        if not any(cell.strip() for cell in rec):
            continue  # blank line
        cells = [rec[i].strip() if i < len(rec) else "" for i in index]
        cells[0], cells[4] = normalize_syllable(cells[0]), normalize_syllable(cells[4]) if cells[4] else ""
        rows.append(GroupingRow(*cells))
        numbers.append(n)
    return Grouping(rows), _problems(rows, numbers)


def read_grouping_csv_lenient(path: str | os.PathLike) -> tuple[Grouping, list[Problem]]:
    """Read a grouping CSV and list its problems instead of raising (for the
    editor).  Raises :class:`InputError` only if the file cannot be read at all."""
    return _read(path)


def read_grouping_csv(path: str | os.PathLike) -> Grouping:
    """Read a grouping CSV (columns :data:`CSV_COLUMNS`); any problem ->
    :class:`InputError` quoting the first few."""
    g, problems = _read(path)
    if problems:
        shown = "; ".join(str(p) for p in problems[:_SHOWN_PROBLEMS])
        more = f" (and {len(problems) - _SHOWN_PROBLEMS} more)" if len(problems) > _SHOWN_PROBLEMS else ""
        raise InputError(f"grouping file {path} has {len(problems)} problem(s): {shown}{more}; "
                         f"fix them (list all with 'workbench visemes check {path}')")
    return g


def write_grouping_csv(g: Grouping, path: str | os.PathLike) -> None:
    """Write ``g`` as plain UTF-8 CSV (header :data:`CSV_COLUMNS`), atomically."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        w.writerows((r.phone, r.initial, r.final, r.viseme, r.unit) for r in g.rows)


# --- the recording script -----------------------------------------------------------------------

@lru_cache(maxsize=1)
def _example_characters() -> dict[str, str]:
    """Syllable -> a common character read so.  Derived from pypinyin: among GB 2312
    characters that have the syllable as a reading, prefer one whose first reading
    it is, then a level-1 (most common) one, then the one in most pypinyin phrases;
    ``db/data/example_characters.csv`` overrides it where that character is mostly
    read otherwise."""
    from pypinyin import Style
    from pypinyin.phrases_dict import phrases_dict
    from pypinyin.pinyin_dict import pinyin_dict
    from pypinyin.style import convert

    in_phrases = Counter(ch for word in phrases_dict for ch in word)
    best: dict[str, tuple] = {}
    for codepoint, value in pinyin_dict.items():
        try:
            level1 = 0xB0 <= chr(codepoint).encode("gb2312")[0] <= 0xD7
        except UnicodeEncodeError:
            continue
        readings = [normalize_syllable(convert(r, Style.NORMAL, strict=True)) for r in value.split(",")]
        for s in set(readings):
            key = (s == readings[0], level1, in_phrases[chr(codepoint)], -codepoint)
            if s not in best or key > best[s][0]:
                best[s] = (key, chr(codepoint))
    chosen = {p.syllable: best[p.syllable][1] for p in PHONES}
    with open(DATA_DIR / "example_characters.csv", encoding="utf-8", newline="") as fh:
        chosen.update({r["syllable"]: r["character"] for r in csv.DictReader(fh)})
    return chosen


def example_character(syllable: str) -> str:
    """A common character to show the speaker for ``syllable`` ("ba" -> "八")."""
    return _example_characters()[phone(syllable).syllable]


@dataclass(frozen=True)
class ScriptEntry:
    """One line of the recording script: the ``unit`` to record, its ``viseme``,
    a ``character`` to show the speaker and the ``phones`` the unit stands for."""

    unit: str
    viseme: str
    character: str
    phones: tuple[str, ...]


def recording_script(g: Grouping) -> list[ScriptEntry]:
    """What the operator reads out: one entry per viseme, in viseme order."""
    return [ScriptEntry(g.unit_of_viseme(v), v, example_character(g.unit_of_viseme(v)), tuple(g.members(v)))
            for v in g.visemes()]
