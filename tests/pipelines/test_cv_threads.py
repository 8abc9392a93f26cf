"""OpenCV's thread count around the tracker's many small calls (pipelines.cv_threads)."""

import threading

import cv2
import numpy as np
import pytest

from pipelines import cv_threads


@pytest.fixture
def two_threads():
    before = cv2.getNumThreads()
    cv2.setNumThreads(2)
    yield
    cv2.setNumThreads(before)


def test_one_thread_inside_and_the_count_restored_after(two_threads):
    with cv_threads.single_threaded():
        assert cv2.getNumThreads() == 1
    assert cv2.getNumThreads() == 2


def test_restored_after_an_error(two_threads):
    with pytest.raises(RuntimeError), cv_threads.single_threaded():
        raise RuntimeError("boom")
    assert cv2.getNumThreads() == 2


def test_overlapping_users_restore_only_when_the_last_leaves(two_threads):
    inside, leave = threading.Event(), threading.Event()

    def other():
        with cv_threads.single_threaded():
            inside.set()
            leave.wait(5)

    t = threading.Thread(target=other)
    t.start()
    inside.wait(5)
    with cv_threads.single_threaded():
        pass
    assert cv2.getNumThreads() == 1  # the other thread is still inside
    leave.set()
    t.join(5)
    assert cv2.getNumThreads() == 2


def test_tracking_leaves_the_count_as_it_was(two_threads, tmp_path):
    from pipelines.tracking import SSDTracker
    from tests.pipelines.blobvideo import occlusion_scene, write_blob_video

    scene = occlusion_scene(12, hidden=(4, 8))
    path = write_blob_video(tmp_path / "occ.mp4", scene, noise_std=2.0)
    seen = []
    track = SSDTracker().track(path, scene.uv_px[0], progress=lambda *a: seen.append(cv2.getNumThreads()))
    assert seen and set(seen) == {1}  # the steps ran with one OpenCV thread
    assert cv2.getNumThreads() == 2
    assert np.isfinite(track.uv_px[0]).all()
