"""The video reader: frames in order, one open per probed-then-streamed video, errors for bad files."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

from db.errors import InputError
from pipelines import video
from pipelines.video import iter_frames, probe_video, read_frame, release_parked_captures
from tests.pipelines.blobvideo import wandering_scene, write_blob_video


@pytest.fixture
def clip(tmp_path):
    scene = wandering_scene(12, grid=(3, 2), spacing_px=30.0, amplitude_px=4.0, size_px=(160, 120), seed=1)
    path = write_blob_video(tmp_path / "clip.mp4", scene)
    yield path
    release_parked_captures()


def reference_frames(path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        out.append(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY))
    cap.release()
    return out


def test_probe_then_stream_gives_every_frame_once_from_one_capture(clip, monkeypatch):
    ref = reference_frames(clip)
    info = probe_video(clip)
    assert (info.frames, info.size_px) == (len(ref), (160, 120))
    opened = []
    monkeypatch.setattr(video, "_open", lambda p: opened.append(p) or cv2.VideoCapture(str(p)))
    frames = list(iter_frames(clip))
    assert opened == []  # the probe's capture was taken over
    assert len(frames) == len(ref) and all((a == b).all() for a, b in zip(frames, ref))
    list(iter_frames(clip))  # nothing parked any more: a second stream opens the file
    assert len(opened) == 1


def test_a_probed_colour_stream_and_a_seek_are_the_same_frames(clip):
    ref = reference_frames(clip)
    probe_video(clip)
    colour = next(iter_frames(clip, gray=False))
    assert colour.shape == (120, 160, 3) and (cv2.cvtColor(colour, cv2.COLOR_BGR2GRAY) == ref[0]).all()
    probe_video(clip)
    assert (read_frame(clip, 5) == ref[5]).all()  # a seek opens its own capture
    assert (next(iter_frames(clip)) == ref[0]).all()  # the parked one is still there for frame 0


def test_a_rewritten_file_is_opened_afresh(clip, tmp_path):
    probe_video(clip)
    other = write_blob_video(tmp_path / "other.mp4", wandering_scene(5, grid=(2, 2), size_px=(160, 120), seed=9))
    os.replace(other, clip)
    assert len(list(iter_frames(clip))) == 5


def test_at_most_parked_captures_wait(tmp_path):
    paths = [write_blob_video(tmp_path / f"v{i}.mp4", wandering_scene(3, grid=(2, 2), size_px=(96, 64), seed=i))
             for i in range(video.PARKED_CAPTURES + 2)]
    for p in paths:
        probe_video(p)
    assert len(video._parked) == video.PARKED_CAPTURES
    release_parked_captures()
    assert len(video._parked) == 0


def test_bad_files_raise_input_error(tmp_path):
    with pytest.raises(InputError, match="missing"):
        probe_video(tmp_path / "none.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video")
    with pytest.raises(InputError):
        probe_video(junk)
    with pytest.raises(InputError, match="missing"):
        list(iter_frames(tmp_path / "none.mp4"))
