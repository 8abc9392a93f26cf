"""pipelines.detection.working_scale and the trackers' ``work_height_px``: the marker steps run on shrunk frames
and everything comes back in the video's own pixels."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.capture.video import read_frame
from pipelines.detection.detect import detect_markers
from pipelines.detection.working_scale import WorkingScale, working_cameras
from pipelines.geometry.cameras import Camera, CameraSet
from pipelines.tracking import LKTracker, SSDTracker, TrackRequest
from tests.pipelines.blobvideo import wandering_scene, write_blob_video

HD = WorkingScale.for_height((1920, 1080), 480)


def test_the_working_size_keeps_the_aspect_and_leaves_small_video_alone():
    assert HD.work_px == (853, 480) and not HD.identity
    assert WorkingScale.for_height((640, 480), 480).identity
    assert WorkingScale.for_height((640, 480), None).identity
    assert WorkingScale.for_height((640, 480), 720).identity  # never enlarged


@settings(max_examples=50, deadline=None)
@given(st.floats(-10, 2000), st.floats(-10, 1200))
def test_to_work_and_to_full_are_inverse(u, v):
    uv = np.array([[u, v]])
    assert np.allclose(HD.to_full(HD.to_work(uv)), uv)


def test_nan_stays_nan():
    assert np.isnan(HD.to_full(np.full((2, 2), np.nan))).all()


def test_pixel_centres_follow_the_area_average():
    """A bright 9x9 square (an integer number of 3x3 blocks) keeps its centre through a 3x shrink."""
    img = np.zeros((90, 120), np.uint8)
    img[30:39, 60:69] = 255  # centre (64, 34) in full px
    scale = WorkingScale.for_height((120, 90), 30)
    small = scale.frame(img).astype(float)
    ys, xs = np.mgrid[:small.shape[0], :small.shape[1]]
    centre = np.array([(xs * small).sum(), (ys * small).sum()]) / small.sum()
    assert np.allclose(scale.to_full(centre), [64.0, 34.0], atol=1e-9)


def test_a_working_camera_projects_where_the_full_camera_does():
    cam = Camera("front", [[1400.0, 0.5, 955.0], [0, 1390.0, 545.0], [0, 0, 1]], [0.05, -0.1, 0.001, 0.002, 0.0],
                 np.eye(3), [0.0, 0.0, 0.0], (1920, 1080))
    xyz = np.random.default_rng(0).uniform([-60, -60, 500], [60, 60, 700], (50, 3))
    work = HD.camera(cam)
    assert work.size_px == HD.work_px
    assert np.allclose(HD.to_full(work.project(xyz)), cam.project(xyz), atol=1e-9)
    cams = working_cameras(CameraSet((cam,)), {"front": HD})
    assert np.allclose(cams[0].K, work.K)


@pytest.fixture(scope="module")
def hd_video(tmp_path_factory):
    """1280x720 video with 13 px markers (what 720p recordings of the paper's layout look like)."""
    scene = wandering_scene(30, grid=(6, 4), spacing_px=90.0, amplitude_px=12.0, size_px=(1280, 720), seed=5,
                            diameter_px=13.0)
    return write_blob_video(tmp_path_factory.mktemp("hd") / "hd.mp4", scene, noise_std=2.0), scene


def test_a_forward_stream_gives_every_frame_shrunk_whichever_thread_shrank_it(hd_video, monkeypatch):
    # the decoding thread shrinks the frames it is ahead with, the tracker's thread the others: the
    # frames are the same either way, and with a slow consumer the decoder does shrink some
    import threading
    import time

    import pipelines.detection.working_scale as ws
    from pipelines.capture.video import iter_frames
    from pipelines.tracking.base import FrameRange, open_forward, stream_frames

    path, _ = hd_video
    scale = WorkingScale.for_height((1280, 720), 480)
    want = [scale.frame(g) for g in iter_frames(path)]
    resize, shrunk_in = ws.cv2.resize, []

    def counted(*args, **kwargs):
        shrunk_in.append(threading.current_thread().name)
        return resize(*args, **kwargs)

    monkeypatch.setattr(ws.cv2, "resize", counted)
    got = []
    for _, gray in stream_frames(path, FrameRange(0, len(want), 1), scale, open_forward(path, 0, 1)):
        got.append(gray)
        # a consumer slower than decoding, however loaded the machine: it waits until the decoder is a few
        # frames ahead (has shrunk frames beyond the next), or 3 s
        deadline = time.monotonic() + 3.0
        while len(shrunk_in) < min(len(got) + 3, len(want)) and time.monotonic() < deadline:
            time.sleep(0.005)
    assert len(got) == len(want) and len(shrunk_in) == len(want)  # each frame shrunk once
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)
    assert shrunk_in.count("read-ahead") >= len(want) // 2  # most by the decoder, which was ahead
    assert shrunk_in[0] == threading.current_thread().name  # the start frame: here, at once


def test_detections_on_the_shrunk_frame_land_on_the_markers_in_full_pixels(hd_video):
    path, scene = hd_video
    scale = WorkingScale.for_height((1280, 720), 480)
    det = detect_markers(scale.frame(read_frame(path, 0)))
    uv = scale.to_full(det.uv_px)
    d = np.linalg.norm(uv[:, None] - scene.uv_px[0][None], axis=-1).min(axis=1)
    assert len(det) == len(scene.uv_px[0]) and np.median(d) < 0.15 and d.max() < 0.5


@pytest.mark.parametrize("make, median_px, p95_px", [(SSDTracker, 0.2, 0.6), (LKTracker, 0.35, 0.8)])
def test_tracks_made_on_shrunk_frames_are_in_the_videos_pixels(hd_video, make, median_px, p95_px):
    """Measured: SSD 0.13 / 0.31 px, LK 0.26 / 0.48 px (full-resolution px; a working pixel is 1.5 of
    them).  On these isolated blobs the full frames do as well; on the face they do not (133 swaps at
    1080p: docs/benchmarks.md)."""
    path, scene = hd_video
    track = make().track(path, TrackRequest(scene.uv_px[0], work_height_px=480))
    err = np.linalg.norm(track.uv_px - scene.uv_px[:len(track.uv_px)], axis=-1)
    assert np.isfinite(err).mean() > 0.95
    assert np.nanmedian(err) < median_px and np.nanpercentile(err, 95) < p95_px
    assert track.settings["work_px"] == [853, 480]


def test_the_measured_diameter_is_reported_in_the_videos_pixels(hd_video):
    path, scene = hd_video
    track = SSDTracker().track(path, TrackRequest(scene.uv_px[0], work_height_px=480, stop_frame=3))
    assert 9.0 < track.settings["marker_diameter_px"] < 15.0  # the 13 px disc, not its 8.7 px working size


def test_a_backward_run_on_shrunk_frames_agrees_with_the_truth(hd_video):
    path, scene = hd_video
    last = len(scene.uv_px) - 1
    track = SSDTracker().track(path, TrackRequest(scene.uv_px[last], start_frame=last, direction=-1,
                                                  work_height_px=480))
    err = np.linalg.norm(track.uv_px - scene.uv_px[track.frames], axis=-1)
    assert np.nanmedian(err) < 0.2


def test_labels_come_back_in_full_pixels_with_their_flags_figures():
    from pipelines.build.take_steps import _labels_converted
    from pipelines.labeling import Labels
    from pipelines.labeling.flags import LabelFlag

    scales = {"front": WorkingScale.for_height((1440, 720), 480), "left": WorkingScale.for_height((1440, 720), 480)}
    uv = np.array([[[10.0, 20.0]], [[np.nan, np.nan]]])
    flags = [LabelFlag("chin_c", "low_confidence", "reprojection", 0.8, 0.41),  # in working px
             LabelFlag("jaw_l", "low_confidence", "off_layout", 2.5, 0.45)]  # mm: not converted
    labels = Labels(uv, np.zeros((1, 3)), np.ones(1), flags)
    full = _labels_converted(labels, ["front", "left"], scales, to_full=True)
    assert np.allclose(full.uv_px[0, 0], [15.25, 30.25]) and np.isnan(full.uv_px[1]).all()
    assert [f.text for f in full.flagged] == ["low confidence 0.41: reprojection error 1.2 px; check it",
                                              "low confidence 0.45: 2.5 mm from where the fitted layout puts it; "
                                              "check it"]
    back = _labels_converted(full, ["front", "left"], scales, to_full=False)
    assert np.allclose(back.uv_px[0, 0], [10.0, 20.0]) and back.flagged == full.flagged


def test_backward_runs_take_the_frames_a_forward_run_kept(hd_video, monkeypatch):
    # the backfill's backward runs visit the forward run's frames again: kept at the working size, they
    # are not decoded a second time, and they are the same pixels a decode gives
    import pipelines.tracking.base as base
    from pipelines.capture.video import iter_frames

    path, _ = hd_video
    scale = WorkingScale.for_height((1280, 720), 480)
    want = [scale.frame(g) for g in iter_frames(path)]
    n = len(want)
    kept = base.KeptFrames()
    forward = [g for _, g in base.stream_frames(path, base.FrameRange(0, n, 1), scale, base.open_forward(path, 0, 1),
                                                kept)]
    assert len(forward) == n
    assert kept.span(0, n - 1, scale.work_px[::-1]) is not None  # every frame kept
    assert kept.span(0, n - 1, (720, 1280)) is None  # not at another size

    def no_decoding(*args, **kwargs):
        raise AssertionError("decoded again")

    monkeypatch.setattr(base, "iter_frames", no_decoding)
    back = list(base.stream_frames(path, base.FrameRange(n - 1, -1, -1), scale, kept=kept))
    assert [i for i, _ in back] == list(range(n - 1, -1, -1))
    for i, g in back:
        np.testing.assert_array_equal(g, want[i])
    monkeypatch.undo()

    # kept up to its size only: the frames it lacks are decoded, the same pixels either way
    small = base.KeptFrames(max_bytes=want[0].nbytes * 3)
    list(base.stream_frames(path, base.FrameRange(0, n, 1), scale, base.open_forward(path, 0, 1), small))
    assert small.span(0, 2, None) is not None and small.span(0, 3, None) is None
    for i, g in base.stream_frames(path, base.FrameRange(n - 1, -1, -1), scale, kept=small):
        np.testing.assert_array_equal(g, want[i])
