"""``workbench build``: every step, capture folder to viseme database.

Read top to bottom, :func:`run_build` is the whole pipeline for one capture:

1. :func:`pipelines.capture.open_capture` and :func:`pipelines.capture.check_views`
   (fail fast on a bad capture, before minutes of work);
2. :func:`calibrate_capture` (ChArUco videos -> cameras, ``calibration.json``);
3. per take (units, then sentences; ``--jobs`` processes): ``label_take``,
   ``track_take``, ``triangulate_take`` (:mod:`pipelines.take_steps`);
4. :func:`speaker_neutral` (the speaker's neutral face in the canonical head
   frame, from every unit's first frame) and :func:`normalize_take`
   (head motion removed, per frame);
5. :func:`pipelines.assemble.assemble_database` and ``write_database`` (temp
   file + rename).

Each step stores its result with a fingerprint in the working folder and is
skipped when up to date, so a re-run after an operator's edit redoes only the
triangulation, normalization and export of the edited take.
"""

from __future__ import annotations

import json
import warnings as _warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from db.errors import InputError
from db.layout import Layout
from db.progress import Progress, silent
from pipelines.build_report import BuildReport, TakeReport
from pipelines.cameras import CameraSet
from pipelines.capture import Capture, Take, check_views, open_capture
from pipelines.take_steps import (
    TrackerSettings,
    label_take,
    load_labels,
    take_paths,
    track_take,
    triangulate_take,
)
from pipelines.workspace import Workspace, fingerprint

#: The operator's phone-to-viseme grouping inside a capture folder (written by the GUI's editor).
GROUPING_FILE = "grouping.csv"
STEPS = ("calibrate", "label", "track", "triangulate", "normalize", "export")


@dataclass(frozen=True)
class BuildSettings:
    tracker: TrackerSettings = field(default_factory=TrackerSettings)
    scale_normalization: str = "none"
    jobs: int = 1


def calibrate_capture(capture: Capture, ws: Workspace, progress: Progress = silent) -> tuple[CameraSet, str]:
    """Cameras from the ChArUco calibration videos (``work/calibration.json``)."""
    from pipelines.charuco import BoardSpec, calibrate_from_videos

    videos = capture.calibration.videos
    fp = fingerprint(list(videos.values()), {"step": "calibrate", "board": capture.board})
    path = ws.calibration_path
    fresh = not ws.up_to_date(path, fp)
    if fresh:
        cameras = calibrate_from_videos(videos, BoardSpec.from_capture(capture.board), progress=progress).camera_set
    else:
        cameras = CameraSet.from_json(path.read_text(encoding="utf-8"), str(path))
    _check_finite(cameras)
    if fresh:
        ws.save_json(path, fp, json.loads(cameras.to_json()))
    return cameras, fp


def _check_finite(cameras: CameraSet) -> None:
    for cam in cameras:
        if not all(np.isfinite(a).all() for a in (cam.K, cam.dist, cam.R, cam.t_mm)):
            raise InputError(f"the calibration of camera {cam.name} is NaN: delete work/calibration.json and record "
                             "the board video again, moving the board slowly through the space the cameras share")


def process_take(capture_root: str, work_root: str, kind: str, name: str, tracker: TrackerSettings,
                 calib_fp: str, progress: Progress = silent) -> str:
    """Label, track and triangulate one take (runs in a worker process).  Returns the points fingerprint."""
    capture = open_capture(capture_root)
    ws = Workspace(Path(work_root))
    take = capture.units[name] if kind == "unit" else capture.sentences[name]
    cameras = CameraSet.from_json(ws.calibration_path.read_text(encoding="utf-8"), str(ws.calibration_path))
    fp = label_take(ws, take, cameras, capture.layout, calib_fp, progress)
    fp = track_take(ws, take, tracker, fp, progress)
    return triangulate_take(ws, take, cameras, fp, progress)


def speaker_neutral(ws: Workspace, units: list[Take], layout: Layout) -> tuple[np.ndarray, list[str]]:
    """The speaker's neutral face (K, 3), canonical head frame, mm: every unit starts on it, so
    each unit's first frame is brought into the canonical frame (rigid fit of its rigid markers
    to the layout) and the per-marker median taken.  A marker never measured in any first frame
    falls back to the layout's approximate position, with a warning naming it."""
    from pipelines.normalization import canonical_from_neutral

    firsts = []
    for take in units:
        xyz = ws.load_arrays(take_paths(ws, take)["points"])["xyz_mm"][0]
        if np.isfinite(xyz[layout.rigid_mask]).all(axis=1).sum() < 3:
            continue
        R, t = canonical_from_neutral(xyz, layout)
        firsts.append(xyz @ R.T + t)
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
    from pipelines.normalization import remove_head_motion

    paths = take_paths(ws, take)
    fp = fingerprint([], {"step": "normalize", "scale": scale, "neutral": np.round(neutral_mm, 4).tolist()},
                     [points_fp])
    if ws.up_to_date(paths["normalized"], fp):
        return fp
    xyz = ws.load_arrays(paths["points"])["xyz_mm"]
    result = remove_head_motion(xyz, layout, neutral_mm)
    ws.save_arrays(paths["normalized"], fp, xyz_mm=result.xyz_mm, head_R=result.head_R,
                   head_t_mm=result.head_t_mm, rigid_residual_mm=result.rigid_residual_mm)
    return fp


def _run_takes(capture: Capture, ws: Workspace, takes: list[Take], settings: BuildSettings, calib_fp: str,
               progress: Progress) -> dict[str, str]:
    fps: dict[str, str] = {}
    total = len(takes)
    if settings.jobs <= 1 or total <= 1:
        for i, take in enumerate(takes):
            progress("building takes", i, total)
            fps[take.kind + ":" + take.name] = process_take(str(capture.root), str(ws.root), take.kind, take.name,
                                                            settings.tracker, calib_fp, progress)
        progress("building takes", total, total)
        return fps
    with ProcessPoolExecutor(max_workers=settings.jobs) as pool:
        futures = {pool.submit(process_take, str(capture.root), str(ws.root), t.kind, t.name, settings.tracker,
                               calib_fp): t for t in takes}
        for i, fut in enumerate(as_completed(futures)):
            take = futures[fut]
            fps[take.kind + ":" + take.name] = fut.result()
            progress("building takes", i + 1, total)
    return fps


def run_build(capture_root: str | Path, out_db: str | Path, work_dir: str | Path | None = None,
              settings: BuildSettings | None = None, units: list[str] | None = None,
              grouping_csv: str | Path | None = None, progress: Progress = silent) -> BuildReport:
    """Build the viseme database of a capture.  See the module docstring for the steps."""
    from db.visemes import default_grouping, read_grouping_csv
    from db.writer import write_database
    from pipelines.assemble import assemble_database

    settings = settings or BuildSettings()
    capture = open_capture(capture_root)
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
    if grouping_csv is None and (capture.root / GROUPING_FILE).is_file():
        grouping_csv = capture.root / GROUPING_FILE  # the operator's grouping, saved by the GUI editor
    grouping = read_grouping_csv(grouping_csv) if grouping_csv else default_grouping()

    ws = Workspace.for_capture(capture.root, Path(work_dir) if work_dir else None)
    cameras, calib_fp = calibrate_capture(capture, ws, progress)
    points_fps = _run_takes(capture, ws, takes, settings, calib_fp, progress)
    neutral, warnings = speaker_neutral(ws, unit_takes, capture.layout)
    for i, take in enumerate(takes):
        progress("normalizing", i, len(takes))
        normalize_take(ws, take, capture.layout, neutral, points_fps[take.kind + ":" + take.name],
                       settings.scale_normalization)
    progress("normalizing", len(takes), len(takes))

    database, db_warnings = assemble_database(capture, ws, cameras, unit_takes, list(capture.sentences.values()),
                                              neutral, grouping, settings)
    progress("writing database", 0, 1)
    write_database(database, out_db)
    progress("writing database", 1, 1)
    return BuildReport(
        database=str(out_db),
        camera_rms_px=dict(cameras.rms_px),
        takes=[take_report(ws, t) for t in takes],
        warnings=warnings + db_warnings,
        missing_visemes=database.missing_units(),
    )


def take_report(ws: Workspace, take: Take) -> TakeReport:
    paths = take_paths(ws, take)
    points = ws.load_arrays(paths["points"])
    norm = ws.load_arrays(paths["normalized"])
    labels = load_labels(ws, take)
    measured = np.isfinite(points["xyz_mm"][..., 0])
    err = points["reproj_err_px"][measured]
    resid = norm["rigid_residual_mm"]
    flagged = [tuple(f) for f in labels["flagged"]]
    lost = np.flatnonzero(~measured.any(axis=0))
    names = labels["marker_names"]
    flagged += [(names[k], "never measured in this take") for k in lost if names[k] not in dict(flagged)]
    return TakeReport(
        kind=take.kind, name=take.name, frames=int(measured.shape[0]),
        tracked_fraction=float(measured.mean()),
        reprojection_rms_px=float(np.sqrt(np.mean(err ** 2))) if err.size else float("nan"),
        rigid_residual_mm=float(np.nanmedian(resid)) if np.isfinite(resid).any() else float("nan"),
        flagged=flagged,
    )
