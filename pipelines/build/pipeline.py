"""``workbench build``: every step, capture folder to viseme database.

Read top to bottom, :func:`run_build` is the whole pipeline for one capture:

1. :func:`plan_build`: :func:`pipelines.capture.folder.open_capture` and
   :func:`pipelines.capture.folder.check_views` (fail fast on a bad capture, before minutes of work),
   the viseme grouping, and the height the marker steps work at
   (:func:`pipelines.detection.marker_size.marker_sizing`: markers far larger than the marker steps
   are tuned for, as in HD video, :mod:`pipelines.detection.working_scale`);
2. :func:`calibrate_capture` (ChArUco videos -> cameras, ``calibration.json``);
3. one :class:`~pipelines.build.take_steps.TakeJob` per take, run by the workers (local processes,
   or a Dask cluster with ``BuildSettings.scheduler``: :mod:`pipelines.runtime.parallel`):
   :func:`~pipelines.build.take_steps.first_pass` (every take's first frame named from the
   layout's approximate shape);
4. :func:`build_template`: the speaker's measured neutral face (canonical head frame) from every
   unit's pass-1 first frame (a draft), every unit named again from it
   (:func:`~pipelines.build.take_steps.draft_pass`), and the face measured again on those
   (``speaker_template.json``);
5. :func:`~pipelines.build.take_steps.full_take` per take: pass 2 from that template, tracking,
   triangulation;
6. :func:`speaker_neutral` (the speaker's neutral face again, from every unit's triangulated first
   frame) and :func:`normalize_take` (head motion removed, per frame);
7. :func:`pipelines.build.assemble.assemble_database` and ``write_database`` (temp file + rename).

Each step stores its result with a fingerprint in the working folder and is skipped when up to
date, so a re-run after an operator's edit redoes only the triangulation, normalization and export
of the edited take.  :func:`build_take` is the same per-take sequence for one take (the GUI's step).
"""

from __future__ import annotations

import json
import warnings as _warnings
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from db.errors import InputError
from db.layout import Layout
from db.progress import Progress, silent
from db.visemes import Grouping, default_grouping, read_grouping_csv
from db.writer import write_database
from pipelines.build.assemble import BuiltTakes, assemble_database
from pipelines.build.report import BuildReport, TakeReport
from pipelines.build.take_steps import (
    TakeJob,
    TrackerSettings,
    decided_in_journal,
    draft_pass,
    first_pass,
    full_take,
    journal_problems,
    load_labels,
    template_path,
)
from pipelines.build.work_files import StoredNormalized, StoredPoints, StoredTracks, TakeFiles
from pipelines.calibration.charuco import BoardSpec, calibrate_from_videos
from pipelines.calibration.model_names import DEFAULT_MODEL, model_from_capture
from pipelines.capture.folder import Capture, Take, check_views, open_capture
from pipelines.capture.workspace import Workspace, fingerprint
from pipelines.detection.marker_size import MarkerSizing, marker_sizing
from pipelines.geometry.cameras import CameraSet
from pipelines.geometry.normalization import canonical_from_neutral, remove_head_motion
from pipelines.labeling import name_doubt_share, speaker_template
from pipelines.labeling.flags import LabelFlag
from pipelines.runtime import cv_threads
from pipelines.runtime.parallel import run_jobs

#: The operator's phone-to-viseme grouping inside a capture folder (written by the GUI's editor).
GROUPING_FILE = "grouping.csv"
STEPS = ("calibrate", "label", "template", "relabel", "track", "triangulate", "normalize", "export")


@dataclass(frozen=True)
class BuildSettings:
    """How to build.  ``work_height_px``: the height, lines, detection, labeling and tracking see the
    frames at (:mod:`pipelines.detection.working_scale`); None = chosen from the markers' size
    (:func:`pipelines.detection.marker_size.marker_sizing`), 0 = as recorded.  ``jobs``: local
    worker processes; ``scheduler``: a Dask scheduler's address (``tcp://HOST:PORT``) whose workers
    run the take jobs instead (:mod:`pipelines.runtime.parallel`)."""

    tracker: TrackerSettings = field(default_factory=TrackerSettings)
    scale_normalization: str = "none"
    jobs: int = 1
    work_height_px: int | None = None
    scheduler: str | None = None


@dataclass
class BuildPlan:
    """One capture's build once its folder is checked: the takes (units in name order, then the
    sentences), the grouping, the working folder and the working height."""

    capture: Capture
    workspace: Workspace
    units: list[Take]
    grouping: Grouping
    settings: BuildSettings
    work_height_px: int | None
    notes: list[str] = field(default_factory=list)

    @property
    def takes(self) -> list[Take]:
        return self.units + list(self.capture.sentences.values())

    def jobs(self, takes: list[Take], cameras: CameraSet, calib_fp: str) -> list[TakeJob]:
        return [TakeJob(t, self.capture.layout, cameras, self.workspace.root, calib_fp, self.work_height_px,
                        self.settings.tracker) for t in takes]


def plan_build(capture_root: str | Path, work_dir: str | Path | None = None, settings: BuildSettings | None = None,
               units: list[str] | None = None, grouping_csv: str | Path | None = None,
               progress: Progress = silent) -> BuildPlan:
    """Open and check a capture (every video probed, before minutes of work) and choose the
    grouping (the operator's ``grouping.csv`` when the capture has one) and the working height."""
    settings = settings or BuildSettings()
    capture = open_capture(capture_root)
    if capture.source == "mocap":
        raise InputError(f"{capture.root} is a mocap capture: it has no videos to check; build it with workbench build")
    unknown = sorted(set(units or []) - set(capture.units))
    if unknown:
        raise InputError(f"unit(s) {', '.join(unknown)} not in {capture.root}/units: "
                         f"choose from {', '.join(capture.units)}")
    unit_takes = [capture.units[u] for u in (units or sorted(capture.units))]
    takes = unit_takes + list(capture.sentences.values())
    for i, take in enumerate([capture.calibration, *takes]):
        progress("checking videos", i, len(takes) + 1)
        check_views(take, capture.fps)
    progress("checking videos", len(takes) + 1, len(takes) + 1)
    grouping = capture_grouping(capture, grouping_csv)
    sizing = capture_sizing(capture, settings.work_height_px)
    return BuildPlan(capture, Workspace.for_capture(capture.root, work_dir), unit_takes, grouping, settings,
                     sizing.work_height_px, [sizing.note] if sizing.note is not None else [])


def capture_grouping(capture: Capture, grouping_csv: str | Path | None = None) -> Grouping:
    """The grouping a build uses: ``grouping_csv``, else the operator's ``grouping.csv`` in the
    capture (saved by the GUI editor), else the built-in default."""
    if grouping_csv is None and (capture.root / GROUPING_FILE).is_file():
        grouping_csv = capture.root / GROUPING_FILE
    return read_grouping_csv(grouping_csv) if grouping_csv else default_grouping()


def calibrate_capture(capture: Capture, ws: Workspace, progress: Progress = silent,
                      jobs: int = 1) -> tuple[CameraSet, str]:
    """Cameras from the ChArUco calibration videos (``work/calibration.json``) in the lens model of
    capture.toml's ``[calibration] model``; ``jobs`` processes search the videos and refine the
    corners (the same cameras).  The file also keeps the report line saying which lens model and
    why (:func:`lens_model_note`)."""
    videos = capture.calibration.videos
    model = model_from_capture(capture.settings, str(capture.root / "capture.toml"))
    settings = {"step": "calibrate", "board": capture.board}
    if model != DEFAULT_MODEL:  # the default keeps the fingerprint, and the calibration, of earlier builds
        settings["model"] = model
    fp = fingerprint(list(videos.values()), settings)
    path = ws.calibration_path
    fresh = not ws.up_to_date(path, fp)
    note = ""
    if fresh:
        result = calibrate_from_videos(videos, BoardSpec.from_capture(capture.board), model=model, progress=progress,
                                       jobs=jobs)
        cameras, note = result.camera_set, result.model_note
    else:
        cameras = CameraSet.from_json(path.read_text(encoding="utf-8"), str(path))
    _check_finite(cameras)
    if fresh:
        ws.save_json(path, fp, {**json.loads(cameras.to_json()), "lens_model_note": note})
    return cameras, fp


def lens_model_note(ws: Workspace) -> str:
    """The report line of the last calibration (which lens model and why), "" when it has none."""
    try:
        doc = json.loads(ws.calibration_path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return ""
    return str(doc.get("lens_model_note", "")) if isinstance(doc, dict) else ""


def _check_finite(cameras: CameraSet) -> None:
    for cam in cameras:
        if not all(np.isfinite(a).all() for a in (cam.K, cam.dist, cam.R, cam.t_mm)):
            raise InputError(f"the calibration of camera {cam.name} is NaN: delete work/calibration.json and record "
                             "the board video again, moving the board slowly through the space the cameras share")


def _canonical_firsts(first_world_mm: list[np.ndarray], layout: Layout) -> list[np.ndarray]:
    """First frames (world, (K, 3)) with three rigid markers measured, in the canonical head frame."""
    out = []
    for xyz in first_world_mm:
        if np.isfinite(xyz[layout.rigid_mask]).all(axis=1).sum() < 3:
            continue
        R, t = canonical_from_neutral(xyz, layout)
        out.append(xyz @ R.T + t)
    return out


def build_template(ws: Workspace, units: list[Take], layout: Layout, draft: bool = False) -> str:
    """The speaker's measured neutral template (:func:`pipelines.labeling.speaker_template`): with
    ``draft``, from every unit's pass-1 first frame (``work/speaker_template_draft.json``); else from
    their pass 2 from the draft (``work/speaker_template.json``, what the final pass 2 uses).  Its
    fingerprint is its content, so pass 2 reruns only when the template moved.  With no unit usable
    the template file is removed (pass 1's labels stand)."""
    stage = "labels_pass1" if draft else "labels_draft"
    path = template_path(ws, draft)
    firsts = _canonical_firsts([load_labels(ws, t, stage=stage).labels.xyz_mm for t in units], layout)
    if not firsts:
        path.unlink(missing_ok=True)
        return ""
    template, measured = speaker_template(firsts, layout)
    # how often pass 1 doubted each name: the template carries those names (both templates, the
    # draft's pass 2 having agreed with them), so pass 2 cannot settle them; a name the template left
    # unmeasured though it was measured (it came out on another marker's disc) is doubted in every unit
    doubt = np.round(name_doubt_share([load_labels(ws, t, stage="labels_pass1").labels for t in units], layout), 3)
    seen = np.isfinite(np.stack(firsts)).all(axis=-1).any(axis=0)
    doubt[seen & ~measured] = 1.0
    fp = fingerprint([], {"step": "template", "mm": np.round(template, 3).tolist(), "measured": measured.tolist(),
                          "doubt_share": doubt.tolist()})
    if not ws.up_to_date(path, fp):
        ws.save_json(path, fp, {"marker_names": layout.names, "template_mm": template.tolist(),
                                "measured": measured.tolist(), "doubt_share": doubt.tolist(),
                                "units": [t.name for t in units]})
    return fp


def speaker_neutral(ws: Workspace, units: list[Take], layout: Layout) -> tuple[np.ndarray, list[str]]:
    """The speaker's neutral face (K, 3), canonical head frame, mm: every unit starts on it, so
    each unit's first frame is brought into the canonical frame (rigid fit of its rigid markers
    to the layout) and the per-marker median taken.  A marker never measured in any first frame
    falls back to the layout's approximate position, with a warning naming it."""
    firsts = _canonical_firsts([StoredPoints.load(ws, TakeFiles.of(ws, t).points).xyz_mm[0] for t in units], layout)
    warnings = []
    if not firsts:
        raise InputError("no unit has three rigid markers measured in its first frame: check the labels of the "
                         "forehead, nose-bridge and temple markers in workbench gui")
    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN markers are handled just below
        neutral = np.nanmedian(np.stack(firsts), axis=0)
    missing = ~np.isfinite(neutral).all(axis=1)
    for k in np.flatnonzero(missing):
        warnings.append(f"marker {layout.names[k]} was never measured on the neutral face; the database uses "
                        "the layout's approximate position for it: check its label")
    neutral[missing] = layout.neutral_mm[missing]
    return neutral, warnings


def normalize_take(ws: Workspace, take: Take, layout: Layout, neutral_mm: np.ndarray, points_fp: str,
                   scale: str = "none") -> str:
    """Remove head motion: per frame rigid fit of the rigid markers to the speaker's neutral face."""
    files = TakeFiles.of(ws, take)
    fp = fingerprint([], {"step": "normalize", "scale": scale, "neutral": np.round(neutral_mm, 4).tolist()},
                     [points_fp])
    if ws.up_to_date(files.normalized, fp):
        return fp
    result = remove_head_motion(StoredPoints.load(ws, files.points).xyz_mm, layout, neutral_mm)
    StoredNormalized(result.xyz_mm, result.head_R, result.head_t_mm, result.rigid_residual_mm).save(
        ws, files.normalized, fp)
    return fp


def run_take_jobs(step, jobs: list[TakeJob], settings: BuildSettings, stage: str,
                  progress: Progress = silent) -> dict[str, str]:
    """``step(job, progress)`` for every take job, in ``settings.jobs`` local processes or on the
    Dask cluster at ``settings.scheduler`` (:func:`pipelines.runtime.parallel.run_jobs`); returns
    each take's fingerprint by ``kind:name``.  Local workers are forked with OpenCV single-threaded
    (one worker per core; a forked worker cannot change the count itself: :mod:`pipelines.runtime.cv_threads`)."""
    local = settings.scheduler is None and settings.jobs > 1
    with cv_threads.single_threaded() if local else nullcontext():
        fps = run_jobs(step, [(job,) for job in jobs], settings.jobs, stage, progress, pass_progress=True,
                       scheduler=settings.scheduler)
    return {job.take.kind + ":" + job.take.name: fp for job, fp in zip(jobs, fps)}


def run_build(capture_root: str | Path, out_db: str | Path, work_dir: str | Path | None = None,
              settings: BuildSettings | None = None, units: list[str] | None = None,
              grouping_csv: str | Path | None = None, progress: Progress = silent) -> BuildReport:
    """Build the viseme database of a capture.  See the module docstring for the steps; a mocap
    capture (CONTRACT.md section 1b) takes :func:`pipelines.build.mocap.run_mocap_build` instead."""
    capture = open_capture(capture_root)
    if capture.source == "mocap":
        from pipelines.build.mocap import run_mocap_build

        return run_mocap_build(capture, out_db, work_dir, settings or BuildSettings(), units, grouping_csv, progress)
    plan = plan_build(capture_root, work_dir, settings, units, grouping_csv, progress)
    capture, ws, settings = plan.capture, plan.workspace, plan.settings
    ws.record_location(capture.root)  # so `workbench gui CAPTURE` finds a --work folder elsewhere
    cameras, calib_fp = calibrate_capture(capture, ws, progress, settings.jobs)
    all_jobs = plan.jobs(plan.takes, cameras, calib_fp)
    unit_jobs = all_jobs[:len(plan.units)]
    run_take_jobs(first_pass, all_jobs, settings, "labeling takes", progress)
    build_template(ws, plan.units, capture.layout, draft=True)
    run_take_jobs(draft_pass, unit_jobs, settings, "measuring the speaker's face", progress)
    build_template(ws, plan.units, capture.layout)
    points_fps = run_take_jobs(full_take, all_jobs, settings, "building takes", progress)
    neutral, warnings = speaker_neutral(ws, plan.units, capture.layout)
    for i, take in enumerate(plan.takes):
        progress("normalizing", i, len(plan.takes))
        normalize_take(ws, take, capture.layout, neutral, points_fps[take.kind + ":" + take.name],
                       settings.scale_normalization)
    progress("normalizing", len(plan.takes), len(plan.takes))

    takes = BuiltTakes(plan.units, list(capture.sentences.values()), neutral)
    database, db_warnings = assemble_database(capture, ws, cameras, takes, plan.grouping, settings)
    progress("writing database", 0, 1)
    write_database(database, out_db)
    progress("writing database", 1, 1)
    return BuildReport(
        database=str(out_db),
        camera_rms_px=dict(cameras.rms_px),
        takes=[take_report(ws, t) for t in plan.takes],
        warnings=warnings + db_warnings,
        missing_visemes=database.missing_units(),
        notes=plan.notes + [n for n in (lens_model_note(ws),) if n],
    )


def build_take(capture_root: str | Path, name: str, work_dir: str | Path | None = None,
               settings: BuildSettings | None = None, progress: Progress = silent) -> str:
    """The build's own steps for one take (the GUI's "label, track and triangulate"): its views
    checked, the cameras calibrated (or up to date), then :func:`~pipelines.build.take_steps.full_take`
    at the build's working height; the operator's edits are replayed before triangulation.
    Returns the points' fingerprint."""
    settings = settings or BuildSettings()
    capture = open_capture(capture_root)
    if capture.source == "mocap":
        raise InputError(f"{capture.root} is a mocap capture: its takes hold 3D markers already, there is nothing "
                         "to label or track; build it with workbench build")
    take = capture.units.get(name) or capture.sentences.get(name)
    if take is None:
        raise InputError(f"{capture.root} has no unit or sentence {name!r}")
    check_views(take, capture.fps)
    ws = Workspace.for_capture(capture.root, work_dir)
    ws.record_location(capture.root)
    cameras, calib_fp = calibrate_capture(capture, ws, progress, settings.jobs)
    job = TakeJob(take, capture.layout, cameras, ws.root, calib_fp,
                  capture_sizing(capture, settings.work_height_px).work_height_px, settings.tracker)
    return full_take(job, progress)


def capture_sizing(capture: Capture, work_height_px: int | None = None) -> MarkerSizing:
    """The working height of a capture's marker steps: the operator's (``work_height_px``; 0 = as
    recorded), or the one the markers of its first unit (by name; else its first sentence) call for
    (:func:`pipelines.detection.marker_size.marker_sizing`): the same take whatever ``--units`` picks, so every
    build of a capture, and the GUI's steps, work at the same height."""
    if work_height_px is not None:
        if work_height_px == 0:
            return MarkerSizing()
        return MarkerSizing(int(work_height_px), f"detection, labeling and tracking ran on the frames shrunk to "
                                                 f"{int(work_height_px)} lines, as asked (--work-height)")
    takes = [capture.units[u] for u in sorted(capture.units)] + list(capture.sentences.values())
    return marker_sizing(takes[0]) if takes else MarkerSizing()


def take_report(ws: Workspace, take: Take) -> TakeReport:
    files = TakeFiles.of(ws, take)
    points = StoredPoints.load(ws, files.points)
    resid = StoredNormalized.load(ws, files.normalized).rigid_residual_mm
    stored = load_labels(ws, take)
    tracks = StoredTracks.load(ws, files.tracks) if files.tracks.exists() else None
    measured = np.isfinite(points.xyz_mm[..., 0])
    if tracks is not None:
        measured[tracks.decoded_everywhere():] = False  # a frame a view lacks never counts
    err = points.reproj_err_px[measured]
    decided = decided_in_journal(ws, take, tracks)  # the operator answered these "confirm" flags
    flagged = [f for f in stored.labels.flagged if not (f.outcome == "confirm" and f.marker in decided)]
    named = {f.marker for f in flagged}
    flagged += [LabelFlag(stored.marker_names[k], "never_measured", "never_measured")
                for k in np.flatnonzero(~measured.any(axis=0)) if stored.marker_names[k] not in named]
    return TakeReport(
        kind=take.kind, name=take.name, frames=int(measured.shape[0]),
        tracked_fraction=float(measured.mean()),
        reprojection_rms_px=float(np.sqrt(np.mean(err ** 2))) if err.size else float("nan"),
        rigid_residual_mm=float(np.nanmedian(resid)) if np.isfinite(resid).any() else float("nan"),
        flagged=flagged,
        problems=(tracks.decode_problems() if tracks is not None else []) + journal_problems(ws, take, tracks),
    )
