"""Frame selection and blending on real articulator motion (the Haskins EMA fixture)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from db.errors import InputError
from synthesis.coarticulation import BLENDS
from synthesis.evaluation.ema import boundary_classes, read_ema
from synthesis.evaluation.ema_experiment import ema_table, reconstruct, score, timeline
from synthesis.selection import METHODS

WORDS = ("THE", "BIRCH", "CANOE", "SLID", "ON", "THE", "SMOOTH", "PLANKS")


@pytest.fixture(scope="module")
def ema(shared_fixtures):
    return read_ema(shared_fixtures / "ema" / "F01_B01_S01_R01_N.mat")


def test_the_readme_facts(ema):
    assert ema.srate_hz == 100.0 and ema.n_samples == 262
    assert {"TR", "TB", "TT", "UL", "LL", "ML", "JAW", "JAWL"} == set(ema.sensors)  # + AUDIO = 9 structs
    assert tuple(w.label for w in ema.words if not w.is_silence) == WORDS
    aperture = ema.lip_aperture_mm()
    assert 17.0 < aperture.min() < 19.0 and 36.0 < aperture.max() < 38.0
    assert "birch canoe" in ema.sentence


def test_word_classes_follow_the_first_and_last_phone(ema):
    classes = {w.label: boundary_classes(ema, w) for w in timeline(ema)}
    assert classes["CANOE"] == ("U1", "U2")  # k ... uw
    assert classes["ON"] == ("U2", "U1")  # aa ... n
    assert classes["sp"] == ("U1", "U1")


def test_every_method_scores_finite_and_uniform_keeps_timing_better_than_mdc(ema):
    rows = ema_table(ema, fps_list=(25.0, 15.0))
    assert len(rows) == 2 * len(METHODS) * len(BLENDS)
    for r in rows:
        assert all(math.isfinite(v) for v in (r.aperture_rmse_mm, r.jaw_rmse_mm, r.range_kept, r.lag_rms_ms))
    for fps in (25.0, 15.0):
        by = {r.select: r for r in rows if r.fps == fps and r.blend == "bezier-am"}
        # measured: uniform ~3 ms against mdc ~36-48 ms; mdc keeps extremes at the price of timing
        assert by["uniform"].lag_rms_ms < 5.0 < 20.0 < by["mdc"].lag_rms_ms
        assert by["duration"].lag_max_ms <= 10.0 + 1e-9  # its bound: one source frame (10 ms)
        assert by["uniform"].aperture_rmse_mm < by["mdc"].aperture_rmse_mm


def test_reconstruction_at_the_recording_rate_keeps_every_sample_outside_the_blends(ema):
    r = reconstruct(ema, 100.0, "mdc", "linear")
    row = score(ema, r)
    assert row.lag_rms_ms == 0.0  # M = N: nothing dropped
    birch = next(w for w in ema.words if w.label == "BIRCH")  # U1-U1: keeps its shape at both ends
    inside = slice(round(birch.start_s * 100) + 1, round(birch.end_s * 100) - 1)
    np.testing.assert_allclose(r.frames_mm[inside], ema.head_frame_mm()[inside])
    assert 0.0 < row.aperture_rmse_mm < 1.0  # the U2 halves of words are blended


def test_a_file_that_is_not_ema_is_an_input_error(tmp_path):
    bad = tmp_path / "x.mat"
    bad.write_bytes(b"not matlab")
    with pytest.raises(InputError, match="MATLAB"):
        read_ema(bad)
    with pytest.raises(InputError, match="no such file"):
        read_ema(tmp_path / "missing.mat")
