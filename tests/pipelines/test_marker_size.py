"""pipelines.marker_size: markers far larger than the marker steps are tuned for are measured and the
operator told how to downscale; markers of the tuned size say nothing."""

from __future__ import annotations

import re

import pytest

from pipelines.capture import Take
from pipelines.marker_size import TUNED_HEIGHT_PX, marker_size_advice
from tests.pipelines.blobvideo import wandering_scene, write_blob_video


def take_of(tmp_path, size_px, diameter_px, spacing_px) -> Take:
    scene = wandering_scene(3, grid=(6, 4), spacing_px=spacing_px, size_px=size_px, diameter_px=diameter_px)
    videos = {cam: write_blob_video(tmp_path / f"{cam}.mp4", scene, seed=i)
              for i, cam in enumerate(("front", "left", "right"))}
    return Take("unit", "ba", tmp_path, videos)


def test_markers_of_the_tuned_size_need_no_advice(tmp_path):
    assert marker_size_advice(take_of(tmp_path, (640, 480), 6.0, 40.0)) is None


def test_large_markers_in_hd_video_are_told_to_go_to_the_tuned_height(tmp_path):
    advice = marker_size_advice(take_of(tmp_path, (1280, 720), 13.0, 80.0), tmp_path / "S01")
    assert advice is not None and "front ~1" in advice and "unit ba" in advice
    assert f"at {TUNED_HEIGHT_PX} lines" in advice
    assert f"workbench downscale {tmp_path / 'S01'} {tmp_path / 'S01'}-{TUNED_HEIGHT_PX}" in advice


def test_a_close_up_is_told_how_far_to_shrink(tmp_path):
    advice = marker_size_advice(take_of(tmp_path, (640, 480), 13.0, 80.0))
    lines = int(re.search(r"at (\d+) lines", advice).group(1))
    assert 180 <= lines <= 360 and lines % 2 == 0  # about 6 px markers, an even height for x264


@pytest.mark.parametrize("diameter, advised", [(7.5, False), (10.0, True)])
def test_the_threshold_sits_between_the_tuned_and_the_hd_sizes(tmp_path, diameter, advised):
    """720p's markers read 10-11 px (advice); the tuned 5-8 px do not."""
    assert (marker_size_advice(take_of(tmp_path, (640, 480), diameter, 60.0)) is not None) == advised
