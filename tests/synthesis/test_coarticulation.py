"""Coarticulation blends (eq. 3-5) and the apparent motion bound (eq. 6) on known timelines."""

from __future__ import annotations

import numpy as np
import pytest

from db.errors import InputError
from synthesis.apparent_motion import (
    apparent_motion_step_px,
    px_per_mm_for_view,
    screen_steps_mm,
    step_bound_mm,
)
from synthesis.coarticulation import (
    Segment,
    bernstein,
    bezier_curve,
    blend_transitions,
    transition_window,
)


def test_apparent_motion_bound_matches_the_paper():
    assert apparent_motion_step_px(15) == pytest.approx(17.2, abs=0.05)
    assert apparent_motion_step_px(25) == pytest.approx(25.1, abs=0.05)
    assert step_bound_mm(25, 2.0) == pytest.approx(apparent_motion_step_px(25) / 2.0)
    assert px_per_mm_for_view(480) == pytest.approx(2.0)
    with pytest.raises(InputError, match="fps"):
        apparent_motion_step_px(4.0)
    with pytest.raises(InputError, match="px/mm"):
        step_bound_mm(25, 0.0)


def test_screen_steps_ignore_depth():
    xyz = np.zeros((2, 1, 3))
    xyz[1, 0] = [3.0, 4.0, 100.0]
    np.testing.assert_allclose(screen_steps_mm(xyz), [[5.0]])


def test_bernstein_and_bezier_ends():
    t = np.linspace(0, 1, 7)
    basis = bernstein(t)
    np.testing.assert_allclose(basis.sum(axis=1), 1.0)
    np.testing.assert_allclose(basis[3], [1 / 8, 3 / 8, 3 / 8, 1 / 8])
    control = np.random.default_rng(0).normal(size=(4, 2, 3))
    curve = bezier_curve(control, t)
    np.testing.assert_allclose(curve[0], control[0])
    np.testing.assert_allclose(curve[-1], control[3])


@pytest.mark.parametrize(("end", "start", "window"), [
    ("U1", "U1", (5, 6)), ("U1", "U2", (5, 9)), ("U2", "U1", (3, 6)), ("U2", "U2", (3, 9)),
])
def test_transition_windows_eq4_eq5(end, start, window):
    prev = Segment("a", 0, 6, "U1", end)
    nxt = Segment("b", 6, 12, start, "U1")
    assert transition_window(prev, nxt) == window


def _two_units(n=8, jump=10.0):
    """Unit a holds y = 0 then unit b holds y = jump (one marker, plus a still one)."""
    xyz = np.zeros((2 * n, 2, 3))
    xyz[n:, 0, 1] = jump
    return xyz, [Segment("a", 0, n, "U2", "U2"), Segment("b", n, 2 * n, "U2", "U2")]


def test_linear_blend_is_a_straight_line_over_the_window():
    xyz, segs = _two_units()
    out = blend_transitions(xyz, segs, "linear").xyz_mm
    g0, g3 = transition_window(*segs)  # (4, 12)
    np.testing.assert_allclose(out[g0 : g3 + 1, 0, 1], np.linspace(0, 10, g3 - g0 + 1))
    np.testing.assert_array_equal(out[:g0], xyz[:g0])
    np.testing.assert_array_equal(out[g3 + 1 :], xyz[g3 + 1 :])
    np.testing.assert_array_equal(out[:, 1], xyz[:, 1])


def test_bezier_blend_is_smooth_and_follows_the_tangents():
    xyz, segs = _two_units()
    xyz[3, 0, 1] = -1.0  # incoming motion upwards into C0
    res = blend_transitions(xyz, segs, "bezier")
    y = res.xyz_mm[:, 0, 1]
    g0, g3 = res.transitions[0].g0, res.transitions[0].g3
    assert y[g0] == 0.0 and y[g3] == 10.0
    assert np.all(np.diff(y[g0 : g3 + 1]) > 0), "monotone: tangents point along the chord"
    steps = np.diff(y[g0 : g3 + 1])
    assert steps[0] > 0 and steps[0] < steps[len(steps) // 2], "eases in"
    assert res.diagnostics == ()


def test_bezier_am_equals_bezier_when_the_bound_is_loose():
    xyz, segs = _two_units(jump=2.0)
    a = blend_transitions(xyz, segs, "bezier").xyz_mm
    b = blend_transitions(xyz, segs, "bezier-am", fps=25, px_per_mm=2.0)
    np.testing.assert_allclose(b.xyz_mm, a)
    assert b.transitions[0].met_bound and b.transitions[0].widened_frames == 0


def test_bezier_am_meets_the_bound_and_widens_when_needed():
    n = 8
    xyz = np.zeros((2 * n, 1, 3))
    xyz[n:, 0, 1] = 30.0  # a 30 mm jump between two U1 units: a one-frame eq. 4-5 window
    segs = [Segment("ba", 0, n, "U1", "U1"), Segment("ma", n, 2 * n, "U1", "U1")]
    px_per_mm = 4.0
    bound_mm = step_bound_mm(25, px_per_mm)  # ~6.3 mm per frame
    plain = blend_transitions(xyz, segs, "bezier", fps=25, px_per_mm=px_per_mm)
    assert screen_steps_mm(plain.xyz_mm).max() == pytest.approx(30.0)
    res = blend_transitions(xyz, segs, "bezier-am", fps=25, px_per_mm=px_per_mm)
    tr = res.transitions[0]
    assert tr.kind == "U1-U1" and tr.met_bound and tr.widened_frames > 0
    assert screen_steps_mm(res.xyz_mm).max() <= bound_mm + 1e-9
    assert tr.max_step_px <= tr.bound_px + 1e-6
    assert (tr.g0, tr.g3) != transition_window(*segs)
    assert "widened" in res.diagnostics[0]
    # at 15 fps the bound is tighter: the window must grow more
    slow = blend_transitions(xyz, segs, "bezier-am", fps=15, px_per_mm=px_per_mm).transitions[0]
    assert slow.widened_frames > tr.widened_frames


def test_bezier_am_reports_a_bound_it_cannot_meet():
    xyz = np.zeros((3, 1, 3))
    xyz[1:, 0, 1] = 50.0
    segs = [Segment("ba", 0, 1, "U1", "U1"), Segment("ma", 1, 3, "U1", "U1")]
    res = blend_transitions(xyz, segs, "bezier-am", fps=25, px_per_mm=4.0)
    assert not res.transitions[0].met_bound
    assert "cannot be met" in res.diagnostics[0]
    assert res.transitions[0].g0 == 0 and res.transitions[0].g3 == 2


def test_widening_stops_at_the_neighbouring_transition():
    n = 6
    xyz = np.zeros((3 * n, 1, 3))
    xyz[n : 2 * n, 0, 1] = 40.0
    segs = [Segment("a", 0, n, "U1", "U1"), Segment("b", n, 2 * n, "U1", "U1"), Segment("c", 2 * n, 3 * n)]
    res = blend_transitions(xyz, segs, "bezier-am", fps=25, px_per_mm=4.0)
    first, second = res.transitions
    assert first.g3 <= transition_window(segs[1], segs[2])[0]
    assert second.g0 >= first.g3


def test_nan_marker_stays_nan_and_others_blend():
    xyz, segs = _two_units()
    xyz[:, 1] = np.nan
    out = blend_transitions(xyz, segs, "bezier-am").xyz_mm
    assert np.all(np.isnan(out[:, 1])) and np.all(np.isfinite(out[:, 0]))


def test_bad_blend_and_fps():
    xyz, segs = _two_units()
    with pytest.raises(InputError, match="unknown blend"):
        blend_transitions(xyz, segs, "cubic")
    with pytest.raises(InputError, match="fps"):
        blend_transitions(xyz, segs, "bezier-am", fps=3.0)
    with pytest.raises(InputError, match="U1 or U2"):
        Segment("x", 0, 1, "U3", "U1")
