"""The Viseme Workbench application: the ``workbench`` CLI and the PySide6 GUI.

Holds no algorithm: it parses arguments, reports progress and errors, and calls
``pipelines``, ``synthesis`` and ``db``.  Qt is imported only by
``workbench.gui``.
"""

__version__ = "0.1.0"
