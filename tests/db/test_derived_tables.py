"""The shipped phone inventory and default grouping are exactly what their derivations give."""

import csv
import dataclasses

from db.phones import PHONES, PHONES_CSV, derive_phones
from db.visemes import DEFAULT_GROUPING_CSV, default_grouping, derive_default_rows


def test_shipped_phones_equal_the_derivation_from_pypinyin():
    assert PHONES_CSV.is_file()
    assert PHONES == derive_phones(), "db/data/phones.csv is stale: run python -m db.derived_tables"


def test_shipped_default_grouping_equals_the_rule():
    assert DEFAULT_GROUPING_CSV.is_file()
    assert tuple(default_grouping().rows) == derive_default_rows(), \
        "db/data/default_grouping.csv is stale: run python -m db.derived_tables"


def test_tables_are_plain_csv_with_named_columns():
    with open(PHONES_CSV, encoding="utf-8") as fh:
        header = next(csv.reader(fh))
    assert header == [f.name for f in dataclasses.fields(PHONES[0])]
