"""The operator confirms doubtful names in the Tracks tab: listed first, shown at frame 0 with the
partner named in every view, answered by one key (A: right, W: swap over the take), journalled and
undone; driven with real key and mouse events on the real window."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import Qt

from db.layout import load_layout
from pipelines.labeling.flags import LabelFlag
from tests.workbench.gui_capture import (  # noqa: F401
    CONFIRM_ALONE,
    CONFIRM_PAIR,
    add_names_to_confirm,
    label_with_measured_layout,
    make_tiny_capture,
    no_leaked_widgets,
    open_main_window,
)
from workbench.gui.help import SHORTCUTS, shortcuts_markdown
from workbench.session import UnitSession
from workbench.session.triage import CONFIRM, confirm_partner

pytestmark = pytest.mark.usefixtures("no_leaked_widgets")
DOCS = Path(__file__).resolve().parents[2] / "docs"


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    tiny = make_tiny_capture(tmp_path_factory.mktemp("confirm") / "capture")
    add_names_to_confirm(tiny.root, "ma")  # the second unit: the list has to open it
    return tiny


@pytest.fixture
def capture(template, tmp_path):
    root = tmp_path / "capture"
    shutil.copytree(template.root, root)
    return root


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    """The tiny capture named from a layout.toml measured with 1 mm error (seed 7) by the build's
    labeling: it asks to confirm lip_inner_upper_l3 (rival lip_inner_lower_l2), whose name is right."""
    tiny = make_tiny_capture(tmp_path_factory.mktemp("measured") / "capture")
    flags = label_with_measured_layout(tiny.root, "ma", noise_mm=1.0, seed=7)
    assert [(f.marker, f.rival) for f in flags if f.outcome == "confirm"] == [REAL_CONFIRM]
    return tiny


REAL_CONFIRM = ("lip_inner_upper_l3", "lip_inner_lower_l2")


def journalled(root: Path, unit: str) -> list[str]:
    """The labels of the edits in the unit's journal (``edits.jsonl``), oldest first."""
    path = root / "work" / "units" / unit / "edits.jsonl"
    lines = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
    return [e["edit"]["label"] for e in lines if e["op"] == "do"]


def confirm_items(w) -> list[tuple[str, str, str]]:
    return [(p.take, p.marker, p.partner) for p in w.problems.shown if p.severity == CONFIRM]


def click_row(qtbot, table, row: int) -> None:
    rect = table.visualItemRect(table.item(row, 5))
    qtbot.mouseClick(table.viewport(), Qt.MouseButton.LeftButton, pos=rect.center())


def test_names_to_confirm_are_listed_first_with_their_partner(qtbot, capture):
    w = open_main_window(qtbot, capture)
    a, b = CONFIRM_PAIR
    shown = w.problems.shown
    assert [p.severity for p in shown[:3]] == [CONFIRM] * 3 and all(p.severity < CONFIRM for p in shown[3:])
    assert confirm_items(w) == [("ma", a, b), ("ma", b, a), ("ma", CONFIRM_ALONE, confirm_partner(
        LabelFlag(CONFIRM_ALONE, "confirm", "swap_margin"), load_layout("paper56")))]
    assert w.problems.table.item(0, 0).text() == "confirm name" and "A: the names are right" in shown[0].text
    close_to = confirm_items(w)[2][2]
    layout = load_layout("paper56")
    d = np.linalg.norm(layout.neutral_mm - layout.neutral_mm[layout.index(CONFIRM_ALONE)], axis=1)
    assert close_to == layout.names[np.argsort(d)[1]]  # no rival recorded: the nearest marker in the layout
    w.close()


def test_p_shows_the_pair_at_frame_0_named_in_every_view_and_a_accepts_both(qtbot, capture):
    w = open_main_window(qtbot, capture)
    a, b = CONFIRM_PAIR
    w.tracks.timeline.set_frame(5)
    qtbot.keyClick(w, Qt.Key.Key_P)  # the first problem: the first name to confirm, in unit ma
    s = w.session.current
    ka, kb = s.marker_index(a), s.marker_index(b)
    assert s.name == "ma" and w.tracks.frame == 0 and w.tracks.marker == ka and w.tracks.donors == [kb]
    qtbot.waitUntil(lambda: not w.tracks.frames_pending, timeout=10000)
    for view in w.tracks.views:  # both names, in all three views, beside their rings
        assert (view.name_shown(ka), view.name_shown(kb)) == (a, b)
        assert view.marker_item(ka).label.toPlainText().strip() == a
        others = [k for k in range(len(s.marker_names)) if k not in (ka, kb)]
        assert not any(view.name_shown(k) for k in others)
    assert f"{a} and {b}" in w.tracks.info.text()
    qtbot.keyClick(w, Qt.Key.Key_A)
    assert journalled(capture, "ma") == [f"accept name {a}", f"accept name {b}"]
    assert [f.marker for f in s.to_confirm] == [CONFIRM_ALONE]
    assert [m for _, m, _ in confirm_items(w)] == [CONFIRM_ALONE]  # the answered items left the list
    assert w.tracks.marker == s.marker_index(CONFIRM_ALONE)  # ... and the next one is shown
    assert w.undo_stack.count() == 1  # the pair is one question: one undo step
    qtbot.keyClick(w, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    assert [f.marker for f in s.to_confirm] == [a, b, CONFIRM_ALONE]
    assert [m for _, m, _ in confirm_items(w)] == [a, b, CONFIRM_ALONE]  # undo brings them back
    assert [f.marker for f in UnitSession.open(capture, "ma").to_confirm] == [a, b, CONFIRM_ALONE]
    w.close()


def test_w_swaps_the_two_names_over_the_whole_take(qtbot, capture):
    w = open_main_window(qtbot, capture)
    a, b = CONFIRM_PAIR
    table = w.problems.table
    row = next(r for r in range(table.rowCount()) if table.item(r, 2).text() == b)
    click_row(qtbot, table, row)  # the item of b (its partner: a), chosen with the mouse
    s = w.session.current
    ka, kb = s.marker_index(a), s.marker_index(b)
    assert w.tracks.marker == kb and w.tracks.donors == [ka] and w.tracks.frame == 0
    before = s.tracks.uv_px.copy()
    qtbot.keyClick(w, Qt.Key.Key_W)
    np.testing.assert_array_equal(s.tracks.uv_px[:, :, ka], before[:, :, kb])  # every view, every frame
    np.testing.assert_array_equal(s.tracks.uv_px[:, :, kb], before[:, :, ka])
    assert s.tracks.uv_px.shape[1] == s.frames and np.isfinite(before[:, :, [ka, kb]]).any()
    assert [f.marker for f in s.to_confirm] == [CONFIRM_ALONE]
    assert [m for _, m, _ in confirm_items(w)] == [CONFIRM_ALONE]
    again = UnitSession.open(capture, "ma")  # journalled at once: a crash loses nothing
    np.testing.assert_array_equal(again.tracks.uv_px[:, :, ka], before[:, :, kb])
    qtbot.keyClick(w, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    np.testing.assert_array_equal(s.tracks.uv_px, before)
    assert len(confirm_items(w)) == 3
    w.close()


def test_shift_a_accepts_the_names_here_and_in_every_other_take_that_asks(qtbot, capture):
    add_names_to_confirm(capture, "ba")  # both units ask about the same names
    w = open_main_window(qtbot, capture)
    a, b = CONFIRM_PAIR
    assert [(t, m) for t, m, _ in confirm_items(w)] == [("ba", a), ("ba", b), ("ba", CONFIRM_ALONE),
                                                         ("ma", a), ("ma", b), ("ma", CONFIRM_ALONE)]
    qtbot.keyClick(w, Qt.Key.Key_P)
    assert w.session.current.name == "ba"
    qtbot.keyClick(w, Qt.Key.Key_A, Qt.KeyboardModifier.ShiftModifier)
    qtbot.waitUntil(lambda: not w.runner.busy and bool(journalled(capture, "ma")), timeout=30000)
    qtbot.waitUntil(lambda: not w.status_runner.busy, timeout=30000)  # the problems list read again
    assert journalled(capture, "ba") == [f"accept name {a}", f"accept name {b}"]
    assert journalled(capture, "ma") == [f"accept name {a}", f"accept name {b}"]
    assert [(t, m) for t, m, _ in confirm_items(w)] == [("ba", CONFIRM_ALONE), ("ma", CONFIRM_ALONE)]
    assert "1 more take" in w.statusBar().currentMessage()
    assert w.undo_stack.count() == 1  # here: one undo step, as A
    assert [f.marker for f in UnitSession.open(capture, "ma").to_confirm] == [CONFIRM_ALONE]
    w.close()


def test_the_keys_without_a_name_to_confirm_say_what_to_do(qtbot, capture):
    w = open_main_window(qtbot, capture)  # unit ba: nothing to confirm there
    w.tracks.select_marker(10)
    qtbot.keyClick(w, Qt.Key.Key_A)
    assert "not one to confirm" in w.errors[-1] and w.undo_stack.count() == 0
    qtbot.keyClick(w, Qt.Key.Key_W)
    assert "not one to confirm" in w.errors[-1] and w.undo_stack.count() == 0
    view = w.tracks.views[0]
    assert not any(view.name_shown(k) for k in range(len(w.session.current.marker_names)))
    w.close()


def test_the_keys_are_in_the_help_and_in_docs_gui():
    keys = {name: key for name, key, _ in SHORTCUTS}
    assert (keys["accept_name"], keys["swap_names"], keys["accept_name_all"]) == ("A", "W", "Shift+A")
    assert len(set(keys.values())) == len(keys)  # no key does two things
    text = (DOCS / "gui.md").read_text(encoding="utf-8")
    for line in shortcuts_markdown().splitlines():
        assert line in text


def test_triage_lists_every_takes_names_to_confirm_and_leaves_out_the_answered(capture):
    from pipelines.capture.folder import open_capture
    from pipelines.capture.workspace import Workspace
    from workbench.session import AcceptName
    from workbench.session.triage import triage_capture

    add_names_to_confirm(capture, "ba")  # the same flags in every take: still each take's own question
    cap, ws = open_capture(capture), Workspace.for_capture(capture)
    triage = triage_capture(cap, ws)
    assert {(p.take, p.marker) for p in triage.ordered() if p.severity == CONFIRM} == \
        {(t, m) for t in ("ba", "ma") for m in (*CONFIRM_PAIR, CONFIRM_ALONE)}
    assert not any("confirm" in line for line in triage.systematic)
    session = UnitSession.open(capture, "ba")
    AcceptName(marker=session.marker_index(CONFIRM_ALONE)).do(session)
    again = triage_capture(cap, ws)  # from the journal on disk, as the window's next status read
    assert {p.marker for p in again.problems["ba"] if p.severity == CONFIRM} == set(CONFIRM_PAIR)


def test_a_name_the_labeling_flagged_is_reviewed_swapped_undone_and_accepted(qtbot, measured, tmp_path):
    root = tmp_path / "capture"
    shutil.copytree(measured.root, root)
    a, b = REAL_CONFIRM
    w = open_main_window(qtbot, root)
    assert confirm_items(w) == [("ma", a, b)] and w.problems.shown[0].severity == CONFIRM
    click_row(qtbot, w.problems.table, 0)
    qtbot.waitUntil(lambda: not w.tracks.frames_pending, timeout=10000)
    s = w.session.current
    ka, kb = s.marker_index(a), s.marker_index(b)
    assert w.tracks.frame == 0 and w.tracks.confirm_pair == (ka, kb)
    assert all((v.name_shown(ka), v.name_shown(kb)) == (a, b) for v in w.tracks.views)
    before = s.tracks.uv_px.copy()
    qtbot.keyClick(w, Qt.Key.Key_W)
    np.testing.assert_array_equal(s.tracks.uv_px[:, :, [ka, kb]], before[:, :, [kb, ka]])
    assert s.to_confirm == [] and confirm_items(w) == []
    assert journalled(root, "ma") == [f"swap {a} and {b} 0-{s.frames - 1}"]
    qtbot.keyClick(w, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    np.testing.assert_array_equal(s.tracks.uv_px, before)
    assert confirm_items(w) == [("ma", a, b)]
    qtbot.keyClick(w, Qt.Key.Key_P)  # back to it, and this time: the name is right
    qtbot.keyClick(w, Qt.Key.Key_A)
    assert s.to_confirm == [] and confirm_items(w) == [] and journalled(root, "ma")[-1] == f"accept name {a}"
    np.testing.assert_array_equal(s.tracks.uv_px, before)  # accepting moves nothing
    w.close()
    again = open_main_window(qtbot, root)  # the journal answered it: the next triage asks no more
    assert confirm_items(again) == []
    again.close()


def test_an_untracked_take_answers_nothing_and_says_why(qtbot, tmp_path):
    raw = make_tiny_capture(tmp_path / "raw", units=("da",), frames=5, tracked=False)
    w = open_main_window(qtbot, raw.root)
    w.tracks.select_marker(3)
    qtbot.keyClick(w, Qt.Key.Key_A)
    assert "not tracked yet" in w.errors[-1] and w.undo_stack.count() == 0
    qtbot.keyClick(w, Qt.Key.Key_W)
    assert "not tracked yet" in w.errors[-1] and w.undo_stack.count() == 0
    w.close()
