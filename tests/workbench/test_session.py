"""The Qt-free session model: commands do/undo/redo, the journal, reopen, re-track, observers."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

from db.errors import InputError
from pipelines.build.work_files import StoredLabels
from pipelines.labeling.flags import LabelFlag
from tests.workbench.gui_capture import (
    CONFIRM_ALONE,
    CONFIRM_PAIR,
    GAP_FRAMES,
    GAP_MARKER,
    add_names_to_confirm,
    make_tiny_capture,
)
from workbench.session import (
    AcceptName,
    CaptureSession,
    FillGap,
    MarkNotVisible,
    MoveMarker,
    Retrack,
    SwapMarkers,
    UnitSession,
)


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny") / "capture"
    return make_tiny_capture(root)


@pytest.fixture
def tiny(template, tmp_path):
    root = tmp_path / "capture"
    shutil.copytree(template.root, root)
    template.root, saved = root, template.root
    yield template
    template.root = saved


def test_open_loads_tracks_points_and_flags(tiny):
    s = UnitSession.open(tiny.root, "ba")
    assert s.has_tracks and s.has_points
    assert s.frames == 12 and s.camera_names == ("front", "left", "right") and len(s.marker_names) == 56
    assert np.isnan(s.tracks.uv_px[0, GAP_FRAMES[0], GAP_MARKER]).all()
    assert [(f.marker, f.text) for f in s.flagged] == [
        (s.marker_names[7], "low confidence 0.30: seen in one view only (no 3D position); check it")]
    np.testing.assert_allclose(s.reprojected_px(5), tiny.uv_px["ba"][:, 5], atol=1e-6)


def test_move_undo_redo_and_reopen_finds_the_edit(tiny):
    s = UnitSession.open(tiny.root, "ba")
    events = []
    s.subscribe(events.append)
    before = s.tracks.uv_px[1, 3, 10].copy()
    cmd = MoveMarker(cam=1, frame=3, marker=10, uv_px=(100.5, 80.25))
    cmd.do(s)
    assert tuple(s.tracks.uv_px[1, 3, 10]) == (100.5, 80.25) and s.tracks.edited[1, 3, 10] == 1
    assert events[-1].kind == "tracks" and events[-1].frames.tolist() == [3] and events[-1].markers.tolist() == [10]
    cmd.undo(s)
    np.testing.assert_array_equal(s.tracks.uv_px[1, 3, 10], before)
    cmd.do(s)  # redo
    assert s.tracks.uv_px[1, 3, 10, 0] == 100.5
    lines = (s.folder / "edits.jsonl").read_text().splitlines()
    assert [json.loads(line)["op"] for line in lines] == ["names", "do", "undo", "redo"]
    again = UnitSession.open(tiny.root, "ba")
    assert tuple(again.tracks.uv_px[1, 3, 10]) == (100.5, 80.25)
    assert len(again.history) == 1 and again.history[0].label == cmd.label
    again.undo()
    np.testing.assert_array_equal(again.tracks.uv_px[1, 3, 10], before)


def test_fill_gap_interpolates_close_to_truth(tiny):
    s = UnitSession.open(tiny.root, "ba")
    FillGap(cam=0, marker=GAP_MARKER, first=GAP_FRAMES[0] - 1, last=GAP_FRAMES[1] + 1).do(s)
    gap = slice(GAP_FRAMES[0], GAP_FRAMES[1] + 1)
    filled = s.tracks.uv_px[0, gap, GAP_MARKER]
    assert np.isfinite(filled).all()
    assert np.abs(filled - tiny.uv_px["ba"][0, gap, GAP_MARKER]).max() < 0.5
    assert (s.tracks.edited[0, gap, GAP_MARKER] == 1).all()


def test_not_visible_and_swap_are_exactly_undone(tiny):
    s = UnitSession.open(tiny.root, "ba")
    original = s.tracks.uv_px.copy()
    hide = MarkNotVisible(cam=2, marker=5, first=8, last=2)
    hide.do(s)
    assert np.isnan(s.tracks.uv_px[2, 2:9, 5]).all() and np.isfinite(s.tracks.uv_px[2, 9, 5]).all()
    swap = SwapMarkers(marker_a=0, marker_b=1, first=0, last=11)
    swap.do(s)
    np.testing.assert_array_equal(s.tracks.uv_px[0, :, 0], original[0, :, 1])
    with pytest.raises(RuntimeError):
        hide.undo(s)  # undo is last-in first-out
    swap.undo(s)
    hide.undo(s)
    np.testing.assert_array_equal(s.tracks.uv_px, original)
    assert s.tracks.edited.sum() == 0


def test_bad_requests_are_input_errors(tiny):
    s = UnitSession.open(tiny.root, "ba")
    with pytest.raises(InputError, match="no missing frames"):
        FillGap(cam=1, marker=0, first=0, last=5).do(s)
    with pytest.raises(InputError, match="two different markers"):
        SwapMarkers(marker_a=2, marker_b=2, first=0, last=3).do(s)
    with pytest.raises(InputError, match="frame out of range"):
        MoveMarker(cam=0, frame=40, marker=0, uv_px=(1.0, 2.0)).do(s)
    with pytest.raises(InputError, match="nothing to undo"):
        s.undo()
    assert not (s.folder / "edits.jsonl").exists()


def test_history_is_bounded(tiny):
    s = UnitSession.open(tiny.root, "ba", max_history=3)
    for f in range(5):
        MoveMarker(cam=0, frame=f, marker=0, uv_px=(50.0 + f, 60.0)).do(s)
    for _ in range(3):
        s.undo()
    assert not s.can_undo and s.tracks.uv_px[0, 1, 0, 0] == 51.0


def test_untracked_unit_can_be_watched_not_edited(template, tmp_path):
    tiny = make_tiny_capture(tmp_path / "raw", units=("da",), frames=6, tracked=False)
    s = UnitSession.open(tiny.root, "da")
    assert not s.has_tracks and s.frames == 6 and np.isnan(s.tracks.uv_px).all()
    with pytest.raises(InputError, match="not tracked yet"):
        MoveMarker(cam=0, frame=1, marker=0, uv_px=(5.0, 5.0)).do(s)
    cs = CaptureSession.open(tiny.root)
    assert cs.status("da").state == "not run"


def test_capture_statuses_name_the_worst_problems(tiny):
    cs = CaptureSession.open(tiny.root)
    st = cs.statuses()
    assert set(st) == {"ba", "ma"}
    # the same low-confidence flag in both takes is the capture's: said once, flagging neither take
    name = cs.capture.layout.names[7]
    assert any(line.startswith(f"{name}: low confidence") and "in 2 of 2 takes" in line
               for line in cs.triage().systematic)
    assert st["ba"].state == "tracked" and not any("low confidence" in p for p in st["ba"].problems)
    assert st["ba"].notes > 0  # the doubtful marker of the left view is still noted
    cs.select("ba")
    MoveMarker(cam=0, frame=0, marker=0, uv_px=(5.0, 5.0)).do(cs.current)
    assert cs.status("ba").state == "fixed"


def test_retrack_forward_recovers_from_a_fix(tiny):
    pytest.importorskip("pipelines.tracking.ssd")
    s = UnitSession.open(tiny.root, "ba")
    truth = tiny.uv_px["ba"][1, :, 20]
    # simulate a drifted track from frame 3 on, then the operator's fix at frame 3
    from pipelines.capture.edits import replace_range

    drift = replace_range(s.tracks, 1, 20, np.arange(3, 12), truth[3:] + 4.0, np.full(9, 0.9), "drift")
    s.push_edit(drift)
    MoveMarker(cam=1, frame=3, marker=20, uv_px=tuple(truth[3])).do(s)
    progress = []
    before = s.tracks.uv_px.copy()
    cmd = Retrack(cam=1, frame=3, markers=(20,), direction=1)
    cmd.do(s, progress=lambda *a: progress.append(a))
    assert progress and np.abs(s.tracks.uv_px[1, 4:, 20] - truth[4:]).max() < 1.0
    others = np.arange(s.tracks.uv_px.shape[2]) != 20  # tracked along as guides, never changed
    np.testing.assert_array_equal(s.tracks.uv_px[:, :, others], before[:, :, others])
    assert "re-track" in cmd.label
    cmd.undo(s)
    np.testing.assert_allclose(s.tracks.uv_px[1, 4:, 20], truth[4:] + 4.0)


def test_retrack_stops_before_the_next_fix(tiny):
    pytest.importorskip("pipelines.tracking.ssd")
    s = UnitSession.open(tiny.root, "ba")
    _drift(s, tiny, cam=0, marker=30, first=0)  # a bad track, so the re-track does not rejoin it at once
    MoveMarker(cam=0, frame=2, marker=30, uv_px=tuple(tiny.uv_px["ba"][0, 2, 30])).do(s)
    MoveMarker(cam=0, frame=8, marker=30, uv_px=(10.0, 10.0)).do(s)
    cmd = Retrack(cam=0, frame=2, markers=(30,), direction=1)
    cmd.do(s)
    assert set(cmd.edit.frame.tolist()) <= set(range(3, 8))
    assert tuple(s.tracks.uv_px[0, 8, 30]) == (10.0, 10.0)
    _drift(s, tiny, cam=2, marker=30, first=0)
    MoveMarker(cam=2, frame=1, marker=30, uv_px=(10.0, 10.0)).do(s)
    MoveMarker(cam=2, frame=6, marker=30, uv_px=tuple(tiny.uv_px["ba"][2, 6, 30])).do(s)
    back = Retrack(cam=2, frame=6, markers=(30,), direction=-1)
    back.do(s)
    assert set(back.edit.frame.tolist()) <= set(range(2, 6))


def _drift(s, tiny, cam: int, marker: int, first: int, by_px: float = 4.0) -> None:
    """Push a drifted track of ``marker`` in view ``cam`` from ``first`` on (confident, and wrong)."""
    from pipelines.capture.edits import replace_range

    truth = tiny.uv_px[s.name][cam, first:, marker]
    s.push_edit(replace_range(s.tracks, cam, marker, np.arange(first, s.frames), truth + by_px,
                              np.full(len(truth), 0.9), "drift"))


def test_retrack_stops_where_it_rejoins_a_good_track(tiny):
    """A fix at frame 3 of a track that drifted on frames 3-6 only: the re-track replaces 4-6 and keeps
    the good track from where it rejoins it (frame 7 on), untouched."""
    pytest.importorskip("pipelines.tracking.ssd")
    s = UnitSession.open(tiny.root, "ba")
    truth = tiny.uv_px["ba"][1, :, 20]
    from pipelines.capture.edits import replace_range

    s.push_edit(replace_range(s.tracks, 1, 20, np.arange(3, 7), truth[3:7] + 4.0, np.full(4, 0.9), "drift"))
    MoveMarker(cam=1, frame=3, marker=20, uv_px=tuple(truth[3])).do(s)
    good = s.tracks.uv_px[1, 7:, 20].copy()
    cmd = Retrack(cam=1, frame=3, markers=(20,), direction=1)
    cmd.do(s)
    assert cmd.rejoined == {20: 7}
    assert sorted(set(cmd.edit.frame.tolist())) == [4, 5, 6]
    np.testing.assert_array_equal(s.tracks.uv_px[1, 7:, 20], good)  # the good track is left as it was
    assert np.abs(s.tracks.uv_px[1, 4:7, 20] - truth[4:7]).max() < 1.0
    assert "rejoined the existing track at frame 7" in cmd.label
    # on a track that is good all along, the re-track changes nothing and says why
    with pytest.raises(InputError, match="rejoined the existing track"):
        Retrack(cam=0, frame=3, markers=(20,), direction=1).do(s)


def test_edit_retriangulates_the_touched_frame(tiny):
    pytest.importorskip("pipelines.geometry.triangulation")
    s = UnitSession.open(tiny.root, "ba")
    seen = []
    s.subscribe(seen.append)
    truth = tiny.xyz_mm["ba"]
    k = 12
    uv = s.tracks.uv_px[2, 6, k] + (25.0, 0.0)
    MoveMarker(cam=2, frame=6, marker=k, uv_px=tuple(uv)).do(s)
    moved = np.linalg.norm(s.xyz_mm[6, k] - truth[6, k]) if np.isfinite(s.xyz_mm[6, k]).all() else np.inf
    assert moved > 1.0 or not s.used[2, 6, k]  # the point moved, or the bad view was rejected
    assert np.allclose(s.xyz_mm[5], truth[5])  # untouched frames keep their points


class GapThenFound:
    """An SSD-named tracker: forward, marker 20 is lost on frames 5-7 and found again on 8 (the truth
    elsewhere); backward runs (the gap fill) see every seeded marker at the truth.  Records the calls."""

    name = "ssd"

    def __init__(self, truth_uv_px: np.ndarray):
        self.truth = truth_uv_px  # (F, K, 2) of the view
        self.calls: list[tuple[int, int, int | None]] = []

    def track(self, video_path, request, progress=None):
        from pipelines.tracking import Track2D, TrackStatus

        start_uv_px, start_frame, direction, stop_frame = (request.start_uv_px, request.start_frame,
                                                           request.direction, request.stop_frame)
        self.calls.append((start_frame, direction, stop_frame))
        stop = (len(self.truth) if direction > 0 else -1) if stop_frame is None else stop_frame
        frames = np.arange(start_frame, stop, direction)
        uv = np.where(np.isfinite(start_uv_px)[None], self.truth[frames], np.nan)
        if direction > 0:
            uv[np.isin(frames, [5, 6, 7]), 20] = np.nan
        order = np.argsort(frames)
        uv = uv[order]
        status = np.where(np.isfinite(uv[..., 0]), TrackStatus.TRACKED, TrackStatus.LOST).astype(np.uint8)
        return Track2D(uv, np.where(np.isfinite(uv[..., 0]), 0.9, 0.0), status, int(frames.min()),
                       {"marker_diameter_px": 6.0})


def test_retrack_forward_fills_a_gap_back_from_where_the_marker_is_found_again(tiny):
    truth = tiny.uv_px["ba"][1]
    tracker = GapThenFound(truth)
    s = UnitSession.open(tiny.root, "ba", tracker=tracker)
    _drift(s, tiny, cam=1, marker=20, first=3)
    MoveMarker(cam=1, frame=3, marker=20, uv_px=tuple(truth[3, 20])).do(s)
    Retrack(cam=1, frame=3, markers=(20,), direction=1).do(s)
    assert tracker.calls[0][1] == 1 and any(d == -1 for _, d, _ in tracker.calls[1:])  # forward, then back
    np.testing.assert_allclose(s.tracks.uv_px[1, 4:, 20], truth[4:, 20])  # the gap 5-7 filled, no NaN
    # backward re-tracks get no fill (it tracks forward in time, which the build's fill does not do)
    tracker.calls.clear()
    _drift(s, tiny, cam=1, marker=20, first=0)
    MoveMarker(cam=1, frame=9, marker=20, uv_px=tuple(truth[9, 20])).do(s)
    Retrack(cam=1, frame=9, markers=(20,), direction=-1).do(s)
    assert all(d == -1 for _, d, _ in tracker.calls) and len(tracker.calls) == 1


def test_a_name_every_take_asks_about_is_accepted_in_the_others_each_in_its_own_journal(tiny):
    for unit in ("ba", "ma"):
        add_names_to_confirm(tiny.root, unit)
    a, b = CONFIRM_PAIR
    session = CaptureSession.open(tiny.root)
    here = session.select("ma")
    AcceptName(marker=here.marker_index(a)).do(here)  # answered in the window
    seen = []
    assert session.accept_name_in_takes(a, skip=["ma"], progress=lambda *args: seen.append(args)) == ["ba"]
    assert seen[-1][1:] == (1, 1)
    other = UnitSession.open(tiny.root, "ba")
    assert [f.marker for f in other.to_confirm] == [b, CONFIRM_ALONE]  # only that name, only there
    assert [f.marker for f in UnitSession.open(tiny.root, "ma").to_confirm] == [b, CONFIRM_ALONE]
    assert session.accept_name_in_takes(a, skip=["ma"]) == []  # nothing left to answer
    other.undo_edit()  # that take's undo takes its own answer back
    assert [f.marker for f in UnitSession.open(tiny.root, "ba").to_confirm] == [a, b, CONFIRM_ALONE]


def test_a_name_to_confirm_is_accepted_or_swapped_journalled_and_undone(tiny):
    s = UnitSession.open(tiny.root, "ba")
    a, b = s.marker_names[3], s.marker_names[4]
    stored = StoredLabels.load(s.workspace, s.files.labels())
    flags = [LabelFlag(a, "confirm", "swap_margin", 1.1, 0.9, rival=b),
             LabelFlag(b, "confirm", "swap_margin", 1.1, 0.9, rival=a)]
    StoredLabels(stored.cameras, stored.marker_names, replace(stored.labels, flagged=flags)).save(
        s.workspace, s.files.labels(), "test")
    s = UnitSession.open(tiny.root, "ba")
    assert [f.marker for f in s.to_confirm] == [a, b]
    original = s.tracks.uv_px.copy()
    accept = AcceptName(marker=3)
    accept.do(s)
    assert [f.marker for f in s.to_confirm] == [b]
    np.testing.assert_array_equal(s.tracks.uv_px, original)  # accepting moves nothing
    assert [f.marker for f in UnitSession.open(tiny.root, "ba").to_confirm] == [b]  # journalled
    accept.undo(s)
    assert [f.marker for f in s.to_confirm] == [a, b]
    SwapMarkers(marker_a=3, marker_b=4, first=0, last=s.frames - 1).do(s)
    assert s.to_confirm == [] and UnitSession.open(tiny.root, "ba").to_confirm == []
