"""Detection and tracking on the committed synthetic sample capture (sample_videos/, truth.h5 beside
it; skipped when absent)."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.detection import detect_markers
from pipelines.tracking import SSDTracker
from pipelines.video import read_frame
from tests.conftest import SAMPLE_CAPTURE

h5py = pytest.importorskip("h5py")


@pytest.fixture(scope="module")
def unit():
    truth = SAMPLE_CAPTURE / "truth.h5"
    if not truth.is_file():
        pytest.skip(f"{truth} not found: run `make sample-videos`")
    with h5py.File(truth, "r") as h5:
        name = sorted(h5["units"])[0]
        uv, vis = h5[f"units/{name}/uv_px"][0], h5[f"units/{name}/visible"][0]  # front view
    return SAMPLE_CAPTURE / "units" / name / "front.mp4", uv, vis


def test_front_view_markers_are_detected_on_the_neutral_frame(unit):
    path, uv, vis = unit
    det = detect_markers(read_frame(path, 0))
    nearest = np.linalg.norm(det.uv_px[:, None] - uv[0][None], axis=-1).min(axis=0)
    found = nearest[vis[0]] < 1.0
    assert found.mean() >= 0.9
    assert np.median(nearest[vis[0]][found]) < 0.2
    extra = np.linalg.norm(det.uv_px[:, None] - uv[0][None], axis=-1).min(axis=1) > 2.0
    assert extra.sum() <= 3  # face features and texture are (almost) never markers


def test_production_tracking_is_subpixel_and_never_swaps(unit):
    path, uv, vis = unit
    start = np.where(vis[0, :, None], uv[0], np.nan)
    track = SSDTracker().track(path, start)
    err = np.linalg.norm(track.uv_px - uv, axis=-1)
    seen = vis & np.isfinite(err)
    assert seen.sum() >= 0.8 * vis.sum()
    assert np.median(err[seen]) < 0.2 and np.percentile(err[seen], 95) < 0.6
    d_other = np.linalg.norm(track.uv_px[:, :, None] - uv[:, None], axis=-1)
    k = uv.shape[1]
    d_other[:, np.arange(k), np.arange(k)] = np.inf
    swapped = seen & (np.min(np.where(vis[:, None], d_other, np.inf), axis=2) + 1.0 < err)
    assert swapped.sum() == 0
