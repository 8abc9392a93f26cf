"""One take opened for fixing: tracks, points, undo history, observers (no Qt).

:class:`UnitSession` loads the tracker's output (``work/units/<name>/tracks.npz``), replays the
operator's journal (``edits.jsonl``, :class:`pipelines.capture.edits.EditLog`) on top, and loads the
triangulated points (``points.npz``) and the cameras (``calibration.json``) when the build has made
them.  Every edit goes through :meth:`UnitSession.push_edit` / :meth:`undo_edit` /
:meth:`redo_edit`, which journal first (fsynced, so a crash loses nothing), then change the arrays,
re-triangulate the touched frames and tell the subscribers (plain callables: the model never knows a
widget).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from db.errors import InputError
from pipelines.build.take_steps import pixel_scale, template_path
from pipelines.build.work_files import StoredLabels, StoredPoints, StoredTracks, TakeFiles
from pipelines.capture.edits import OPERATOR_CONFIDENCE, Edit, EditLog, TrackSet, decided_names
from pipelines.capture.folder import Capture, Take, open_capture
from pipelines.capture.journal import JournalProblem
from pipelines.capture.video import probe_video
from pipelines.capture.workspace import Workspace
from pipelines.geometry.cameras import CameraSet
from pipelines.geometry.facing import layout_neighbours, triangulate_facing
from pipelines.geometry.triangulation import OUTLIER_PX
from pipelines.labeling.flags import LabelFlag
from workbench.session.history import EditHistory

#: Undo depth kept in memory (napari-style bounded history); the journal itself keeps everything.
MAX_HISTORY = 500
#: Below this confidence a tracked position is drawn as doubtful and shown on the timeline strip.
LOW_CONFIDENCE = 0.6
#: Timeline strip codes (:meth:`UnitSession.strip_codes`); HIDDEN: not seen in a view that never sees
#: the marker by the layout (greyed: not a problem).
STRIP_OK, STRIP_LOW, STRIP_NAN, STRIP_EDITED, STRIP_HIDDEN = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class SessionEvent:
    """What changed: ``kind`` is ``"tracks"`` (an edit, undo or redo; ``points`` follow in the same
    event), ``"history"`` (undo/redo availability only) or ``"points"`` (re-triangulated).
    ``frames`` (n,) and ``markers`` (m,) are the touched indices (sorted, unique)."""

    kind: str
    frames: np.ndarray
    markers: np.ndarray
    label: str = ""


Observer = Callable[[SessionEvent], None]


def _empty_tracks(cameras: tuple[str, ...], names: tuple[str, ...], frames: int) -> TrackSet:
    c, k = len(cameras), len(names)
    return TrackSet(cameras, names, np.full((c, frames, k, 2), np.nan), np.zeros((c, frames, k)))


class UnitSession(EditHistory):
    """The editable state of one take (a unit or a sentence).

    Attributes: ``tracks`` (:class:`TrackSet`: ``uv_px (C, F, K, 2)``, ``confidence (C, F, K)``,
    ``edited (C, F, K)``), ``xyz_mm (F, K, 3)`` world (NaN = not triangulated), ``reproj_err_px
    (F, K)``, ``used (C, F, K)``, ``flagged`` (:class:`~pipelines.labeling.flags.LabelFlag` list), ``cameras``
    (``pipelines.geometry.cameras.CameraSet`` or None before calibration).  ``has_tracks`` is False for a take
    the build has not tracked yet: its videos can be watched but not edited.
    """

    def __init__(self, capture: Capture, workspace: Workspace, take: Take, *, tracker=None,
                 max_history: int = MAX_HISTORY):
        self.capture, self.workspace, self.take = capture, workspace, take
        self.tracker = tracker
        self.max_history = max_history
        self.files = TakeFiles.of(workspace, take)
        self.folder = self.files.dir
        self.log = EditLog(self.files.edits)
        self._observers: list[Observer] = []
        self._done: list[Edit] = []
        self._undone: list[Edit] = []
        #: (C, K) markers hidden by design in each view (the capture's triage sets it; see strip_codes)
        self.hidden = np.zeros((len(capture.cameras), len(capture.layout.names)), dtype=bool)
        self.cameras = self._load_cameras()
        self._load_tracks()
        self._load_points()
        self._load_labels()

    # -- loading ----------------------------------------------------------------------------------
    @classmethod
    def open(cls, capture_root: str | Path, take_name: str, work_dir: str | Path | None = None,
             **kwargs) -> UnitSession:
        """Open take ``take_name`` (a unit, else a sentence) of the capture at ``capture_root``."""
        capture = open_capture(capture_root)
        take = capture.units.get(take_name) or capture.sentences.get(take_name)
        if take is None:
            raise InputError(f"the capture has no unit or sentence {take_name!r}: pick one of "
                             f"{', '.join(list(capture.units)[:8])}")
        return cls(capture, Workspace.for_capture(capture.root, work_dir), take, **kwargs)

    @property
    def neutral_mm(self) -> np.ndarray:
        """(K, 3) the speaker's measured neutral face (canonical head frame) from the last build's
        labeling, else the layout's approximate one."""
        path = template_path(self.workspace)
        if path.exists():
            try:
                return np.array(self.workspace.load_json(path)["template_mm"], dtype=float)
            except (InputError, KeyError, ValueError):
                pass
        return self.capture.layout.neutral_mm

    def _load_cameras(self):
        path = self.workspace.calibration_path
        if not path.exists():
            return None
        return CameraSet.load(path)

    def _load_tracks(self) -> None:
        path = self.files.tracks
        names = tuple(self.capture.layout.names)
        cams = tuple(self.capture.cameras)
        self.has_tracks = path.exists()
        self.journal_problems: list[JournalProblem] = []
        self.work_height_px = None
        self._pixel_scale = None
        if not self.has_tracks:
            first = self.take.videos[cams[0]]
            frames = probe_video(first).frames if first.exists() else 0
            self.tracks = _empty_tracks(cams, names, frames)
            return
        stored = StoredTracks.load(self.workspace, path)
        self.tracks = stored.track_set()
        # the height the build tracked at (pipelines.detection.working_scale): a re-track sees the frames as it did
        self.work_height_px = stored.work_height_px
        self.tracked = self.tracks.copy()
        self.log = EditLog(self.log.path, self.tracks.cameras, self.tracks.marker_names)
        replay = self.log.replay_checked(self.tracks)
        self.journal_problems = replay.problems
        self._done, self._undone = replay.done[-self.max_history:], replay.undone[-self.max_history:]

    def _load_points(self) -> None:
        c, f, k = self.tracks.confidence.shape
        self.xyz_mm = np.full((f, k, 3), np.nan)
        self.reproj_err_px = np.full((f, k), np.nan)
        self.used = np.zeros((c, f, k), dtype=bool)
        path = self.files.points
        self.has_points = path.exists()
        if self.has_points:
            points = StoredPoints.load(self.workspace, path)
            if points.xyz_mm.shape == self.xyz_mm.shape:
                self.xyz_mm = points.xyz_mm
                self.reproj_err_px = points.reproj_err_px
                if points.used.shape == self.used.shape:
                    self.used = points.used
        if self._done and self.can_triangulate:
            # the stored points predate the journal's edits: bring the edited frames up to date
            frames = np.unique(np.concatenate([e.frame for e in self._done]))
            self._retriangulate(frames)

    def _load_labels(self) -> None:
        path = self.files.labels()
        self.flagged: list[LabelFlag] = []
        if path.exists():
            self.flagged = list(StoredLabels.load(self.workspace, path).labels.flagged)

    @property
    def to_confirm(self) -> list[LabelFlag]:
        """The "confirm" flags (a name another marker's fits almost as well) the operator has not
        answered yet by an accept or a swap in the journal (:func:`pipelines.capture.edits.decided_names`)."""
        decided = decided_names(self._done, self.marker_names)
        return [f for f in self.flagged if f.outcome == "confirm" and f.marker not in decided]

    # -- shape ------------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.take.name

    @property
    def frames(self) -> int:
        return self.tracks.frames

    @property
    def camera_names(self) -> tuple[str, ...]:
        return self.tracks.cameras

    @property
    def marker_names(self) -> tuple[str, ...]:
        return self.tracks.marker_names

    def video_path(self, cam: int | str) -> Path:
        name = self.camera_names[cam] if isinstance(cam, int) else cam
        return self.take.videos[name]

    def marker_index(self, name: str) -> int:
        try:
            return self.marker_names.index(name)
        except ValueError:
            raise InputError(f"unit {self.name} has no marker {name!r}: pick one of the layout's markers") from None

    def require_tracks(self) -> None:
        if not self.has_tracks:
            raise InputError(f"unit {self.name} is not tracked yet: run the build's Track step on it first")

    # -- history: workbench.session.history.EditHistory (push, undo, redo, observers, the journal's lines)
    def _edited_data(self) -> TrackSet:
        self.require_tracks()
        return self.tracks

    def drop_unfit_edits(self) -> int:
        """Rewrite the journal without the lines that no longer fit (atomically; the edits that fit,
        their undo and redo history are kept exactly) and load the take again.  Returns how many lines
        were dropped."""
        self.require_tracks()
        dropped = len(self.journal_problems)
        if dropped:
            self.log.drop_problems(self.tracked)
            self._load_tracks()
            self._load_points()
            self._notify(SessionEvent("tracks", np.arange(self.frames), np.arange(len(self.marker_names)),
                                      "drop edits that no longer fit"))
        return dropped

    def _changed(self, edit: Edit) -> None:
        frames = np.unique(edit.frame)
        if self.can_triangulate:
            self._retriangulate(frames)
        self._notify(SessionEvent("tracks", frames, np.unique(edit.marker), edit.label))

    # -- geometry ---------------------------------------------------------------------------------
    @property
    def can_triangulate(self) -> bool:
        return self.cameras is not None and self.has_tracks

    def _retriangulate(self, frames: np.ndarray) -> None:
        """Re-triangulate ``frames`` (n,) from the current 2D tracks as the build does
        (:func:`pipelines.geometry.facing.triangulate_facing`)."""
        if not len(frames):  # an edit of the journal that no longer fits touches nothing
            return
        # as the build does: its outlier distance (its working height), edge-on views left out
        result = triangulate_facing(self.tracks.uv_px[:, frames], self._ordered_cameras(),
                                    layout_neighbours(self.capture.layout.neutral_mm),
                                    outlier_px=OUTLIER_PX * self.pixel_scale)
        self.xyz_mm[frames] = result.xyz_mm
        self.reproj_err_px[frames] = result.reproj_err_px
        self.used[:, frames] = result.used
        self.has_points = True

    @property
    def pixel_scale(self) -> float:
        """The videos' pixels per working pixel of the build (:func:`pipelines.build.take_steps.pixel_scale`;
        1.0 as recorded): the GUI's pixel thresholds, tuned at 480 lines, are multiplied by it."""
        if self._pixel_scale is None:
            self._pixel_scale = pixel_scale(self.take, list(self.camera_names), self.work_height_px)
        return self._pixel_scale

    def _ordered_cameras(self):
        """The calibration's cameras in the order of the tracks' views."""
        if list(self.cameras.names) == list(self.camera_names):
            return self.cameras
        return type(self.cameras)(tuple(self.cameras.by_name(n) for n in self.camera_names))

    def reprojected_px(self, frame: int) -> np.ndarray:
        """(C, K, 2) the triangulated points of ``frame`` projected into every view; NaN where there is
        no point or no calibration."""
        c, k = len(self.camera_names), len(self.marker_names)
        out = np.full((c, k, 2), np.nan)
        if self.cameras is None or not 0 <= frame < self.frames:
            return out
        xyz = self.xyz_mm[frame]
        for ci, name in enumerate(self.camera_names):
            out[ci] = self.cameras.by_name(name).project(xyz)
        return out

    def strip_codes(self, cam: int | None = None) -> np.ndarray:
        """(F, K) uint8 per frame and marker, for the timeline: :data:`STRIP_OK`, :data:`STRIP_LOW`
        (confidence below :data:`LOW_CONFIDENCE`), :data:`STRIP_NAN` (not seen) or :data:`STRIP_EDITED`
        (touched by an applied edit), the last winning; :data:`STRIP_HIDDEN` where the view never sees
        the marker by the layout (:attr:`hidden`) and nobody edited it.  ``cam`` None: the worst over
        the views that can see the marker (a marker hidden by design in one view is not red for it)."""
        t = self.tracks
        views = range(len(self.camera_names)) if cam is None else [cam]
        f, k = t.confidence.shape[1:]
        nan, low, edited = (np.zeros((f, k), bool) for _ in range(3))
        hidden = np.ones((f, k), bool)
        for c in views:
            can_see = ~self.hidden[c]
            seen = np.isfinite(t.uv_px[c, ..., 0])
            nan |= ~seen & can_see
            low |= (t.confidence[c] < LOW_CONFIDENCE) & seen & can_see
            edited |= t.edited[c] > 0
            hidden &= ~can_see[None, :]
        codes = np.full((f, k), STRIP_OK, dtype=np.uint8)
        codes[low] = STRIP_LOW
        codes[nan] = STRIP_NAN
        codes[hidden] = STRIP_HIDDEN
        codes[edited] = STRIP_EDITED
        return codes

    def next_fixed_frame(self, cam: int, marker: int, frame: int, direction: int) -> int | None:
        """The nearest frame after ``frame`` (in ``direction``) where the operator placed this marker
        by hand in this view (an edit left it at ``OPERATOR_CONFIDENCE``), or None: a re-track stops
        there so it never overwrites a fix."""
        t = self.tracks
        placed = (t.edited[cam, :, marker] > 0) & (t.confidence[cam, :, marker] == OPERATOR_CONFIDENCE)
        edited = np.flatnonzero(placed)
        ahead = edited[edited > frame] if direction > 0 else edited[edited < frame][::-1]
        return int(ahead[0]) if len(ahead) else None
