"""The operator's main window: menus, the unit list, and the tabs.

Tabs (``--tab`` names): ``tracks`` (three views + timeline + fixing), ``3d``, ``visemes``
(grouping editor), ``export``, ``preview``.  On a mocap capture the ``tracks`` tab is the
:class:`~workbench.gui.mocap_tab.MocapTab` (the take's 3D trajectories + the timeline + the 3D
fixes) and ``3d`` names the same tab; the Edit and View menus act on whichever is shown
(:attr:`MainWindow.editor`).  Long steps run in :class:`StepRunner` with the
progress bar and Cancel in the status bar; a failure shows its ``error:`` text in the red banner
above the tabs (never a modal box, never a crash).
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QAction, QKeySequence, QUndoStack
from PySide6.QtWidgets import (
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QMainWindow,
    QProgressBar,
    QPushButton,
    QSplitter,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)

from db.errors import InputError
from workbench.gui.build_actions import BuildActions
from workbench.gui.export_tab import ExportTab
from workbench.gui.grouping_editor import GroupingEditor
from workbench.gui.help import SHORTCUTS, ShortcutsDialog
from workbench.gui.mocap_tab import MocapTab
from workbench.gui.preview_tab import PreviewTab
from workbench.gui.problems_panel import ProblemsPanel
from workbench.gui.review import ReviewActions
from workbench.gui.tracks_tab import TracksTab
from workbench.gui.units_panel import UnitsPanel
from workbench.gui.view3d import ERR_RANGE_PX, View3D
from workbench.gui.worker import StepRunner
from workbench.session import CaptureSession
from workbench.session.unit import MAX_HISTORY

TAB_NAMES = ("tracks", "3d", "visemes", "export", "preview")
#: The unit statuses are read this long after a capture opens, so the first unit shows first.
STATUS_DELAY_MS = 100


class ErrorBanner(QWidget):
    """The red ``error: ...`` line above the tabs, with a Dismiss button."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.label = QLabel()
        self.label.setWordWrap(True)
        self.label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.setStyleSheet("background:#7a1010; color:white; padding:3px;")
        dismiss = QPushButton("Dismiss")
        dismiss.clicked.connect(self.hide)
        row = QHBoxLayout(self)
        row.setContentsMargins(4, 2, 4, 2)
        row.addWidget(self.label, 1)
        row.addWidget(dismiss)
        self.hide()

    def show_error(self, message: str) -> None:
        self.label.setText(f"error: {message}")
        self.show()


class MainWindow(BuildActions, ReviewActions, QMainWindow):
    """``MainWindow(capture=None, work_dir=None)``; ``open_capture(path)`` opens one later."""

    def __init__(self, capture: str | Path | None = None, work_dir: str | Path | None = None, tracker=None):
        super().__init__()
        self.setWindowTitle("Viseme Workbench")
        self.resize(1500, 920)
        self.work_dir, self.tracker = work_dir, tracker
        self.session: CaptureSession | None = None
        self.errors: list[str] = []
        self.runner = StepRunner(self)
        self.status_runner = StepRunner(self)
        self.statuses_read = False  # the last status read ended (with the statuses or an error)
        self.status_runner.failed.connect(self._status_failed)
        self.undo_stack = QUndoStack(self)
        self.undo_stack.setUndoLimit(MAX_HISTORY)  # the same bound as the session's: one history
        self.banner = ErrorBanner()
        self.units = UnitsPanel()
        self.units.setMinimumWidth(280)
        self.units.unit_selected.connect(self.select_unit)
        self.problems = ProblemsPanel()
        self.problems.problem_selected.connect(self.go_to_problem)
        self.tracks = TracksTab(self.undo_stack, self.runner)
        self.tracks.error.connect(self.show_error)
        self.tracks.message.connect(lambda m: self.statusBar().showMessage(m, 8000))
        self.tracks.frame_changed.connect(lambda f: self._update_3d())
        self.tracks.name_answered.connect(self._name_answered)
        self.mocap = MocapTab(self.undo_stack, self.runner)
        self.mocap.error.connect(self.show_error)
        self.mocap.message.connect(lambda m: self.statusBar().showMessage(m, 8000))
        self.view3d = View3D()
        self.grouping = GroupingEditor()
        self.grouping.error.connect(self.show_error)
        self.export = ExportTab(self.runner)
        self.export.error.connect(self.show_error)
        self.export.build_requested.connect(self.build_database)
        self.export.export_requested.connect(self.export_tables)
        self.preview = PreviewTab(self.runner)
        self.preview.error.connect(self.show_error)
        self.tabs = QTabWidget()
        for widget, title in ((self.tracks, "Tracks"), (self.view3d, "3D"), (self.grouping, "Visemes"),
                              (self.export, "Export"), (self.preview, "Preview")):
            self.tabs.addTab(widget, title)
        self.tabs.currentChanged.connect(lambda i: self._update_3d())
        left = QSplitter(Qt.Orientation.Vertical)
        left.addWidget(self.units)
        left.addWidget(self.problems)
        left.setSizes([420, 380])
        split = QSplitter(Qt.Orientation.Horizontal)
        split.addWidget(left)
        split.addWidget(self.tabs)
        split.setStretchFactor(1, 4)
        split.setSizes([300, 1200])
        central = QWidget()
        col = QVBoxLayout(central)
        col.setContentsMargins(2, 2, 2, 2)
        col.addWidget(self.banner)
        col.addWidget(split, 1)
        self.setCentralWidget(central)
        self._build_status_bar()
        self.actions: dict[str, QAction] = {}
        self._build_menus()
        self._connect_history()
        self.runner.started.connect(self._job_started)
        self.runner.progress.connect(self._job_progress)
        self.runner.failed.connect(lambda label, msg: self.show_error(f"{label}: {msg}"))
        self.runner.cancelled.connect(lambda label: self.statusBar().showMessage(f"{label}: cancelled", 8000))
        self.runner.finished.connect(lambda label, _: self.statusBar().showMessage(f"{label}: done", 8000))
        self.runner.idle.connect(self._job_idle)
        if capture is not None:
            self.open_capture(capture)

    # -- chrome -----------------------------------------------------------------------------------
    def _build_status_bar(self) -> None:
        self.job_label = QLabel("")
        self.progress_bar = QProgressBar()
        self.progress_bar.setMaximumWidth(320)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.clicked.connect(self.runner.cancel)
        for w in (self.job_label, self.progress_bar, self.cancel_button):
            self.statusBar().addPermanentWidget(w)
            w.hide()

    def _action(self, name: str, text: str, slot, menu) -> QAction:
        key = dict((n, k) for n, k, _ in SHORTCUTS).get(name)
        action = QAction(text, self)
        if key:
            action.setShortcut(QKeySequence(key))
        action.triggered.connect(lambda checked=False: slot())
        menu.addAction(action)
        self.addAction(action)  # shortcuts work whatever has focus in the window
        self.actions[name] = action
        return action

    def _build_menus(self) -> None:
        bar = self.menuBar()
        file = bar.addMenu("&File")
        self._action("open", "&Open capture...", self._ask_open, file)
        self._action("screenshot", "Save &screenshot...", self._ask_screenshot, file)
        file.addSeparator()
        quit_action = QAction("&Quit", self, shortcut=QKeySequence.StandardKey.Quit)
        quit_action.triggered.connect(self.close)
        file.addAction(quit_action)
        edit = bar.addMenu("&Edit")
        for name, maker in (("undo", self.undo_stack.createUndoAction), ("redo", self.undo_stack.createRedoAction)):
            action = maker(self, "&Undo" if name == "undo" else "&Redo")
            action.setShortcut(QKeySequence(dict((n, k) for n, k, _ in SHORTCUTS)[name]))
            edit.addAction(action)
            self.addAction(action)
            self.actions[name] = action
        edit.addSeparator()
        self._action("fill", "&Fill gap", lambda: self.editor.fill_gap(), edit)
        self._action("from3d", "Fill from &3D (the other views)", lambda: self.editor.fill_from_3d(), edit)
        self._action("accept", "&Accept the re-track", lambda: self.editor.accept_retrack(), edit)
        self._action("hide", "Mark &not visible", lambda: self.editor.mark_not_visible(), edit)
        self._action("retrack_forward", "Re-&track forward", lambda: self.editor.retrack(1), edit)
        self._action("retrack_backward", "Re-track &backward", lambda: self.editor.retrack(-1), edit)
        self._action("swap", "&Swap markers", lambda: self.editor.swap(), edit)
        self._action("accept_name", "Names to confirm: the names are &right", lambda: self.editor.accept_name(), edit)
        self._action("swap_names", "Names to confirm: s&wap the two names over the take",
                     lambda: self.editor.swap_names(), edit)
        self._action("accept_name_all", "Names to confirm: right here and in &every take that asks",
                     self.accept_name_in_every_take, edit)
        edit.addSeparator()
        self._action("drop_unfit", "&Drop edits that no longer fit", self.drop_unfit_edits, edit)
        view = bar.addMenu("&View")
        self._action("prev_frame", "&Previous frame", lambda: self.editor.timeline.step(-1), view)
        self._action("next_frame", "&Next frame", lambda: self.editor.timeline.step(1), view)
        self._action("play", "Play / &pause", lambda: self.editor.timeline.toggle_play(), view)
        self._action("zoom_in", "Zoom &in", lambda: self.editor.zoom(1.25), view)
        self._action("zoom_out", "Zoom &out", lambda: self.editor.zoom(0.8), view)
        self._action("fit", "&Fit", lambda: self.editor.fit_views(), view)
        self._action("next_problem", "Next p&roblem", lambda: self.step_problem(1), view)
        self._action("prev_problem", "Previous probl&em", lambda: self.step_problem(-1), view)
        self._action("next_unit", "Next &unit", lambda: self._step_unit(1), view)
        self._action("prev_unit", "Previous u&nit", lambda: self._step_unit(-1), view)
        build = bar.addMenu("&Build")
        self._action("calibrate", "&Calibrate the cameras", self.calibrate, build)
        self._action("take", "&Label, track and triangulate the selected take", self.process_take, build)
        self._action("build", "&Build the whole database", self.build_database, build)
        self._action("export_csv", "Export &CSV tables of the database", lambda: self.export_tables("csv"), build)
        self._action("export_c3d", "Export C&3D files of the database", lambda: self.export_tables("c3d"), build)
        self._action("cancel", "Ca&ncel the running step", self.runner.cancel, build)
        help_menu = bar.addMenu("&Help")
        self._action("shortcuts", "&Keyboard shortcuts", self.show_shortcuts, help_menu)

    def show_error(self, message: str) -> None:
        self.errors.append(message)
        self.banner.show_error(message)

    def show_shortcuts(self) -> ShortcutsDialog:
        dialog = ShortcutsDialog(self)
        dialog.show()
        return dialog

    def select_tab(self, name: str) -> None:
        if name not in TAB_NAMES:
            raise InputError(f"unknown tab {name!r}: use one of {', '.join(TAB_NAMES)}")
        mocap = self.session is not None and self.session.is_mocap
        self.tabs.setCurrentIndex(0 if mocap and name == "3d" else TAB_NAMES.index(name))

    @property
    def editor(self):
        """The tab the Edit and View menus act on: the Tracks tab, or on a mocap capture the
        :class:`MocapTab` that stands in its place."""
        return self.mocap if self.session is not None and self.session.is_mocap else self.tracks

    def _show_editor(self, mocap: bool) -> None:
        """Put the Tracks tab (video) or the MocapTab (mocap) first; the 3D tab only for video."""
        shown, other = (self.mocap, self.tracks) if mocap else (self.tracks, self.mocap)
        if self.tabs.widget(0) is not shown:
            current = self.tabs.currentIndex()
            self.tabs.removeTab(0)
            self.tabs.insertTab(0, shown, "Tracks (3D)" if mocap else "Tracks")
            self.tabs.setCurrentIndex(0 if mocap and current == 1 else current)  # the 3D tab is the first
        other.set_session(None)
        self.tabs.setTabVisible(1, not mocap)
        for name in ("calibrate", "take"):  # no cameras to calibrate, nothing to track
            self.actions[name].setEnabled(not mocap)

    # -- capture and units ------------------------------------------------------------------------
    def _ask_open(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Open a capture folder (the one with capture.toml)")
        if path:
            self.open_capture(path)

    def open_capture(self, path: str | Path) -> bool:
        try:
            session = CaptureSession.open(path, self.work_dir, tracker=self.tracker)
        except InputError as exc:
            self.show_error(str(exc))
            return False
        self.session = session
        self.statuses_read = False
        self._show_editor(session.is_mocap)
        self.setWindowTitle(f"Viseme Workbench - {session.capture.speaker} - {session.root}")
        kinds = {n: t.kind for n, t in session.takes.items()}
        self.units.set_takes(list(session.takes), kinds)
        self.grouping.set_capture(session.capture)
        self.export.set_capture(session, self.grouping)
        self.preview.set_capture(session)
        if session.takes:
            self.units.select(next(iter(session.takes)))
        if session.work_note:  # not an error for a capture never built: said where it looked
            self.statusBar().showMessage(session.work_note, 60000)
            self.units.filter.setToolTip(session.work_note)
        QTimer.singleShot(STATUS_DELAY_MS, self.refresh_statuses)  # after the first unit is on screen
        return True

    def refresh_statuses(self) -> None:
        """Read every take's status in the background and fill the unit list as they arrive."""
        session = self.session
        if session is None or self.status_runner.busy:
            return

        def job(progress):
            names = list(session.takes)
            out = {}
            session.triage(refresh=True)  # every take at once: what is systematic is told apart
            for i, name in enumerate(names):
                progress("reading unit status", i, len(names))
                out[name] = session.status(name)
            return out

        def done(statuses):
            self.statuses_read = True
            for name, status in statuses.items():
                self.units.set_status(name, status)
            self.export.set_statuses(statuses)
            self.problems.set_triage(session.triage(), session.work_note)
            unit = session.current
            if unit is not None and not session.is_mocap and unit.has_tracks and session.triage() is not None:
                unit.hidden = session.triage().hidden_mask(unit.camera_names, unit.marker_names)
                self.tracks._refresh_codes()

        self.status_runner.run("status", job, done)

    def _status_failed(self, label: str, message: str) -> None:
        self.statuses_read = True
        self.show_error(f"reading the units' status: {message}")

    def select_unit(self, name: str) -> None:
        if self.session is None:
            return
        if self.runner.busy and self.runner.label and self.runner.label.startswith("re-track"):
            self.show_error("wait for the re-track to finish before switching units")
            return
        try:
            unit = self.session.select(name)
        except InputError as exc:
            self.show_error(str(exc))
            self.editor.set_session(None)
            return
        self.editor.set_session(unit)
        self._update_3d()
        if unit.journal_problems:
            self.show_error(unit.journal_message())

    def _update_3d(self) -> None:
        unit = self.session.current if self.session else None
        if unit is None or self.tabs.currentWidget() is not self.view3d or self.session.is_mocap:
            return
        f = self.tracks.frame
        self.view3d.show_points(unit.xyz_mm[f], unit.reproj_err_px[f], unit.capture.layout,
                                f"{unit.name} frame {f}:", neutral_mm=unit.neutral_mm,
                                err_range_px=ERR_RANGE_PX * unit.pixel_scale,
                                trajectory_mm=unit.xyz_mm[:, k] if (k := self.tracks.marker) >= 0 else None)

    # -- screenshots and closing ------------------------------------------------------------------
    def _ask_screenshot(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save a screenshot", "workbench.png", "PNG (*.png)")
        if path:
            self.grab().save(path)

    def closeEvent(self, event) -> None:
        self.runner.cancel()
        self.runner.wait(10000)
        self.status_runner.wait(10000)
        self.tracks.timeline.pause()
        self.tracks.set_session(None)
        self.mocap.timeline.pause()
        self.mocap.set_session(None)
        self.preview.shutdown()
        self.view3d.close_renderer()
        self.mocap.close_renderer()
        super().closeEvent(event)


def run_app(capture: str | Path | None = None, work_dir: str | Path | None = None) -> int:
    """Show the window and run the Qt event loop until it closes; returns the exit status."""
    import sys

    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication(sys.argv[:1])
    window = MainWindow(capture, work_dir=work_dir)
    window.show()
    return int(app.exec())
