"""The robust selection run on several units together returns, unit by unit, exactly the indices of
the per-unit implementation it replaced (tests/helpers/reference_selection.py), its scores bit for
bit; select_frames_each is select_frames once per unit."""

from __future__ import annotations

import numpy as np
import pytest

from db.errors import InputError
from db.layout import load_layout
from synthesis.robust_selection import ROBUST_NOISE_FLOOR_MM, robust_indices_many, stacked_grams, triple_scores
from synthesis.selection import METHODS, UnitToSelect, robust_indices, select_frames, select_frames_each
from tests.helpers.reference_selection import grams_reference, robust_reference, scores_reference
from tests.synthesis.fakes import fake_database


def _speaker_unit(n: int, seed: int, noise_mm: float = 0.05) -> np.ndarray:
    """(n, 56, 3) a paper56 unit shaped like the synthesis benchmark's: the lower lip and jaw open
    and close once by a random amount with a random peak, every marker jittered by ``noise_mm``."""
    rng = np.random.default_rng(seed)
    layout = load_layout("paper56")
    lower = np.array([("lower" in name) or name.startswith(("chin", "jaw")) for name in layout.names])
    t = np.linspace(0, 1, n)
    xyz = np.repeat(layout.neutral_mm[None], n, axis=0)
    xyz[:, lower, 1] -= (rng.uniform(4, 15) * np.sin(np.pi * t) ** rng.uniform(0.7, 2.0))[:, None]
    return xyz + rng.normal(scale=noise_mm, size=xyz.shape)


def _units() -> list[np.ndarray]:
    """Random, speaker-shaped, NaN-holed, static, straight-moving, held and time-symmetric units of
    3 to 60 frames (short and long: the old code scored units of up to 10 frames from a table)."""
    rng = np.random.default_rng(6)
    units = [u.xyz_mm for u in fake_database().units.values()]  # exactly symmetric openings: ties
    for n in (3, 4, 5, 8, 10, 11, 13, 13, 20, 40, 60):
        units.append(rng.normal(size=(n, 6, 3)) * 5)
        speaker = _speaker_unit(n, seed=n)
        units.append(speaker)
        holes = speaker.copy()
        holes[rng.integers(0, n, size=3), rng.integers(0, 56, size=3)] = np.nan
        holes[:, 7] = np.nan  # a marker never measured
        units.append(holes)
        line = rng.normal(size=(n, 3, 3))
        line[:, 0] = np.linspace(0.0, 6.0, n)[:, None] * np.array([1.0, 0.5, -2.0])  # straight, uniform speed
        line[:, 1] = 4.0  # static
        units.append(line)
        held = rng.normal(size=(n, 4, 3))
        held[1::2] = held[0::2][: n // 2]  # every set shown twice
        units.append(held)
    units.append(np.zeros((9, 3, 3)))  # nothing moves: every score 0
    units.append(np.full((7, 2, 3), np.nan))
    return units


def test_scores_are_the_per_unit_scores_bit_for_bit():
    """One batch scores sets of several units, each unit's as a call of 1, 2 or 5 sets; each score
    equals the per-unit call's."""
    rng = np.random.default_rng(2)
    same_shape = [u for u in _units() if u.shape[:2] == (13, 56)]
    n, k = 13, 56
    grams = stacked_grams(same_shape)
    np.testing.assert_array_equal(grams.reshape(len(same_shape), n, n, k).transpose(0, 3, 1, 2),
                                  np.stack([grams_reference(u) for u in same_shape]))
    unit, prev, mid, nxt, want = [], [], [], [], []
    with np.errstate(invalid="ignore"):
        for u, xyz in enumerate(same_shape):
            for p in ((2, 5)[u % 2], 1, 1, 1, 1):
                a = rng.integers(0, n - 2, size=p)
                b = np.minimum(a + 2 + rng.integers(0, 5, size=p), n - 1)
                t = (a + b) // 2
                want.append(scores_reference(grams_reference(xyz), a, t, b, ROBUST_NOISE_FLOOR_MM))
                unit.append(np.full(p, u))
                prev.append(a)
                mid.append(t)
                nxt.append(b)
        got = triple_scores(grams, n, *(np.concatenate(v) for v in (unit, prev, mid, nxt)), ROBUST_NOISE_FLOOR_MM)
    assert len(same_shape) >= 6
    np.testing.assert_array_equal(got, np.concatenate(want))


def test_units_together_return_the_reference_indices():
    units, ms = [], []
    for xyz in _units():
        for m in range(1, len(xyz)):
            units.append(xyz)
            ms.append(m)
    together = robust_indices_many(units, ms, ROBUST_NOISE_FLOOR_MM)  # every shape in one call
    for xyz, m, got in zip(units, ms, together):
        want = robust_reference(xyz, m, ROBUST_NOISE_FLOOR_MM)
        np.testing.assert_array_equal(got, want, err_msg=f"shape {xyz.shape} m={m}")
        if len(xyz) in (13, 40):
            np.testing.assert_array_equal(robust_indices(xyz, m), want)
    assert len(units) > 900


def test_a_unit_too_short_to_remove_from_keeps_what_it_has():
    got = robust_indices_many([np.zeros((2, 1, 3)), np.zeros((2, 1, 3)), np.ones((5, 2, 3))], [1, 2, 5])
    np.testing.assert_array_equal(got[0], [0])
    np.testing.assert_array_equal(got[1], [0, 1])
    np.testing.assert_array_equal(got[2], np.arange(5))


@pytest.mark.parametrize("method", METHODS)
def test_select_frames_each_is_select_frames_per_unit(method):
    rng = np.random.default_rng(4)
    units = [UnitToSelect(_speaker_unit(n, seed=n), m) for n in (1, 6, 13, 13, 20) for m in (0, 1, 3, n - 1, n, n + 4)]
    units.append(UnitToSelect(rng.normal(size=(13, 56, 3)), 5, importance=rng.uniform(size=13),
                              key_signals=rng.normal(size=(2, 13))))
    for u, got in zip(units, select_frames_each(units, method, source_fps=50.0)):
        want = select_frames(u.xyz_mm, u.m, method, importance=u.importance, key_signals=u.key_signals,
                             source_fps=50.0)
        np.testing.assert_array_equal(got.indices, want.indices)
        np.testing.assert_array_equal(got.xyz_mm, want.xyz_mm)
        assert got.method == method


def test_select_frames_each_checks_every_unit_first():
    good = UnitToSelect(_speaker_unit(13, seed=1), 5)
    with pytest.raises(InputError, match="shape"):
        select_frames_each([good, UnitToSelect(np.zeros((4, 3)), 2)], "robust")
    with pytest.raises(InputError, match="importance"):
        select_frames_each([good, UnitToSelect(np.zeros((4, 1, 3)), 2, importance=np.ones(3))], "mdc")
