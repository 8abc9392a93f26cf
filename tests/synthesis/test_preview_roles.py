"""marker_roles: lip sides, slit line, mirrored face markers, lip contours."""

from __future__ import annotations

import numpy as np
import pytest

from db.errors import InputError
from db.layout import Layout, Marker, load_layout
from synthesis.preview.roles import BOTH, LOWER, NOT_LIP, UPPER, marker_roles

LAYOUT = load_layout("paper56")


def test_paper56_roles():
    roles = marker_roles(LAYOUT.names, LAYOUT.neutral_mm)
    side = dict(zip(LAYOUT.names, roles.lip_side, strict=True))
    assert side["lip_outer_upper_c"] == UPPER and side["lip_outer_philtrum"] == UPPER
    assert side["lip_inner_lower_l2"] == LOWER and side["lip_middle_corner_r"] == BOTH
    assert side["chin_c"] == NOT_LIP
    assert np.count_nonzero(roles.lip_side == UPPER) == 24 and np.count_nonzero(roles.lip_side == LOWER) == 19
    assert np.count_nonzero(roles.lip_side == BOTH) == 4  # 24 + 19 + 4 = the 47 lip markers
    assert roles.rigid.sum() == 5
    assert sorted(LAYOUT.names[k] for k in roles.mirrored) == sorted(
        ["temple_l", "cheekbone_l", "nose_side_l", "cheek_l", "mouth_side_l", "jaw_l"])
    assert [len(c) for c in roles.contours] == [20, 14, 12]  # outer (no philtrum), middle, inner
    x_right, x_left = roles.corner_x_mm
    assert x_right == pytest.approx(-26.0) and x_left == pytest.approx(26.0)
    np.testing.assert_allclose(roles.slit_y_at(np.array([-40.0, 0.0, 10.0, 40.0])), -65.0, atol=0.1)


def test_contour_is_a_closed_loop_around_the_mouth():
    roles = marker_roles(LAYOUT.names, LAYOUT.neutral_mm)
    outer = LAYOUT.neutral_mm[list(roles.contours[0]), :2]
    step = np.linalg.norm(np.diff(np.vstack([outer, outer[:1]]), axis=0), axis=1)
    assert step.max() < 12.0  # neighbours on the lip line, no jump across the mouth


def test_unnamed_lip_markers_get_their_side_from_geometry():
    renamed = tuple(
        Marker(f"{m.group}_{k:02d}" if m.group != "face" else m.name, m.group, m.rigid, m.xyz_mm)
        for k, m in enumerate(LAYOUT.markers))
    custom = Layout(name="custom", markers=renamed)
    roles = marker_roles(custom.names, custom.neutral_mm, custom)
    reference = marker_roles(LAYOUT.names, LAYOUT.neutral_mm).lip_side
    lips = reference != NOT_LIP
    not_corner = reference != BOTH
    np.testing.assert_array_equal(roles.lip_side[lips & not_corner], reference[lips & not_corner])
    assert np.count_nonzero(roles.lip_side == BOTH) == 2  # the outermost lip markers stand for the corners


def test_mismatched_inputs_are_input_errors():
    with pytest.raises(InputError, match="does not match"):
        marker_roles(LAYOUT.names[:5], LAYOUT.neutral_mm)
    bad = LAYOUT.neutral_mm.copy()
    bad[3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        marker_roles(LAYOUT.names, bad)
    with pytest.raises(InputError, match="not in layout"):
        marker_roles(["nope"] + LAYOUT.names[1:], LAYOUT.neutral_mm, LAYOUT)
