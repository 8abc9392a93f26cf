"""Rewrite the shipped, derived tables: ``db/data/phones.csv`` (the 408 phones derived from
pypinyin by :func:`db.phones.derive_phones`) and ``db/data/default_grouping.csv`` (the 105
visemes of :func:`db.visemes.derive_default_rows`).

Deriving them takes about a second; reading them takes milliseconds, so every command and the
GUI start fast. ``tests/db/test_derived_tables.py`` fails when a shipped table and its
derivation disagree (a pypinyin upgrade, a change of rule): then run

    .venv/bin/python -m db.derived_tables
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

from db.atomic import atomic_path


def _write(path: Path, rows: list) -> None:
    fields = [f.name for f in dataclasses.fields(rows[0])]
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=fields, lineterminator="\n")
            writer.writeheader()
            writer.writerows(dataclasses.asdict(r) for r in rows)


def write_derived_tables() -> list[Path]:
    from db.phones import PHONES_CSV, derive_phones
    from db.visemes import DEFAULT_GROUPING_CSV, derive_default_rows

    _write(PHONES_CSV, list(derive_phones()))
    _write(DEFAULT_GROUPING_CSV, list(derive_default_rows()))
    return [PHONES_CSV, DEFAULT_GROUPING_CSV]


if __name__ == "__main__":
    for path in write_derived_tables():
        print(f"wrote {path}")
