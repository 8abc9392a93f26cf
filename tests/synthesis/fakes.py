"""Test-only: a small in-memory paper56 viseme database whose units open the mouth by known amounts
(the synthesis, evaluation and CLI tests share it)."""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np

from db.layout import load_layout
from db.phones import phone
from db.records import Database, PhoneRow, UnitRecord, VisemeRow

#: syllable -> (frames, peak opening in mm, where the peak is as a fraction of the unit)
FAKE_UNITS = {"ni": (11, 6.0, 0.5), "hao": (13, 14.0, 0.4), "shi": (10, 5.0, 0.5), "jie": (12, 9.0, 0.45),
              "ma": (12, 12.0, 0.5), "a": (13, 16.0, 0.5)}
#: phone -> unit that stands for it (its viseme); "wo"'s unit is in the tables but not recorded.
FAKE_PHONES = {"ni": "ni", "hao": "hao", "shi": "shi", "jie": "jie", "ma": "ma", "ba": "ma", "pa": "ma",
               "a": "a", "wo": "wo"}


def _unit_motion(neutral: np.ndarray, lower: np.ndarray, n: int, peak_mm: float, at: float) -> np.ndarray:
    """(n, K, 3): the lower lip and jaw markers drop by up to ``peak_mm`` and come back, starting and
    ending on the neutral face."""
    t = np.linspace(0.0, 1.0, n)
    opening = peak_mm * np.where(t <= at, np.sin(0.5 * np.pi * t / at), np.sin(0.5 * np.pi * (1 - t) / (1 - at)))
    xyz = np.repeat(neutral[None], n, axis=0)
    xyz[:, lower, 1] -= opening[:, None]
    xyz[:, lower, 2] += 0.2 * opening[:, None]
    return xyz


def fake_database(units: dict | None = None, phones: dict | None = None) -> Database:
    """A paper56 database with one synthetic unit per entry of ``units`` (FAKE_UNITS)."""
    from db.direction_change import direction_change

    units = FAKE_UNITS if units is None else units
    phones = FAKE_PHONES if phones is None else phones
    layout = load_layout("paper56")
    neutral = layout.neutral_mm
    lower = np.array([("lower" in n) or n.startswith(("chin", "jaw")) for n in layout.names])
    records = {}
    for syl, (n, peak, at) in units.items():
        xyz = _unit_motion(neutral, lower, n, peak, at)
        p = phone(syl)
        records[syl] = UnitRecord(syllable=syl, viseme=syl, start_class=p.start_class, end_class=p.end_class,
                                  xyz_mm=xyz, raw_xyz_mm=xyz + 100.0, importance=direction_change(xyz),
                                  reproj_err_px=np.zeros(xyz.shape[:2]), confidence=np.ones(xyz.shape[:2]))
    phone_rows = [PhoneRow(s, phone(s).initial, phone(s).final, unit) for s, unit in phones.items()]
    viseme_rows = [VisemeRow(v, v) for v in dict.fromkeys(phones.values())]
    return Database(speaker="T01", fps=25.0, layout_name="paper56", layout_names=tuple(layout.names),
                    neutral_mm=neutral, cameras={}, units=records, phones=phone_rows, visemes=viseme_rows,
                    sentences={}, face=None, software_version="test",
                    created=datetime.now(UTC).isoformat())
