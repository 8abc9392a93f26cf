"""Patch operations of the SSD tracker (sampling, Gauss-Newton alignment, template models), the
row-subset guide motion and the cropped flow prediction, on synthetic images with known truth."""

from __future__ import annotations

import cv2
import numpy as np

from pipelines.tracking import SSDTracker, guide_kernels
from pipelines.tracking import patches as pt
from pipelines.tracking.guides import GUIDE_NEIGHBOURS, guide_order, guided_motion
from pipelines.tracking.ssd_params import FLOW_LEVELS, FLOW_WIN_PX
from pipelines.tracking.ssd_run import Run


def blob_image(centres_px: np.ndarray, size=(480, 640), sigma_px: float = 2.5, seed: int = 0) -> np.ndarray:
    """(H, W) uint8: smooth textured skin with a dark Gaussian disc at every ``centres_px (N, 2)``."""
    h, w = size
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    rng = np.random.default_rng(seed)
    skin = 170 + cv2.GaussianBlur(rng.normal(0, 25, (h, w)), (0, 0), 6.0)
    for u, v in centres_px:
        skin -= 110 * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * sigma_px**2))
    return np.clip(skin, 0, 255).astype(np.uint8)


def test_sample_is_bilinear_interpolation_at_subpixel_positions():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 255, (60, 80)).astype(np.uint8)
    uv = np.array([[30.25, 20.5], [41.8, 33.1]])
    view = pt.FrameView(img)
    got = view.sample(uv, 3)
    f = img.astype(np.float64)
    for n, (u, v) in enumerate(uv):
        d = np.arange(-3, 4)
        x, y = u + d[None, :], v + d[:, None]
        x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
        ax, ay = x - x0, y - y0
        want = ((1 - ay) * ((1 - ax) * f[y0, x0] + ax * f[y0, x0 + 1])
                + ay * ((1 - ax) * f[y0 + 1, x0] + ax * f[y0 + 1, x0 + 1]))
        np.testing.assert_allclose(got[n], want, atol=1e-4)  # true bilinear (pipelines.tracking.kernels)


def test_a_view_of_the_uint8_frame_samples_as_its_float_copy_with_edges_replicated_beyond_it():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 255, (40, 50)).astype(np.uint8)
    uv = np.array([[0.3, 0.6], [48.7, 39.2], [-2.5, 20.25], [25.5, 41.0]])  # at and beyond the edges
    got = pt.FrameView(img).sample(uv, 4)
    np.testing.assert_array_equal(got, pt.FrameView(img.astype(np.float32)).sample(uv, 4))
    padded = cv2.copyMakeBorder(img, 10, 10, 10, 10, cv2.BORDER_REPLICATE)
    np.testing.assert_array_equal(got, pt.FrameView(padded).sample(uv + 10, 4))


def test_refine_translation_recovers_a_subpixel_shift_and_gives_up_beyond_max_shift():
    truth = np.array([[200.0, 150.0], [260.0, 180.0]])
    shift = np.array([0.37, -0.61])
    seed_view = pt.FrameView(blob_image(truth))
    w = pt.gaussian_weights(5, 2.5)
    model = pt.template_model(seed_view.sample(truth, 5), w)
    moved = pt.FrameView(blob_image(truth + shift))
    found, res = pt.refine_translation(moved, truth, model, w)
    assert np.abs(found - (truth + shift)).max() < 0.03
    assert (res < 0.05).all()
    start = truth + [3.0, 0.0]  # 3 px away: the alignment would move more than max_shift_px = 1
    found, _ = pt.refine_translation(moved, start, model, w, max_shift_px=1.0)
    np.testing.assert_array_equal(found, start)


def test_template_model_take_and_put_address_single_templates():
    rng = np.random.default_rng(2)
    w = pt.gaussian_weights(5, 2.0)
    t = rng.normal(100, 20, (5, 11, 11)).astype(np.float32)
    whole = pt.template_model(t, w)
    part = whole.take(np.array([1, 3]))
    alone = pt.template_model(t[[1, 3]], w)
    np.testing.assert_allclose(part.t0, alone.t0, atol=1e-4)
    np.testing.assert_allclose(part.hinv, alone.hinv, rtol=1e-4)
    t2 = rng.normal(100, 20, (1, 11, 11)).astype(np.float32)
    whole.put(np.array([4]), pt.template_model(t2, w))
    np.testing.assert_allclose(whole.std[4], pt.template_model(t2, w).std[0], rtol=1e-6)
    assert whole.std[0] == pt.template_model(t[:1], w).std[0]  # the others untouched


def test_guided_motion_of_some_rows_equals_those_rows_of_the_whole_table():
    rng = np.random.default_rng(3)
    seed = rng.uniform(0, 100, (12, 2))
    groups = np.array([0, 1, 1, 1, 2, 2, 2, 0, 1, 2, 1, 2])
    order, ok = guide_order(seed, groups)
    disp = rng.normal(0, 1, (12, 2))
    disp[[2, 5]] = np.nan  # not seen in both frames
    motion, counts = guided_motion(disp, order, ok)
    rows = np.array([1, 5, 9])
    m_rows, c_rows = guided_motion(disp, order[rows], ok[rows])
    np.testing.assert_array_equal(m_rows, motion[rows])
    np.testing.assert_array_equal(c_rows, counts[rows])
    m_of, c_of = guide_kernels.guided_motion_of(disp, order, ok, rows, GUIDE_NEIGHBOURS)  # the tables read in place
    np.testing.assert_array_equal(m_of[rows], motion[rows])
    np.testing.assert_array_equal(c_of[rows], counts[rows])
    others = np.setdiff1d(np.arange(12), rows)
    assert not m_of[others].any() and not c_of[others].any()


def test_flow_prediction_on_the_cropped_frames_matches_full_frame_lucas_kanade():
    truth = np.array([[300.0, 200.0], [330.0, 210.0], [315.0, 240.0]])
    shift = np.array([2.4, -1.3])
    a, b = blob_image(truth, seed=5), blob_image(truth + shift, seed=5)
    run = Run(SSDTracker(), truth, np.zeros(3, int))
    run.seed(a)
    guess = truth + [1.0, 0.0]
    got = run._flow_prediction(b, guess, np.arange(3))
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03)
    full, ok, _ = cv2.calcOpticalFlowPyrLK(a, b, truth.reshape(-1, 1, 2).astype(np.float32),
                                           guess.reshape(-1, 1, 2).astype(np.float32),
                                           winSize=(FLOW_WIN_PX, FLOW_WIN_PX), maxLevel=FLOW_LEVELS,
                                           criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    assert ok.all()
    np.testing.assert_allclose(got, full.reshape(-1, 2), atol=0.01)
    assert np.abs(got - (truth + shift)).max() < 0.3
