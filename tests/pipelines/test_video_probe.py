"""The probe memory of pipelines/video.py: one open per file version, a changed file probed again."""

from __future__ import annotations

import os

import pytest

import pipelines.video as video
from db.errors import InputError
from pipelines.video import clear_probe_cache, probe_video
from tests.pipelines.blobvideo import wandering_scene, write_blob_video


def clip(path, frames: int):
    scene = wandering_scene(frames, grid=(3, 2), spacing_px=30.0, amplitude_px=4.0, size_px=(160, 120), seed=1)
    return write_blob_video(path, scene)


@pytest.fixture
def opens(monkeypatch):
    """Counts the files :func:`probe_video` really opens."""
    count = {"n": 0}
    real = video._probe

    def counting(path):
        count["n"] += 1
        return real(path)

    monkeypatch.setattr(video, "_probe", counting)
    clear_probe_cache()
    yield count
    clear_probe_cache()


def test_a_video_is_opened_once_however_often_and_by_whatever_path_it_is_probed(tmp_path, opens):
    path = clip(tmp_path / "a.mp4", 8)
    first = probe_video(path)
    again = probe_video(str(path))
    other = probe_video(tmp_path / "." / "a.mp4")
    assert opens["n"] == 1
    assert first == again and first.frames == 8 and first.size_px == (160, 120)
    assert other.path == tmp_path / "." / "a.mp4" and other.frames == 8  # the path as given
    clear_probe_cache()
    probe_video(path)
    assert opens["n"] == 2


def test_a_changed_file_is_probed_again(tmp_path, opens):
    path = clip(tmp_path / "a.mp4", 8)
    assert probe_video(path).frames == 8
    stat = path.stat()
    clip(tmp_path / "b.mp4", 11).replace(path)
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))  # a new version, even on a coarse clock
    assert probe_video(path).frames == 11 and opens["n"] == 2


def test_a_removed_or_broken_file_is_still_an_input_error(tmp_path, opens):
    path = clip(tmp_path / "a.mp4", 8)
    probe_video(path)
    path.unlink()
    with pytest.raises(InputError, match="missing"):
        probe_video(path)
    path.write_bytes(b"not a video")
    with pytest.raises(InputError):
        probe_video(path)
    with pytest.raises(InputError):  # a failed probe is not remembered
        probe_video(path)
    assert opens["n"] == 3
