"""An opened capture folder: its takes, their status, and the unit being edited (no Qt).

The status of a take is read from the build's working folder (:func:`unit_status`: "not run",
"tracked", "flagged", "fixed"); what needs a person is told from what is the capture's own by
:mod:`workbench.session.triage`, over every take at once (:meth:`CaptureSession.triage`).  The
working folder is the one given, else the one the last build recorded, else ``CAPTURE/work``
(:meth:`pipelines.capture.workspace.Workspace.locate`); :attr:`CaptureSession.work_note` says where
it looked when none has been built.

A mocap capture (``source = "mocap"``: C3D/TRC takes) opens the same way: its takes are read from
their files (:class:`workbench.session.mocap_unit.MocapUnitSession`), triaged by
:mod:`workbench.session.mocap_triage` and given :func:`mocap_status`; nothing needs building first.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from db.errors import InputError
from db.progress import Progress, silent
from pipelines.build.work_files import StoredTracks, TakeFiles
from pipelines.capture.folder import Capture, Take, open_capture
from pipelines.capture.workspace import Workspace
from workbench.session.commands import AcceptName
from workbench.session.mocap_triage import triage_mocap
from workbench.session.mocap_unit import MocapUnitSession
from workbench.session.triage import CHECK, FIX, CaptureTriage, triage_capture
from workbench.session.unit import LOW_CONFIDENCE, UnitSession

#: A take's states; "measured" is a mocap take's "tracked" (read from its file: nothing to track).
STATES = ("not run", "tracked", "measured", "flagged", "fixed", "exported")
#: How many of a take's problems the unit list shows (the problems list has them all).
SHOWN_PROBLEMS = 3
#: Progress stage of :meth:`CaptureSession.accept_name_in_takes`.
ACCEPT_STAGE = "accepting the name in the other takes"


@dataclass(frozen=True)
class UnitStatus:
    """``state``: one of :data:`STATES`; ``problems``: what needs a person, the worst first, one short
    line each; ``notes``: how many findings need nobody (low confidence, a marker hidden at an end)."""

    state: str
    problems: list[str] = field(default_factory=list)
    notes: int = 0


def unit_status(capture: Capture, workspace: Workspace, take: Take, triage: CaptureTriage | None = None) -> UnitStatus:
    """The take's status from its files in the working folder and its problems in ``triage`` (the
    capture's, :func:`workbench.session.triage.triage_capture`; None: this take triaged alone, so
    nothing is told apart as systematic).  Flagged only for what needs a person."""
    files = TakeFiles.of(workspace, take)
    if not files.tracks.exists():
        return UnitStatus("not run", ["not tracked yet"])
    try:
        StoredTracks.load(workspace, files.tracks)
    except InputError as exc:
        return UnitStatus("not run", [str(exc)])
    if triage is None or take.name not in triage.problems:
        triage = triage_capture(capture, workspace, {take.name: take})
    found = triage.problems.get(take.name, [])
    needs = [p for p in found if p.severity >= CHECK]
    lines = [_line(p) for p in needs[:SHOWN_PROBLEMS]]
    if len(needs) > SHOWN_PROBLEMS:
        lines.append(f"... {len(needs) - SHOWN_PROBLEMS} more (Problems list)")
    notes = len(found) - len(needs)
    if files.edits.exists() and files.edits.stat().st_size > 0:
        unfit = any(p.severity >= FIX and "edits.jsonl" in p.text for p in found)
        decode = any(".mp4 decodes" in p.text for p in found)
        return UnitStatus("flagged" if unfit or decode else "fixed", lines, notes)
    return UnitStatus("flagged" if needs else "tracked", lines, notes)


def _line(p) -> str:
    where = f" ({p.camera})" if p.camera else ""
    return f"{p.marker}{where}: {p.text}" if p.marker else p.text


def mocap_status(workspace: Workspace, take: Take, triage: CaptureTriage) -> UnitStatus:
    """A mocap take's status: "flagged" for a problem that needs a person (a label never measured, a
    gap inside the take longer than the build fills, a journal line that no longer fits), "fixed"
    when the operator has edited it, else "measured" (read from its file: nothing to track)."""
    found = triage.problems.get(take.name, [])
    needs = [p for p in found if p.severity >= CHECK]
    lines = [_line(p) for p in needs[:SHOWN_PROBLEMS]]
    if len(needs) > SHOWN_PROBLEMS:
        lines.append(f"... {len(needs) - SHOWN_PROBLEMS} more (Problems list)")
    notes = len(found) - len(needs)
    edits = TakeFiles.of(workspace, take).edits
    if edits.exists() and edits.stat().st_size > 0 and not any(p.severity >= FIX for p in found):
        return UnitStatus("fixed", lines, notes)
    return UnitStatus("flagged" if needs else "measured", lines, notes)


class CaptureSession:
    """A capture folder opened in the workbench: ``capture``, ``workspace``, ``takes`` (units then
    sentences, by name) and the :class:`UnitSession` of the selected take (``current``)."""

    def __init__(self, capture: Capture, workspace: Workspace, tracker=None, looked: list[Path] | None = None):
        self.capture = capture
        self.workspace = workspace
        self.tracker = tracker
        self.takes: dict[str, Take] = {**capture.units, **capture.sentences}
        self.current: UnitSession | None = None
        self.looked = list(looked or [workspace.root])
        self._triage: CaptureTriage | None = None

    @classmethod
    def open(cls, root: str | Path, work_dir: str | Path | None = None, tracker=None) -> CaptureSession:
        capture = open_capture(root)
        workspace, looked = Workspace.locate(capture.root, work_dir)
        return cls(capture, workspace, tracker, looked)

    @property
    def root(self) -> Path:
        return self.capture.root

    @property
    def is_mocap(self) -> bool:
        """A mocap capture (C3D/TRC takes): 3D trajectories, no videos, nothing to track."""
        return self.capture.source == "mocap"

    @property
    def work_note(self) -> str:
        """"" when the working folder exists (or the capture is mocap: its takes need no build to be
        shown); else where the workbench looked and what to do."""
        if self.workspace.root.is_dir() or self.is_mocap:
            return ""
        places = " and ".join(str(p) for p in self.looked)
        return (f"no working folder found for {self.root} (looked in {places}): nothing is built yet, so every take "
                "shows 'not run'; run Build > Build the whole database, or open the capture with the folder the "
                "build wrote to (workbench gui CAPTURE --work FOLDER)")

    def triage(self, refresh: bool = False) -> CaptureTriage:
        """Every take triaged at once (:func:`workbench.session.triage.triage_capture`), kept until
        ``refresh``."""
        if self._triage is None or refresh:
            if self.is_mocap:
                self._triage = triage_mocap(self.capture, self.workspace, self.takes)[0]
            else:
                self._triage = triage_capture(self.capture, self.workspace, self.takes, LOW_CONFIDENCE)
        return self._triage

    def status(self, name: str) -> UnitStatus:
        """The take's status; a damaged file in its working folder makes it flagged, saying which."""
        take = self._take(name)
        if self.is_mocap:
            return mocap_status(self.workspace, take, self.triage())
        try:
            return unit_status(self.capture, self.workspace, take, self._triage)
        except InputError as exc:
            return UnitStatus("flagged", [str(exc)])

    def statuses(self, names: Iterable[str] | None = None) -> dict[str, UnitStatus]:
        """The statuses of ``names`` (every take), from a fresh triage of the capture."""
        self.triage(refresh=True)
        return {n: self.status(n) for n in (self.takes if names is None else names)}

    def _take(self, name: str) -> Take:
        try:
            return self.takes[name]
        except KeyError:
            raise InputError(f"the capture has no unit or sentence {name!r}") from None

    def select(self, name: str) -> UnitSession | MocapUnitSession:
        """Open take ``name`` for editing (replaying its journal) and make it :attr:`current`."""
        if self.is_mocap:
            self.current = MocapUnitSession(self.capture, self.workspace, self._take(name))
            return self.current
        unit = UnitSession(self.capture, self.workspace, self._take(name), tracker=self.tracker)
        if self._triage is not None and unit.has_tracks:
            unit.hidden = self._triage.hidden_mask(unit.camera_names, unit.marker_names)
        self.current = unit
        return unit

    def reload(self) -> UnitSession | None:
        """Re-read the current take from the working folder (after a build step rewrote it)."""
        return self.select(self.current.name) if self.current is not None else None

    def accept_name_in_takes(self, marker: str, skip: Iterable[str] = (), progress: Progress = silent) -> list[str]:
        """The operator's answer to a name every take asks about (the speaker's template carries a
        name pass 1 doubted in most units, so each unit flags it "confirm"): ``marker``'s name is
        right in every take that still asks to confirm it, but ``skip`` (the take answered in the
        window).  One :class:`~workbench.session.commands.AcceptName` in each take's own journal, which
        that take's undo takes back.  Returns the takes answered, in take order."""
        if self.is_mocap:
            return []
        skipped = set(skip)
        others = [name for name in self.takes if name not in skipped]
        done = []
        for i, name in enumerate(others):
            progress(ACCEPT_STAGE, i, len(others))
            unit = UnitSession(self.capture, self.workspace, self._take(name), tracker=self.tracker)
            if unit.has_tracks and marker in {f.marker for f in unit.to_confirm}:
                AcceptName(marker=unit.marker_index(marker)).do(unit)
                done.append(name)
        progress(ACCEPT_STAGE, len(others), len(others))
        self._triage = None  # the answered flags leave the problems at the next triage
        return done
