"""The per-take steps of ``workbench build``, in order, each leaving its result
in the working folder (:mod:`pipelines.capture.workspace`):

1. :func:`label_take`: find the markers in the first (neutral) frame of every
   view and name them from the layout (pass 1, ``labels_pass1.json``, with the detections);
2. :func:`relabel_take`: name them again from the speaker's measured neutral template, once the
   build has measured it (pass 2, ``labels.json``: what tracking reads; the build first measures a
   draft template on pass 1, names the units from it, ``labels_draft.json``, and measures the
   template again on those: a marker pass 1 named on the wrong blob in most units is put right);
3. :func:`track_take`: follow them through every view (``tracks.npz``); a marker pass 2 expects in a
   view but could not name there starts unseen at its expected place and is found once it shows; a
   marker unseen and then found (again) is tracked back through the gap (:mod:`pipelines.tracking.backfill`);
4. :func:`triangulate_take`: replay the operator's edits over the tracks, then
   triangulate to world 3D (``points.npz``).

Each step takes the take's :class:`TakeJob` (everything it needs, handed whole to a worker) and
leaves a typed record (:mod:`pipelines.build.work_files`); :func:`first_pass`, :func:`draft_pass` and
:func:`full_take` are the sequences the build hands its workers.  Normalization needs every take's
neutral shape and runs afterwards (:mod:`pipelines.build.pipeline`).  Each step is skipped when its
stored fingerprint matches its inputs.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from db.errors import InputError
from db.layout import Layout
from db.progress import Progress, silent
from pipelines.build.work_files import StoredLabels, StoredPoints, StoredTracks, TakeFiles
from pipelines.capture.edits import EditLog, TrackSet, decided_names
from pipelines.capture.folder import Take
from pipelines.capture.video import decoded_frames, read_frame
from pipelines.capture.workspace import Workspace, fingerprint
from pipelines.detection.detect import Detections, detect_markers
from pipelines.detection.working_scale import WorkingScale, working_cameras
from pipelines.geometry.cameras import CameraSet
from pipelines.geometry.facing import (
    EDGE_ON_SIGMA_PX,
    MAX_VIEW_ANGLE_DEG,
    edge_on_views,
    layout_neighbours,
    triangulate_facing,
)
from pipelines.geometry.triangulation import OUTLIER_PX, PIXEL_SIGMA_PX, point_uncertainty_mm
from pipelines.labeling import Labels, SpeakerTemplate, label_markers, relabel_markers
from pipelines.tracking import LKTracker, SSDTracker
from pipelines.tracking.backfill import track_filled
from pipelines.tracking.guides import lip_guide_groups

TRACKERS = ("ssd", "lk")


@dataclass(frozen=True)
class TrackerSettings:
    """Which tracker and its options (JSON-able: stored as provenance)."""

    name: str = "ssd"
    options: tuple[tuple[str, object], ...] = ()

    def make(self):
        if self.name not in TRACKERS:
            raise InputError(f"unknown tracker {self.name!r}: use one of {', '.join(TRACKERS)}")
        cls = SSDTracker if self.name == "ssd" else LKTracker
        return cls(**dict(self.options))

    def as_dict(self) -> dict:
        return {"tracker": self.name, **dict(self.options)}


@dataclass(frozen=True)
class TakeJob:
    """Everything the per-take steps of one take need, handed whole to a worker (a local process or
    a Dask worker): the take's videos, the layout, the calibrated cameras, where the working folder
    is, the calibration's fingerprint, the working height (None = as recorded) and the tracker."""

    take: Take
    layout: Layout
    cameras: CameraSet
    work_root: Path
    calib_fp: str
    work_height_px: int | None = None
    tracker: TrackerSettings = field(default_factory=TrackerSettings)

    @property
    def workspace(self) -> Workspace:
        return Workspace(Path(self.work_root))

    @property
    def files(self) -> TakeFiles:
        return TakeFiles.of(self.workspace, self.take)

    @property
    def label(self) -> str:
        return f"{self.take.kind} {self.take.name}"


#: Version of what each step computes, part of its fingerprint: bumped when a step's algorithm changes
#: what it writes, so that a work folder made by an earlier version is computed again instead of being
#: taken as up to date (the operator's edits live apart, in ``edits.jsonl``, and are replayed).
#: relabel 5: a name pass 1 doubted in most units is flagged "confirm"; label 2 / relabel 3: flags
#: stored as data; relabel 2: the look again and the second chance that ignores named blobs;
#: track 3: OpenCV's own Lucas-Kanade for the flow again (positions move by up to 2e-3 px);
#: track 2: same-lip guides, expected markers, the backward fill, the jump check across the guides'
#: motion, the 0.7-diameter claim radius, re-detection every 2nd frame.
STEP_VERSIONS = {"label": 3, "relabel": 5, "track": 3}


def template_path(ws: Workspace, draft: bool = False) -> Path:
    """The speaker's measured neutral template of the last build (``work/speaker_template.json``);
    ``draft``: the first estimate, from pass 1 (``work/speaker_template_draft.json``)."""
    return ws.root / ("speaker_template_draft.json" if draft else "speaker_template.json")


def working_scales(take: Take, cameras: list[str], work_height_px: int | None) -> dict[str, WorkingScale]:
    """How the marker steps see the views ``cameras`` (names) of ``take``: shrunk to
    ``work_height_px`` lines where the video is taller (:mod:`pipelines.detection.working_scale`; None = as
    recorded)."""
    return {cam: WorkingScale.of_video(take.videos[cam], work_height_px) for cam in cameras}


def _scale_key(scales: dict[str, WorkingScale]) -> dict:
    """The working sizes, for a step's fingerprint (nothing at full resolution: the fingerprints of
    builds made before the working scale stay valid)."""
    if all(s.identity for s in scales.values()):
        return {}
    return {"work_px": {cam: list(s.work_px) for cam, s in scales.items()}}


def _labels_converted(labels: Labels, names: list[str], scales: dict[str, WorkingScale], to_full: bool) -> Labels:
    """``labels`` with their image positions in the video's own pixels (``to_full``) or in working
    pixels; going to full pixels the flags' pixel figures are converted too (by the largest factor: a
    flag quotes its marker's worst view)."""
    def conv(uv):
        if uv is None:
            return None
        return np.stack([(scales[cam].to_full if to_full else scales[cam].to_work)(uv[c])
                         for c, cam in enumerate(names)])
    factor = max(s.length_factor for s in scales.values())
    flagged = [f.in_pixels_of(factor) for f in labels.flagged] if to_full and factor != 1.0 else labels.flagged
    return replace(labels, uv_px=conv(labels.uv_px), expected_uv_px=conv(labels.expected_uv_px), flagged=flagged)


def _detections_converted(det: Detections, scale: WorkingScale, to_full: bool) -> Detections:
    """``det`` in the video's own or in working pixels."""
    f = scale.length_factor if to_full else 1.0 / scale.length_factor
    return replace(det, uv_px=(scale.to_full if to_full else scale.to_work)(det.uv_px), diameter_px=det.diameter_px * f)


def label_take(job: TakeJob, progress: Progress = silent) -> str:
    """Pass 1: detect and label the markers of the take's first frame from the layout
    (``labels_pass1.json``, with the detections pass 2 reuses), on frames of the job's working height
    (:func:`working_scales`; stored in the video's own pixels).  Returns the step's fingerprint."""
    take, ws, path = job.take, job.workspace, job.files.labels("labels_pass1")
    names = list(job.cameras.names)
    scales = working_scales(take, names, job.work_height_px)
    fp = fingerprint([take.videos[c] for c in names], {"step": "label", "version": STEP_VERSIONS["label"],
                                                         "layout": job.layout.names, **_scale_key(scales)},
                     [job.calib_fp])
    if ws.up_to_date(path, fp):
        return fp
    detections = {}
    for i, cam in enumerate(names):
        progress(f"labeling {take.name}", i, len(names) + 1)
        detections[cam] = detect_markers(scales[cam].frame(read_frame(take.videos[cam], 0)))
    labels = label_markers(detections, working_cameras(job.cameras, scales), job.layout)
    progress(f"labeling {take.name}", len(names) + 1, len(names) + 1)
    StoredLabels(tuple(names), tuple(job.layout.names), _labels_converted(labels, names, scales, to_full=True),
                 {cam: _detections_converted(d, scales[cam], to_full=True) for cam, d in detections.items()}
                 ).save(ws, path, fp)
    return fp


def relabel_take(job: TakeJob, label_fp: str, progress: Progress = silent, draft: bool = False) -> str:
    """Pass 2: name the first frame again from the speaker's template (:func:`template_path`, written
    by the build); without one, pass 1's labels stand.  Writes ``labels.json``; returns its fingerprint.
    ``draft``: from the draft template into ``labels_draft.json`` (what the final template is measured on)."""
    take, ws = job.take, job.workspace
    tpath = template_path(ws, draft)
    template = ws.load_json(tpath) if tpath.is_file() else None
    key = None if template is None else ws.stored_fingerprint(tpath)
    fp = fingerprint([], {"step": "relabel", "version": STEP_VERSIONS["relabel"], "template": key}, [label_fp])
    out = job.files.labels("labels_draft" if draft else "labels")
    if ws.up_to_date(out, fp):
        return fp
    first = StoredLabels.load(ws, job.files.labels("labels_pass1"))
    names = list(job.cameras.names)
    labels = first.labels
    if template is not None:
        scales = working_scales(take, names, job.work_height_px)
        dets = {cam: _detections_converted(first.detections[cam], scales[cam], to_full=False) for cam in names}
        frames = {cam: scales[cam].frame(read_frame(take.videos[cam], 0)) for cam in names}
        speaker = SpeakerTemplate(np.array(template["template_mm"], float), np.array(template["measured"], bool),
                                  np.array(template.get("doubt_share", np.zeros(len(job.layout))), float))
        labels = relabel_markers(dets, working_cameras(job.cameras, scales), job.layout, speaker,
                                 _labels_converted(labels, names, scales, to_full=False), progress=progress,
                                 frames=frames)
        labels = _labels_converted(labels, names, scales, to_full=True)
    StoredLabels(tuple(names), tuple(job.layout.names), labels).save(ws, out, fp)
    return fp


def load_labels(ws: Workspace, take: Take, stage: str = "labels") -> StoredLabels:
    """A labeling stage's file of ``take`` (:data:`~pipelines.build.work_files.LABEL_STAGES`)."""
    return StoredLabels.load(ws, TakeFiles.of(ws, take).labels(stage))


def track_take(job: TakeJob, label_fp: str, progress: Progress = silent) -> str:
    """Track every labelled marker through every view of the take, on frames of the job's working
    height where the videos are taller (:mod:`pipelines.detection.working_scale`; the tracks are
    stored in the videos' own pixels)."""
    take, ws, path = job.take, job.workspace, job.files.tracks
    stored = load_labels(ws, take)
    names = list(stored.cameras)
    scales = working_scales(take, names, job.work_height_px)
    fp = fingerprint([], {"step": "track", "version": STEP_VERSIONS["track"], **job.tracker.as_dict(),
                          **_scale_key(scales)}, [label_fp])
    if ws.up_to_date(path, fp):
        return fp
    impl = job.tracker.make()
    groups = lip_guide_groups(list(stored.marker_names))  # a lost upper-lip marker follows the upper lip
    labels = stored.labels
    uv, conf, status = [], [], []
    for i, cam in enumerate(names):
        def report(stage, done, total, i=i, cam=cam):
            progress(f"tracking {take.name} ({cam})", i * max(total, 1) + done, len(names) * max(total, 1))

        expected = None if labels.expected_uv_px is None else labels.expected_uv_px[i]
        # a marker unseen and then found (again): tracked back through the gap
        result = track_filled(impl, take.videos[cam], labels.uv_px[i], groups, progress=report,
                              expected_uv_px=expected, work_height_px=job.work_height_px)
        uv.append(result.uv_px)
        conf.append(result.confidence)
        status.append(result.status)
    frames = min(len(u) for u in uv)
    StoredTracks(tuple(names), stored.marker_names, np.stack([u[:frames] for u in uv]),
                 np.stack([c[:frames] for c in conf]), np.stack([s[:frames] for s in status]),
                 str(job.tracker.as_dict()), job.work_height_px, _decoded_counts(take, names, frames)
                 ).save(ws, path, fp)
    return fp


def _decoded_counts(take: Take, names: list[str], frames: int) -> np.ndarray:
    """(C,) the frames each view really decoded while it was tracked (at most ``frames``, the header's
    count): the tracker streams every frame, so a view cut short is known at no cost
    (:func:`pipelines.capture.video.decoded_frames`)."""
    counts = [decoded_frames(take.videos[cam]) for cam in names]
    return np.array([frames if n is None else min(int(n), frames) for n in counts], dtype=np.int64)


def load_tracks(ws: Workspace, take: Take, with_edits: bool = True) -> TrackSet:
    """The take's 2D tracks, with the operator's edits replayed (``with_edits``; the journal's lines
    that no longer fit the take are left out: :func:`journal_problems` lists them)."""
    files = TakeFiles.of(ws, take)
    tracks = StoredTracks.load(ws, files.tracks).track_set()
    if with_edits:
        EditLog(files.edits).replay(tracks)
    return tracks


def journal_problems(ws: Workspace, take: Take, tracks: StoredTracks | None) -> list[str]:
    """The lines of the take's ``edits.jsonl`` a replay over ``tracks`` (its ``tracks.npz``) leaves
    out, one line each, saying where the operator drops them."""
    log = EditLog(TakeFiles.of(ws, take).edits)
    if tracks is None or not log.path.exists():
        return []
    problems = log.replay_checked(tracks.track_set()).problems
    return [f"{p.text(log.path)} (the other edits are kept; drop it in workbench gui: "
            "Edit > Drop edits that no longer fit)" for p in problems]


def decided_in_journal(ws: Workspace, take: Take, tracks: StoredTracks | None) -> set[str]:
    """The marker names the operator accepted or swapped in the take's journal (a "confirm" flag
    on them is answered: :func:`pipelines.capture.edits.decided_names`)."""
    log = EditLog(TakeFiles.of(ws, take).edits)
    if tracks is None or not log.path.exists():
        return set()
    return decided_names(log.replay_checked(tracks.track_set()).done, tuple(tracks.marker_names))


def edits_fingerprint(ws: Workspace, take: Take) -> str:
    path = TakeFiles.of(ws, take).edits
    return fingerprint([path] if path.exists() else [], {"step": "edits"})


def pixel_scale(take: Take, cameras: list[str], work_height_px: int | None) -> float:
    """The videos' own pixels per working pixel for ``take``'s views ``cameras`` (the largest
    factor of :func:`working_scales`; 1.0 as recorded): what a pixel threshold tuned at the working
    size (480 lines) is multiplied by on full-resolution positions."""
    if work_height_px is None:
        return 1.0
    return max(s.length_factor for s in working_scales(take, cameras, work_height_px).values())


def triangulate_take(job: TakeJob, track_fp: str, progress: Progress = silent) -> str:
    """Triangulate the edited tracks to world 3D, leaving out the views that see a marker edge-on where
    two others agree (:mod:`pipelines.geometry.facing`; the normals from the layout's neighbours).  The
    tracks are in the videos' own pixels; with a working height the outlier distance and the pixel
    errors, tuned in working pixels like the tracker, grow with it (:func:`pixel_scale`)."""
    take, ws, cameras = job.take, job.workspace, job.cameras
    scale = pixel_scale(take, list(cameras.names), job.work_height_px)
    outlier_px = OUTLIER_PX * scale
    extra = {} if outlier_px == OUTLIER_PX else {"outlier_px": round(outlier_px, 6)}
    fp = fingerprint([], {"step": "triangulate", "uncertainty": 2, "max_view_angle_deg": MAX_VIEW_ANGLE_DEG,
                          "edge_on_sigma_px": EDGE_ON_SIGMA_PX, **extra},
                     [track_fp, edits_fingerprint(ws, take)])
    if ws.up_to_date(job.files.points, fp):
        return fp
    tracks = load_tracks(ws, take)
    order = [tracks.cameras.index(c) for c in cameras.names]
    neutral = job.layout.neutral_mm[[job.layout.index(name) for name in tracks.marker_names]]
    neighbours = layout_neighbours(neutral)
    result = triangulate_facing(tracks.uv_px[order], cameras, neighbours, outlier_px=outlier_px, progress=progress)
    # a point is as trustworthy as the least confident view it was made from
    conf = np.where(result.used, tracks.confidence[order], np.inf).min(axis=0)
    conf = np.where(np.isfinite(result.xyz_mm[..., 0]) & np.isfinite(conf), conf, 0.0)
    edge_on = edge_on_views(cameras, result.xyz_mm, result.used, neighbours)
    sigma_px = np.where(edge_on, EDGE_ON_SIGMA_PX, PIXEL_SIGMA_PX) * scale
    unc = point_uncertainty_mm(cameras, result.xyz_mm, result.used, result.reproj_err_px, sigma_px)
    StoredPoints(result.xyz_mm, result.reproj_err_px, result.used, conf, unc).save(ws, job.files.points, fp)
    return fp


# -- what a worker runs: the build's sequences of per-take steps ------------------------------------

def first_pass(job: TakeJob, progress: Progress = silent) -> str:
    """Pass-1 labeling alone (the speaker's draft template is measured on every unit's)."""
    return label_take(job, progress)


def draft_pass(job: TakeJob, progress: Progress = silent) -> str:
    """Pass 1, then pass 2 from the draft template into ``labels_draft.json``."""
    return relabel_take(job, label_take(job, progress), progress, draft=True)


def full_take(job: TakeJob, progress: Progress = silent) -> str:
    """Label (pass 1, then pass 2 from the speaker's template when there is one), track and
    triangulate; each step skipped when up to date.  Returns the points' fingerprint."""
    fp = relabel_take(job, label_take(job, progress), progress)
    return triangulate_take(job, track_take(job, fp, progress), progress)
