"""The one progress mechanism.

A long step takes a ``progress`` callable ``progress(stage, done, total)`` and
calls it as work completes: ``stage`` is a short human label ("tracking ba"),
``done`` and ``total`` count items (frames, units).  ``total`` may be 0 when
unknown.  The callable may raise :class:`db.errors.Cancelled` to stop the step.

The CLI passes a tqdm-backed reporter (``workbench/progress_cli.py``), the GUI
passes one that emits a Qt signal and checks a cancel flag, tests pass
:func:`silent` or a list-recording lambda.
"""

from __future__ import annotations

from typing import Protocol

#: A loop over frames (or board views) reports its progress every this many items.
PROGRESS_EVERY = 10


class Progress(Protocol):
    def __call__(self, stage: str, done: int, total: int) -> None: ...


def silent(stage: str, done: int, total: int) -> None:
    """A progress reporter that reports nothing."""


def scaled(progress: Progress, offset: int, span: int, total: int) -> Progress:
    """A reporter for a sub-step: maps the sub-step's ``done/its_total`` onto
    ``offset .. offset+span`` of an outer ``total``."""

    def report(stage: str, done: int, sub_total: int) -> None:
        frac = done / sub_total if sub_total else 0.0
        progress(stage, offset + int(round(frac * span)), total)

    return report
