"""Frame selection: properties of every method, and each method's own behaviour on known motion."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from db.direction_change import direction_change
from db.errors import InputError
from synthesis.face_measures import lip_aperture_mm
from synthesis.selection import (
    ANCHOR_MAX_LAG_S,
    DEFAULT_MAX_LAG_FRAMES,
    DEFAULT_TIMING_WEIGHT_MM2,
    METHODS,
    ROBUST_NOISE_FLOOR_MM,
    SelectedFrames,
    duration_indices,
    frame_times,
    frames_at,
    robust_indices,
    segment_errors,
    select_frames,
)
from synthesis.selection_metrics import playback_lag_frames, selection_metrics
from tests.helpers.reference_selection import duration_reference, robust_reference


def _opening(n: int = 13, k: int = 4, seed: int = 0) -> np.ndarray:
    """A unit that opens and closes the mouth once: marker 0 moves down and back (peak at n // 3),
    the others follow with smaller amplitude plus a sideways drift; small noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=float)
    peak = n // 3
    y = -10.0 * np.where(t <= peak, t / peak, (n - 1 - t) / (n - 1 - peak))
    xyz = np.zeros((n, k, 3))
    for j in range(k):
        xyz[:, j, 1] = y * (1.0 - 0.2 * j)
        xyz[:, j, 0] = 0.3 * t + j
    return xyz + rng.normal(scale=0.01, size=xyz.shape)


def test_frame_times_end_on_the_last_frame_and_whole_times_are_whole():
    # hypothesis found n=24, m=22: the step taken first made the last time 23.000000000000004
    for n in range(2, 61):
        for m in range(2, 61):
            t = frame_times(n, m)
            assert t[0] == 0.0 and t[-1] == n - 1, (n, m)
            whole = (np.arange(m) * (n - 1)) % (m - 1) == 0
            np.testing.assert_array_equal(t[whole], np.arange(m)[whole] * (n - 1) // (m - 1))


@settings(max_examples=80, deadline=None)
@given(n=st.integers(1, 25), m=st.integers(0, 40), method=st.sampled_from(METHODS), seed=st.integers(0, 999))
def test_selection_properties(n, m, method, seed):
    xyz = np.random.default_rng(seed).normal(size=(n, 3, 3))
    sel = select_frames(xyz, m, method)
    assert len(sel) == m and sel.xyz_mm.shape == (m, 3, 3)
    if n > 1:
        assert np.all(np.diff(sel.indices) > 0), "order preserved, no repeats"
    else:
        assert np.all(sel.indices == 0), "a one-frame unit can only be held"
    assert np.all((sel.indices >= 0) & (sel.indices <= n - 1))
    if m >= 2 and method != "anchored":
        assert sel.indices[0] == 0 and sel.indices[-1] == n - 1, "first and last always kept"
    if m == n:
        np.testing.assert_array_equal(sel.indices, np.arange(n))
        np.testing.assert_array_equal(sel.xyz_mm, xyz)
    if m > n:
        # every recorded set appears exactly, the rest lie between neighbours
        assert set(range(n)) <= set(sel.indices.tolist())
    if 0 < m < n and method != "anchored":
        assert np.all(sel.indices == np.rint(sel.indices)), "M < N drops frames, never invents"
        np.testing.assert_array_equal(sel.xyz_mm, xyz[sel.indices.astype(int)])
    if 0 < m < n and method == "anchored":
        lag = np.abs(playback_lag_frames(sel.indices, n))
        assert np.all(lag <= ANCHOR_MAX_LAG_S * 25.0 + 1e-9), "never further than the anchor bound"
        moved = lag > 0
        assert np.all(sel.indices[moved] == np.rint(sel.indices[moved])), "an anchored frame is a recorded set"


def test_upsampling_interpolates_between_recorded_sets():
    xyz = np.arange(3, dtype=float)[:, None, None] * np.ones((3, 2, 3))
    sel = select_frames(xyz, 5, "mdc")
    np.testing.assert_allclose(sel.indices, [0, 0.5, 1, 1.5, 2])
    np.testing.assert_allclose(sel.xyz_mm[:, 0, 0], [0, 0.5, 1, 1.5, 2])


def test_frames_at_keeps_nan_local():
    xyz = np.zeros((3, 1, 3))
    xyz[2] = np.nan
    out = frames_at(xyz, np.array([1.0, 1.5]))
    assert np.all(np.isfinite(out[0])) and np.all(np.isnan(out[1]))


def test_mdc_is_the_paper_removal_loop():
    s = np.array([1.0, 0.2, 0.9, 0.1, 0.5, 0.9, 1.0])
    xyz = np.zeros((7, 1, 3))
    sel = select_frames(xyz, 4, "mdc", importance=s)
    np.testing.assert_array_equal(sel.indices, [0, 2, 5, 6])  # removes 3 (0.1), 1 (0.2), 4 (0.5)
    tied = select_frames(xyz, 4, "mdc", importance=np.array([1, 0, 0, 0, 0, 0, 1.0]))
    np.testing.assert_array_equal(tied.indices, [0, 4, 5, 6]), "ties removed lowest index first"


def test_mdc_uses_eq2_when_no_importance_given():
    xyz = _opening()
    s = direction_change(xyz)
    np.testing.assert_array_equal(select_frames(xyz, 5, "mdc").indices,
                                  select_frames(xyz, 5, "mdc", importance=s).indices)


def test_mdc_straight_marker_collapses_and_robust_does_not():
    """One straight-moving marker zeroes eq. 2 for every frame: mdc then keeps the earliest frames
    (ties), losing the mouth's peak; robust keeps the peak."""
    xyz = _opening(n=13)
    straight = np.zeros((13, 1, 3))
    straight[:, 0, 2] = np.arange(13) * 0.5
    xyz = np.concatenate([xyz, straight], axis=1)
    peak = 13 // 3
    aperture = -xyz[:, 0, 1]
    mdc = select_frames(xyz, 4, "mdc")
    robust = select_frames(xyz, 4, "robust")
    assert np.all(direction_change(xyz)[1:-1] == 0)
    assert peak not in mdc.indices
    assert peak in robust.indices
    assert selection_metrics(aperture, robust).range_loss_frac < 0.05
    assert selection_metrics(aperture, mdc).range_loss_frac > 0.2


def test_robust_ignores_static_noise_markers():
    xyz = _opening(n=13, k=2)
    rng = np.random.default_rng(3)
    static = 50.0 + rng.normal(scale=0.01, size=(13, 5, 3))  # jitter well below the noise floor
    sel = select_frames(np.concatenate([xyz, static], axis=1), 3, "robust")
    np.testing.assert_array_equal(sel.indices, [0, 13 // 3, 12])


def test_duration_bounds_the_lag_and_keeps_the_peak():
    xyz = _opening(n=21)
    aperture = -xyz[:, 0, 1]
    for m in (4, 6, 9):
        sel = select_frames(xyz, m, "duration", max_lag_frames=1.0)
        assert np.max(np.abs(playback_lag_frames(sel.indices, 21))) <= 1.0 + 1e-9
        uni = select_frames(xyz, m, "uniform")
        assert selection_metrics(aperture, sel).range_loss_mm <= selection_metrics(aperture, uni).range_loss_mm + 1e-9
    # a bound wide enough lets it reach the peak exactly
    wide = select_frames(xyz, 4, "duration", max_lag_frames=3.0)
    assert 21 // 3 in wide.indices


def test_duration_rejects_an_impossible_bound():
    with pytest.raises(InputError, match="max_lag_frames"):
        select_frames(_opening(), 4, "duration", max_lag_frames=0.2)


def test_uniform_and_metrics():
    sel = select_frames(np.zeros((9, 1, 3)), 5, "uniform")
    np.testing.assert_array_equal(sel.indices, [0, 2, 4, 6, 8])
    assert np.all(playback_lag_frames(sel.indices, 9) == 0)
    sig = np.array([0, 5, 0, 1, 0, 1, 0, 1, 0.0])  # the peak falls between kept frames
    met = selection_metrics(sig, sel)
    assert met.range_loss_mm == pytest.approx(5.0) and met.range_loss_frac == pytest.approx(1.0)
    assert met.lag_rms_frames == 0.0
    nan = selection_metrics(np.full(9, np.nan), sel)
    assert np.isnan(nan.range_loss_mm)


def test_lip_aperture():
    names = ["lip_inner_upper_c", "x", "lip_inner_lower_c"]
    xyz = np.zeros((2, 3, 3))
    xyz[1, 2, 1] = -4.0
    np.testing.assert_allclose(lip_aperture_mm(xyz, names), [0.0, 4.0])
    with pytest.raises(InputError, match="upper_lip role"):
        lip_aperture_mm(xyz, ["a", "b", "c"])


def _peaked(n: int, peak: float) -> np.ndarray:
    """A unit whose single marker opens to 10 mm at source frame ``peak`` (a smooth bump)."""
    t = np.arange(n, dtype=float)
    xyz = np.zeros((n, 1, 3))
    xyz[:, 0, 1] = -10.0 * np.exp(-0.5 * ((t - peak) / 2.0) ** 2)
    return xyz


def test_anchored_shows_every_frame_at_its_own_time_and_the_peak_on_the_nearest_frame():
    n, m = 25, 10  # spacing 24/9 = 2.67 source frames
    xyz = _peaked(n, 9.0)
    signal = -xyz[:, 0, 1]
    sel = select_frames(xyz, m, "anchored", key_signals=signal, source_fps=50.0)
    t = frame_times(n, m)
    j = int(round(9 / (24 / 9)))  # frame 3, at t = 8.0: one source frame (20 ms at 50 fps) from the peak
    assert sel.indices[j] == 9.0
    others = np.arange(m) != j
    np.testing.assert_allclose(sel.indices[others], t[others])  # the rest: exact times, zero lag
    met = selection_metrics(signal, sel)
    assert met.range_loss_mm == pytest.approx(0.0, abs=1e-9)
    # the one timing error is the anchored frame's: the peak shown one source frame early
    assert met.played_back_mm == pytest.approx(abs(signal[9] - signal[8]) / np.sqrt(m))
    assert selection_metrics(signal, select_frames(xyz, m, "uniform")).range_loss_mm > 1.0


def test_anchored_does_not_move_a_pose_further_than_its_bound():
    n, m = 25, 10
    xyz = _peaked(n, 9.0)  # 1 source frame = 40 ms from frame 3's time: beyond the default 30 ms
    tight = select_frames(xyz, m, "anchored", key_signals=-xyz[:, 0, 1], source_fps=25.0)
    np.testing.assert_allclose(tight.indices, frame_times(n, m))
    loose = select_frames(xyz, m, "anchored", key_signals=-xyz[:, 0, 1], source_fps=25.0, anchor_lag_s=0.05)
    assert 9.0 in loose.indices


def test_anchored_without_signals_uses_the_principal_motion():
    xyz = _peaked(25, 9.0)
    xyz = np.concatenate([xyz, np.full((25, 1, 3), 7.0)], axis=1)  # a static marker adds nothing
    assert 9.0 in select_frames(xyz, 10, "anchored", source_fps=50.0).indices


@pytest.mark.parametrize("bad", [np.zeros((0, 2, 3)), np.zeros((4, 2))])
def test_bad_units(bad):
    with pytest.raises(InputError):
        select_frames(bad, 2)


def test_bad_arguments():
    with pytest.raises(InputError, match="unknown frame selection"):
        select_frames(np.zeros((4, 1, 3)), 2, "best")
    with pytest.raises(InputError, match="0 or more"):
        select_frames(np.zeros((4, 1, 3)), -1)
    with pytest.raises(InputError, match="importance"):
        select_frames(np.zeros((4, 1, 3)), 2, "mdc", importance=np.ones(3))
    assert isinstance(select_frames(np.zeros((4, 1, 3)), 2), SelectedFrames)


def _segment_error_brute(xyz, a, b):
    w = (np.arange(a + 1, b) - a) / (b - a)
    line = xyz[a] * (1 - w[:, None, None]) + xyz[b] * w[:, None, None]
    return float(np.sum((xyz[a + 1 : b] - line) ** 2))


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 20), seed=st.integers(0, 999))
def test_segment_errors_match_brute_force(n, seed):
    xyz = np.random.default_rng(seed).normal(size=(n, 3, 3)) * 20 + 100
    err = segment_errors(xyz)
    for a in range(n):
        for b in range(n):
            if a < b:
                assert err[a, b] == pytest.approx(_segment_error_brute(xyz, a, b), rel=1e-7, abs=1e-6)
            else:
                assert err[a, b] == np.inf


def test_segment_errors_leave_out_nan_markers():
    xyz = np.random.default_rng(1).normal(size=(6, 2, 3))
    with_nan = xyz.copy()
    with_nan[2, 1] = np.nan
    np.testing.assert_allclose(segment_errors(with_nan), segment_errors(xyz[:, :1]))


def _units_for_equivalence():
    """Random units, opening units, units with NaN markers and with a static noisy marker, of 3 to
    40 frames (robust's units one at a time; tests/synthesis/test_robust_selection.py runs them
    together)."""
    rng = np.random.default_rng(23)
    for n in (3, 5, 8, 13, 20, 24, 25, 31, 40):
        yield rng.normal(size=(n, 4, 3)) * 5
        yield _opening(n, k=5, seed=n)
        holes = _opening(n, k=5, seed=n + 1)
        holes[rng.integers(0, n, size=2), 1] = np.nan
        holes[:, 3] = np.nan
        yield holes
        still = _opening(n, k=3, seed=n + 2)
        still[:, 2] = 7.0 + rng.normal(scale=0.01, size=(n, 3))
        yield still


@pytest.mark.parametrize("method", ["robust", "duration"])
def test_fast_selections_return_the_reference_indices(method):
    checked = 0
    for xyz in _units_for_equivalence():
        n = len(xyz)
        for m in sorted({1, 2, 3, n // 3, n // 2, (2 * n) // 3, n - 1} - {0}):
            if m >= n:
                continue
            if method == "robust":
                got, want = robust_indices(xyz, m), robust_reference(xyz, m, ROBUST_NOISE_FLOOR_MM)
            else:
                for lag in (0.5, DEFAULT_MAX_LAG_FRAMES, 2.5):
                    got = duration_indices(xyz, m, lag, DEFAULT_TIMING_WEIGHT_MM2)
                    want = duration_reference(xyz, m, lag, DEFAULT_TIMING_WEIGHT_MM2)
                    np.testing.assert_array_equal(got, want, err_msg=f"n={n} m={m} lag={lag}")
                checked += 1
                continue
            np.testing.assert_array_equal(got, want, err_msg=f"n={n} m={m}")
            checked += 1
    assert checked > 150
