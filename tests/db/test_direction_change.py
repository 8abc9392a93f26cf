"""The direction change measure (eq. 2) on motions whose angles are known."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from db.direction_change import (
    DIRECTION_CHANGE_LOG_BASE,
    direction_change,
    direction_change_angles,
    direction_change_per_marker,
)
from db.errors import InputError


def _path(points) -> np.ndarray:
    """(N, 3) points of one marker -> (N, 1, 3)."""
    return np.asarray(points, dtype=float)[:, None, :]


def test_right_angle_and_reversal_and_straight():
    # straight, then a right-angle turn, then a full reversal
    p = _path([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0], [2, 0, 0]])
    theta = direction_change_angles(p)[:, 0]
    assert np.isnan(theta[0]) and np.isnan(theta[-1])
    np.testing.assert_allclose(theta[1:-1], [0.0, math.pi / 2, math.pi], atol=1e-12)


def test_measure_is_log_base_pi_plus_one():
    assert DIRECTION_CHANGE_LOG_BASE == pytest.approx(math.pi + 1)
    s = direction_change_per_marker(np.array([0.0, math.pi / 2, math.pi]))
    np.testing.assert_allclose(s, [0.0, math.log(math.pi / 2 + 1) / math.log(math.pi + 1), 1.0])


def test_product_over_markers_and_endpoints():
    a = _path([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])  # two right angles
    b = _path([[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 0, 0]])  # two reversals
    s = direction_change(np.concatenate([a, b], axis=1))
    half = math.log(math.pi / 2 + 1) / math.log(math.pi + 1)
    np.testing.assert_allclose(s, [1.0, half * 1.0, half * 1.0, 1.0])


def test_straight_marker_zeroes_the_product():
    turning = _path([[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    straight = _path([[0, 0, 0], [0, 0, 1], [0, 0, 2]])
    assert direction_change(np.concatenate([turning, straight], axis=1))[1] == 0.0


def test_static_and_nan_markers_are_skipped():
    turning = _path([[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    static = _path([[5, 5, 5]] * 3)
    missing = _path([[0, 0, 0], [np.nan, np.nan, np.nan], [1, 1, 1]])
    xyz = np.concatenate([turning, static, missing], axis=1)
    theta = direction_change_angles(xyz)
    assert np.isfinite(theta[1, 0]) and np.isnan(theta[1, 1]) and np.isnan(theta[1, 2])
    alone = direction_change(turning)
    np.testing.assert_allclose(direction_change(xyz), alone)


def test_all_nan_frame_is_zero():
    xyz = _path([[0, 0, 0], [1, 1, 1], [1, 1, 1], [2, 2, 2]])  # middle frames: one zero step each
    s = direction_change(xyz)
    np.testing.assert_array_equal(s, [1.0, 0.0, 0.0, 1.0])


def test_short_units():
    assert direction_change(np.zeros((0, 4, 3))).shape == (0,)
    np.testing.assert_array_equal(direction_change(np.zeros((1, 4, 3))), [1.0])
    np.testing.assert_array_equal(direction_change(np.zeros((2, 4, 3))), [1.0, 1.0])


def test_bad_shape_is_input_error():
    with pytest.raises(InputError, match=r"\(N, K, 3\)"):
        direction_change(np.zeros((5, 3)))


@settings(max_examples=60, deadline=None)
@given(st.integers(3, 30), st.integers(1, 6), st.integers(0, 2**31 - 1))
def test_ranges_and_rigid_invariance(n, k, seed):
    rng = np.random.default_rng(seed)
    xyz = rng.normal(size=(n, k, 3)) * 10
    theta = direction_change_angles(xyz)
    assert np.all((theta[1:-1] >= 0) & (theta[1:-1] <= math.pi))
    s = direction_change(xyz)
    assert s[0] == 1 and s[-1] == 1 and np.all((s >= 0) & (s <= 1))
    # rotating and translating the whole unit does not change any angle
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    moved = xyz @ q.T + rng.normal(size=3) * 50
    np.testing.assert_allclose(direction_change_angles(moved)[1:-1], theta[1:-1], atol=1e-7)
