"""The main window's review helpers (a mixin of :class:`workbench.gui.app.MainWindow`): walking the
problems across takes and the takes of the list, the names to confirm (the pair shown at frame 0,
the next one after each answer), dropping a journal's lines that no longer fit,
saying in the status bar what Undo and Redo did, the grouping's edits on the one undo stack, and
exporting CSV and C3D files from the last built database.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QTimer

from db.c3d_io import export_units_c3d
from db.errors import InputError
from db.reader import read_database
from db.tables_export import export_csv
from workbench.gui.undo import GroupingCommand
from workbench.session.triage import CONFIRM, Problem


class ReviewActions:
    """Mixed into MainWindow: needs ``session``, ``units``, ``tracks``, ``editor``, ``problems``, ``undo_stack``,
    ``grouping``, ``export``, ``runner``, ``_run``, ``show_error``, ``statusBar``."""

    # -- problems ---------------------------------------------------------------------------------
    def step_problem(self, delta: int) -> Problem | None:
        """Go to the next (+1) or previous (-1) problem of the list, across takes, worst first."""
        problem = self.problems.step(delta)
        if problem is None:
            self.statusBar().showMessage("no problem needs a person", 8000)
        return problem

    def go_to_problem(self, problem: Problem) -> None:
        """Show ``problem``'s take, frame, marker and view."""
        if self.session is None:
            return
        if self.units.selected != problem.take:
            self.units.select(problem.take)
        unit = self.session.current
        if unit is None or unit.name != problem.take:
            return
        marker = unit.marker_names.index(problem.marker) if problem.marker in unit.marker_names else -1
        cam = unit.camera_names.index(problem.camera) if problem.camera in unit.camera_names else None
        if cam is not None:
            self.tracks.timeline.view_box.setCurrentIndex(cam + 1)
        if problem.severity == CONFIRM and marker >= 0:
            names = unit.marker_names
            self.tracks.review_name(marker, names.index(problem.partner) if problem.partner in names else -1)
            self.statusBar().showMessage(f"{problem.take}: {problem.severity_name}: {problem.text}", 15000)
            return
        self.editor.go_to(min(problem.frame, max(unit.frames - 1, 0)), marker, cam)
        self.statusBar().showMessage(f"{problem.take}: {problem.severity_name}: {problem.text}", 15000)

    def refresh_to_confirm(self) -> None:
        """Tell the problems list which names of the open take are still to confirm (after an edit,
        an undo or a redo)."""
        unit = self.session.current if self.session else None
        if unit is not None and unit.has_tracks:
            self.problems.set_to_confirm(unit.name, {f.marker for f in unit.to_confirm})

    def accept_name_in_every_take(self) -> bool:
        """``Shift+A``: the names under review are right here (as ``A``: one undo step) and in every
        other take that asks to confirm them, in the background with progress
        (:meth:`workbench.session.CaptureSession.accept_name_in_takes`: each take's own journal, which
        that take's undo takes back).  A name pass 1 doubted in most units is asked about in every unit
        (docs/labeling.md, "Confirm"); once checked, one key answers them all."""
        session = self.session
        if session is None or session.is_mocap:
            return bool(session is not None and self.editor.accept_name())
        if self.runner.busy:
            self.show_error(f"'{self.runner.label}' is still running: wait or Cancel it")
            return False
        unit = session.current
        if not self.tracks.accept_name():
            return False
        names = list(self.tracks.accepted_names)

        def job(progress):
            return sorted({take for name in names
                           for take in session.accept_name_in_takes(name, skip=[unit.name], progress=progress)})

        def done(takes: list[str]) -> None:
            text = (f"{' and '.join(names)}: accepted in {unit.name} and {len(takes)} more take(s); each take's "
                    "undo takes its own answer back")
            # after the runner's own "...: done", which follows this callback
            QTimer.singleShot(0, lambda: self.statusBar().showMessage(text, 15000))
            self.refresh_statuses()

        return self.runner.run("accepting the name in every take", job, done)

    def _name_answered(self) -> None:
        """A name was accepted or swapped: its item leaves the list and the next one is shown."""
        self.refresh_to_confirm()
        unit = self.session.current if self.session else None
        if self.problems.step_confirm(unit.name if unit else "") is None:
            self.statusBar().showMessage("no names left to confirm", 8000)

    # -- takes --------------------------------------------------------------------------------------
    def drop_unfit_edits(self) -> int:
        """Rewrite the current take's journal without the lines that no longer fit (the session
        keeps every other edit and its undo history); returns how many were dropped."""
        unit = self.session.current if self.session else None
        if unit is None:
            return 0
        try:
            dropped = unit.drop_unfit_edits()
        except InputError as exc:
            self.show_error(str(exc))
            return 0
        self.editor.set_session(unit)
        self._update_3d()
        self.banner.hide()
        self.statusBar().showMessage(f"{unit.name}: dropped {dropped} journal line(s) that no longer fit", 8000)
        self.refresh_statuses()
        return dropped

    def _step_unit(self, delta: int) -> None:
        names = self.units.visible_names()
        if not names:
            return
        current = self.units.selected
        i = names.index(current) + delta if current in names else 0
        self.units.select(names[max(0, min(i, len(names) - 1))])

    # -- one undo history ---------------------------------------------------------------------------
    def _connect_history(self) -> None:
        self._history = (self.undo_stack.index(), self.undo_stack.count())
        self.undo_stack.indexChanged.connect(self._history_moved)
        self.grouping.model.on_edit = lambda label, before: self.undo_stack.push(
            GroupingCommand(self.grouping.model, label, before))

    def _history_moved(self, index: int) -> None:
        old_index, old_count = self._history
        count = self.undo_stack.count()
        self._history = (index, count)
        self.refresh_to_confirm()
        if index < old_index and count == old_count:
            self.statusBar().showMessage(f"undone: {self.undo_stack.text(index)}", 8000)
        elif index > old_index and count == old_count:
            self.statusBar().showMessage(f"redone: {self.undo_stack.text(index - 1)}", 8000)

    # -- export -----------------------------------------------------------------------------------
    def export_tables(self, kind: str, out_dir: str | Path | None = None) -> bool:
        """Write the built database's CSV tables (``kind`` "csv") or one C3D file per unit ("c3d")
        into ``out_dir`` (default: beside the database), in the background."""
        db_path = self.export.output_path()
        if not db_path.exists():
            self.show_error(f"{db_path} is not built yet: press 'Build the database' first, then export")
            return False
        target = Path(out_dir) if out_dir else db_path.with_name(f"{db_path.stem}_{kind}")

        def job(progress):
            database = read_database(db_path)
            if kind == "csv":
                return export_csv(database, target, progress=progress)
            return export_units_c3d(database, target, progress=progress)

        return self._run(f"export {kind.upper()}", job, reload=False)
