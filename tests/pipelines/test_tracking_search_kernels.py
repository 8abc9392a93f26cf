"""Eq. 1's compiled block search (pipelines.tracking.search_kernels, through pipelines.tracking.patches)
against the sum itself, OpenCV's TM_SQDIFF and the numpy minimum it replaced, on real frames of the
sample capture and on random surfaces."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.ndimage import minimum_filter

from pipelines.tracking import patches as pt


def ref_surface_minimum(surface, subpixel, cost):
    """The former numpy surface_minimum."""
    n, s, _ = surface.shape
    if cost is not None:
        local = surface <= minimum_filter(surface, size=(1, 3, 3), mode="nearest")
        cost = np.where(local, cost, np.inf)
    iv, iu = np.divmod((surface if cost is None else cost).reshape(n, -1).argmin(axis=1), s)
    rows = np.arange(n)
    best = surface[rows, iv, iu].astype(np.float64)
    at_edge = (iu == 0) | (iu == s - 1) | (iv == 0) | (iv == s - 1)
    du, dv = iu.astype(np.float64), iv.astype(np.float64)
    if subpixel:
        ok = ~at_edge
        r, a, b = rows[ok], iv[ok], iu[ok]
        for val, prev, nxt in ((du, surface[r, a, b - 1], surface[r, a, b + 1]),
                               (dv, surface[r, a - 1, b], surface[r, a + 1, b])):
            denom = prev.astype(np.float64) - 2 * best[ok] + nxt
            step = np.where(denom > 1e-9, 0.5 * (prev - nxt) / np.maximum(denom, 1e-9), 0.0)
            val[ok] += np.clip(step, -0.5, 0.5)
    return np.stack([du - s // 2, dv - s // 2], axis=1), best, at_edge


def test_ssd_search_is_eq1_summed_over_each_offset_weighted_or_plain(real):
    (g0, g1), uv0, uv1 = real
    frame = g1.astype(np.uint8)
    templates = pt.FrameView(g0).sample(uv0[:6], 5)
    centres = np.rint(uv1[:6])
    for weights in (pt.gaussian_weights(5, 3.0), None):
        got = pt.ssd_search(pt.FrameView(frame), centres, templates, 8, weights)
        w = np.ones((11, 11)) if weights is None else weights.astype(np.float64)
        for i, (cx, cy) in enumerate(centres.astype(int)):
            for dv in range(17):
                for du in range(17):
                    win = frame[cy - 13 + dv:cy - 2 + dv, cx - 13 + du:cx - 2 + du].astype(np.float64)
                    assert got[i, dv, du] == pytest.approx((w * (win - templates[i]) ** 2).sum(), rel=1e-12)
    plain = cv2.matchTemplate(frame[int(centres[0, 1]) - 13:int(centres[0, 1]) + 14,
                                    int(centres[0, 0]) - 13:int(centres[0, 0]) + 14].astype(np.float32),
                              templates[0], cv2.TM_SQDIFF)
    np.testing.assert_allclose(got[0], plain, rtol=1e-4)  # eq. 1 as OpenCV sums it, in float32


def test_block_search_is_the_surface_minimum_chosen_by_the_motion_prior(real):
    (g0, g1), uv0, uv1 = real
    view, templates, centres = pt.FrameView(g1.astype(np.uint8)), pt.FrameView(g0).sample(uv0, 5), np.rint(uv1)
    w = pt.gaussian_weights(5, 3.0)
    surface = pt.ssd_search(view, centres, templates, 8, w)
    for prior, sub in ((w, True), (None, False)):
        cost = None if prior is None else pt.motion_prior(surface, templates, prior, 8.0)
        want, _, _ = pt.surface_minimum(surface, sub, cost)
        np.testing.assert_array_equal(pt.block_search(view, centres, templates, 8, w, prior, 8.0, sub), want)
    t = templates - (templates * (w / w.sum())).sum(axis=(1, 2), keepdims=True)  # the documented prior
    d = np.arange(17) - 8
    want = surface / (t * t * w).sum(axis=(1, 2))[:, None, None] + ((d[None] ** 2 + d[:, None] ** 2) / 64.0)[None]
    np.testing.assert_allclose(pt.motion_prior(surface, templates, w, 8.0), want, rtol=1e-5)
    found = centres + pt.block_search(view, centres, templates, 8, w, w, 8.0)
    assert np.median(np.hypot(*(found - uv1).T)) < 0.5  # the markers, found across frames 0 -> 6


def test_surface_minimum_matches_numpy_with_and_without_the_cost():
    rng = np.random.default_rng(7)
    d = np.arange(-8, 9)
    bowl = (d[None, :] - rng.uniform(-9, 9, (300, 1, 1))) ** 2 + (d[:, None] - rng.uniform(-9, 9, (300, 1, 1))) ** 2
    surface = (bowl + rng.normal(0, 3, bowl.shape)).astype(np.float32)  # many local minima
    cost = surface / 50.0 + (d[None, :] ** 2 + d[:, None] ** 2)[None] / 16.0
    for c in (None, cost):
        for sub in (False, True):
            got = pt.surface_minimum(surface, sub, c)
            for g, r in zip(got, ref_surface_minimum(surface, sub, c)):
                np.testing.assert_allclose(g, r, atol=1e-5)
    assert pt.surface_minimum(surface, True, cost)[2].any()  # some minima on the border


def test_surface_minimum_of_a_surface_holding_nan_is_nan():
    surface = np.ones((2, 5, 5), np.float32)
    surface[1, 2, 2] = 0.0
    surface[0, 1, 3] = np.nan
    offset, best, _ = pt.surface_minimum(surface, True, surface.astype(np.float64))
    assert np.isnan(offset[0]).all() and np.isnan(best[0])
    np.testing.assert_array_equal(offset[1], [0.0, 0.0])
