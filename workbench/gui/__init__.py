"""The operator's workbench GUI (PySide6).  The only package that imports Qt.

``app.py`` (MainWindow: menus, the unit list, the tabs), ``tracks_tab.py`` + ``video_view.py`` +
``timeline.py`` (three synchronized views, the timeline, fixing tracks), ``view3d.py``,
``grouping_editor.py``, ``export_tab.py``, ``preview_tab.py``, ``worker.py`` (background steps with
progress and Cancel), ``undo.py`` (QUndoCommand adapters over :mod:`workbench.session`),
``screenshot.py`` (headless window grabs), ``help.py`` (keyboard shortcuts).  The model is in
:mod:`workbench.session`, which has no Qt.
"""
