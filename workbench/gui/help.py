"""Keyboard shortcuts: the one list the menus, Help > Shortcuts and docs/gui.md share."""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QDialog, QDialogButtonBox, QHeaderView, QTableWidget, QTableWidgetItem, QVBoxLayout

#: (action id, key sequence, what it does).  Action ids are the MainWindow's action names.
SHORTCUTS: tuple[tuple[str, str, str], ...] = (
    ("open", "Ctrl+O", "Open a capture folder"),
    ("build", "Ctrl+B", "Build the whole database (every step, every unit) in the background"),
    ("cancel", "Esc", "Cancel the running step"),
    ("undo", "Ctrl+Z", "Undo the last edit"),
    ("redo", "Ctrl+Shift+Z", "Redo"),
    ("prev_frame", "Left", "Previous frame"),
    ("next_frame", "Right", "Next frame"),
    ("play", "Space", "Play / pause"),
    ("fill", "F", "Fill the selected marker's gap with the picked method: spline, pattern (donor: Ctrl+click), "
                  "rigid body (3+ donors); in this view or on the 3D points (timeline range, or the gap here)"),
    ("from3d", "D", "Put the selected marker where the other views say (triangulated from them; range or this frame)"),
    ("hide", "N", "Mark the selected marker not visible (timeline range, or this frame) in the active view"),
    ("retrack_forward", "T", "Re-track the selected marker forward from this frame (stops where it rejoins a "
                             "good track, or at the next fix)"),
    ("retrack_backward", "Shift+T", "Re-track the selected marker backward from this frame"),
    ("accept", "Return", "Accept the last re-track (its changed frames are outlined on the timeline)"),
    ("next_problem", "P", "Next problem (worst first, across the takes)"),
    ("prev_problem", "Shift+P", "Previous problem"),
    ("swap", "S", "Swap the two selected markers (Ctrl+click the second) from this frame on, or in the range"),
    ("accept_name", "A", "A name to confirm (a 'confirm name' problem, shown at frame 0 with its partner): the names "
                         "are right"),
    ("swap_names", "W", "A name to confirm: swap it with its partner's over the whole take"),
    ("accept_name_all", "Shift+A", "A name to confirm: the names are right, here and in every other take that "
                                   "asks about them (each take's undo takes its own answer back)"),
    ("zoom_in", "+", "Zoom the views in"),
    ("zoom_out", "-", "Zoom the views out"),
    ("fit", "0", "Fit the views to the window"),
    ("next_unit", "Ctrl+Down", "Next unit in the list"),
    ("prev_unit", "Ctrl+Up", "Previous unit in the list"),
    ("screenshot", "Ctrl+Shift+S", "Save a screenshot of the window"),
    ("shortcuts", "F1", "This list"),
)
#: Mouse gestures, listed with the shortcuts.
MOUSE: tuple[tuple[str, str], ...] = (
    ("Click a marker", "Select it (its strip is highlighted on the timeline)"),
    ("Ctrl+click a marker", "Add a marker: the partner of Swap, the donors of a pattern or rigid-body fill"),
    ("Drag a marker", "Move it to its right place in this frame (snaps to the blob's centre; Alt: exactly there)"),
    ("Double-click empty space", "Place the selected marker there (snaps to the blob; Alt: exactly there)"),
    ("Wheel", "Zoom under the mouse"),
    ("Drag empty space / middle button", "Pan"),
    ("Click / drag on the timeline strips", "Go to a frame and marker / select a frame range"),
    ("Shift+click on the strips", "Select the range from the current frame"),
    ("Drag / wheel / right-drag on the 3D view", "Orbit / zoom / pan; hover a marker for its name"),
    ("Click / Ctrl+click a marker in the 3D view of a mocap take", "Select it / add it (swap partner, donors)"),
    ("Ctrl+click on the timeline strips", "Add that marker (swap partner, donors)"),
)


def key_of(action: str) -> str:
    for name, key, _ in SHORTCUTS:
        if name == action:
            return key
    raise KeyError(action)


def shortcuts_markdown() -> str:
    """The shortcut table as Markdown (docs/gui.md)."""
    lines = ["| Keys | Action |", "|---|---|"]
    lines += [f"| `{key}` | {text} |" for _, key, text in SHORTCUTS]
    lines += [f"| {gesture} | {text} |" for gesture, text in MOUSE]
    return "\n".join(lines)


class ShortcutsDialog(QDialog):
    """Help > Shortcuts: keys and mouse gestures in one table."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Keyboard shortcuts")
        rows = [(key, text) for _, key, text in SHORTCUTS] + list(MOUSE)
        self.table = QTableWidget(len(rows), 2)
        self.table.setHorizontalHeaderLabels(["Keys / mouse", "Action"])
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        for r, (key, text) in enumerate(rows):
            self.table.setItem(r, 0, QTableWidgetItem(key))
            self.table.setItem(r, 1, QTableWidgetItem(text))
        self.table.horizontalHeader().setSectionResizeMode(0, QHeaderView.ResizeMode.ResizeToContents)
        self.table.horizontalHeader().setStretchLastSection(True)
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Close)
        buttons.rejected.connect(self.reject)
        layout = QVBoxLayout(self)
        layout.addWidget(self.table)
        layout.addWidget(buttons)
        self.resize(640, 560)
        self.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
