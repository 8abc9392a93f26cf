"""Labeling, pass 2: name a take's first frame again from the speaker's measured neutral template.

Pass 1 (:func:`pipelines.labeling.label_markers`) registers the layout's approximate neutral shape
(off by up to ~6 mm on this speaker's face).  Once every unit is labelled, the build measures the
speaker's own neutral face (per-marker median of the canonical first frames, ~0.1 mm): every unit
starts on it.  :func:`relabel_markers` then

1. fits the rigid head pose (template -> world) to the pass-1 3D labels, robustly (trimmed
   re-fits: a wrong pass-1 name is an outlier, not a pull);
2. projects the posed template into each view (markers facing the camera) and assigns detections
   one-to-one (Hungarian) within a gate of ``GATE_FRACTION`` of the local marker spacing in that
   view; a second detection inside the gate makes the marker ambiguous there (not named); a marker
   with none in its gate gets a second chance at its clearly nearest free blob.  With the first
   frames, a view is searched again without the detector's consensus where the template expects a
   marker and no detection lies (:func:`look_again`: discs on the closed lips' line).  Markers
   the template does not know (never measured: filled from the layout, see
   :func:`pipelines.labeling.speaker_face.speaker_template`)
   are assigned afterwards, among the detections left, with a wider gate and a ratio test;
3. triangulates (outlier views dropped), refits the pose to the result and repeats once;
4. keeps a pass-1 label that agrees (its detection inside the gate), flags every marker whose
   pass-1 name changed or that is still not found, and scores confidence from the distance to the
   prediction and the reprojection error.  Agreeing with the template does not settle a name pass 1
   doubted: a pass-1 "confirm" stays, and so does a name pass 1 doubted in most of the units the
   template was measured from (:func:`name_doubt_share`), flagged "confirm" with its likeliest rival.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from db.layout import Layout
from db.progress import Progress, silent
from pipelines.detection.detect import (
    DEFAULT_MAX_DIAMETER_PX,
    SAME_BLOB_FRACTION,
    TYPICAL_DIAMETER_PX,
    Detections,
    detect_around,
)
from pipelines.geometry.cameras import CameraSet
from pipelines.geometry.normalization import rigid_fit
from pipelines.geometry.triangulation import triangulate
from pipelines.labeling.flags import LabelFlag
from pipelines.labeling.naming import (
    FLAG_CONFIDENCE,
    ONE_VIEW_FACTOR,
    REJECT_CONFIDENCE,
    REPROJ_MAX_PX,
    TRIANGULATION_OUTLIER_PX,
    VIEW_RATIO,
    Labels,
)
from pipelines.labeling.register import HEAD_CENTRE_MM, VISIBLE_COS
from pipelines.labeling.views import hungarian

#: Confidence falls as ``1 - OFFSET_WEIGHT (d / gate)^2`` with a detection's distance d to the prediction.
OFFSET_WEIGHT = 0.5
#: Per-view gate: this fraction of the distance to the nearest other projected marker (px).
GATE_FRACTION = 0.35
#: The gate stays within these bounds (px): the template's own error / a lip marker's spacing.
GATE_MIN_PX, GATE_MAX_PX = 1.0, 6.0
#: Markers the template fills from the layout (never measured) get this fraction of the spacing.
FILLED_GATE_FRACTION = 0.8
#: Second chance for a measured marker with no detection in its gate (the template is off where pass
#: 1 named a wrong blob in most units: ``lip_outer_upper_l4``, the outer lip corners, 3-4 px): its
#: nearest blob within FILLED_GATE_FRACTION of the spacing (at most GATE_MAX_PX), when no marker took
#: it, no other projection is nearer to it, and the next blob no marker took is SECOND_CHANCE_RATIO
#: times farther (a named neighbour's blob is no rival: on seed 71 lip_outer_upper_l4's template was
#: 4 px off in the front view, its neighbour's named blob 1.34x farther, and the marker never named
#: there; counting free blobs only, that capture's NaN fell from 1.87 % to 0.35 %).
SECOND_CHANCE_RATIO = 1.5
#: Robust pose: trimmed re-fits, keeping markers within max(POSE_TRIM_MIN_MM, POSE_TRIM_SPREAD x median).
POSE_TRIM_MIN_MM = 1.0
POSE_TRIM_SPREAD = 3.0
POSE_ROUNDS = 4
#: Assign -> triangulate -> refit the pose, this many times.
RELABEL_ROUNDS = 2
#: A marker whose pass-1 name was doubtful (:data:`.speaker_face.NAME_DOUBT_REASONS`) in at least this share of the
#: units is doubtful in the speaker's template too: the template was measured from those names, so
#: a pass-2 name that agrees with it is flagged "confirm", never silently trusted.  On held-out
#: capture h905 (layout.toml with two upper-lip markers 1.6 and 2.7 mm off) pass 1 named
#: lip_outer_upper_l1 and lip_middle_upper_l1 on each other's blob, "off_layout" or "ambiguous" in
#: 8 of 10 units; the template carried the swap and pass 2 named both wrong in every unit, unflagged.
TEMPLATE_DOUBT_SHARE = 0.5
#: Looking again (:func:`look_again`): a marker with no detection within this many diameters of its
#: projection is searched for without the detector's consensus, in a box this far around (px; the
#: detector's threshold follows the box's spread of darkness: a box hugging the lips misses, see
#: ``pipelines.tracking.redetect.LIP_BOX_MARGIN_PX``).
LOOK_AGAIN_FRACTION = 0.3
LOOK_AGAIN_BOX_MARGIN_PX = 5 * DEFAULT_MAX_DIAMETER_PX
STAGE = "relabeling markers"


def _pose(template: np.ndarray, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Robust rigid pose ``xyz ~ R @ template + t`` from the finite rows; None below 4 rows."""
    ok = np.isfinite(xyz).all(axis=1)
    if ok.sum() < 4:
        return None
    for _ in range(POSE_ROUNDS):
        R, t, _ = rigid_fit(template[ok], xyz[ok])
        if not np.isfinite(R).all():
            return None
        res = np.linalg.norm(template @ R.T + t - xyz, axis=1)
        keep = np.isfinite(res) & (res <= max(POSE_TRIM_MIN_MM, POSE_TRIM_SPREAD * np.nanmedian(res[ok])))
        if keep.sum() < 4 or (keep == ok).all():
            break
        ok = keep
    return R, t


def _assign_view(proj: np.ndarray, uv: np.ndarray, filled: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One view: (K,) detection index or -1 and (K,) gate (px) for projections ``proj (K, 2)``
    (NaN = not facing the camera) against detections ``uv (M, 2)``."""
    k = len(proj)
    pick = -np.ones(k, int)
    fin = np.isfinite(proj).all(axis=1)
    gate = np.full(k, np.nan)
    if fin.sum() < 2 or not len(uv):
        return pick, gate
    spacing = np.full(k, np.nan)
    spacing[fin] = cKDTree(proj[fin]).query(proj[fin], k=2)[0][:, 1]
    frac = np.where(filled, FILLED_GATE_FRACTION, GATE_FRACTION)
    gate[fin] = np.clip(frac * spacing, GATE_MIN_PX, np.where(filled, np.inf, GATE_MAX_PX))[fin]
    first = fin & ~filled
    sub = hungarian(proj[first], uv, np.zeros(len(uv)), gate=gate[first])
    pick[np.flatnonzero(first)] = sub
    if len(uv) > 1:
        d, j = cKDTree(uv).query(np.nan_to_num(proj, nan=-1e6), k=2)
        ambiguous = first & (d[:, 1] <= gate)  # a second detection inside the gate
        pick[ambiguous] = -1
        # second chance, for a marker with nothing in its gate: its nearest blob, when nobody took it,
        # it is clearly the nearest, within the wide gate, and no other projection is nearer to it
        free = np.ones(len(uv), bool)
        free[pick[pick >= 0]] = False
        owner = np.flatnonzero(fin)[cKDTree(proj[fin]).query(uv, k=1)[1]]  # (M,) nearest projected marker
        wide = np.minimum(FILLED_GATE_FRACTION * spacing, GATE_MAX_PX)
        again = first & (pick < 0) & ~ambiguous & free[j[:, 0]] & (owner[j[:, 0]] == np.arange(k))
        # the next blob counts only when no marker took it (a named neighbour's blob is no rival)
        next_free = _next_free_distance(uv, free, proj, j[:, 0])
        again &= (d[:, 0] <= wide) & (next_free >= SECOND_CHANCE_RATIO * d[:, 0])
        pick[again] = j[again, 0]
        gate[again] = wide[again]
    rest = fin & filled
    if rest.any():
        free = np.setdiff1d(np.arange(len(uv)), pick[pick >= 0])
        if len(free):
            sub = hungarian(proj[rest], uv[free], np.zeros(len(free)), gate=gate[rest])
            got = np.where(sub >= 0, free[np.maximum(sub, 0)], -1)
            if len(free) > 1:  # ratio test among the free detections
                d = cKDTree(uv[free]).query(proj[rest], k=2)[0]
                got[d[:, 1] < VIEW_RATIO * d[:, 0]] = -1
            pick[np.flatnonzero(rest)] = got
    return pick, gate


def _next_free_distance(uv: np.ndarray, free: np.ndarray, proj: np.ndarray, nearest: np.ndarray) -> np.ndarray:
    """(K,) px from each projection ``proj (K, 2)`` to the nearest detection of ``uv (M, 2)`` that is
    ``free (M,)`` and not its ``nearest (K,)`` one (inf when there is none; NaN projections: inf)."""
    others = np.flatnonzero(free)
    out = np.full(len(proj), np.inf)
    if len(others) == 0:
        return out
    d = np.linalg.norm(np.nan_to_num(proj, nan=-1e6)[:, None] - uv[others][None], axis=-1)
    d[others[None, :] == nearest[:, None]] = np.inf
    return d.min(axis=1)


@dataclass(frozen=True)
class SpeakerTemplate:
    """The speaker's measured neutral face pass 2 names from: ``xyz_mm (K, 3)`` canonical head frame,
    mm (:func:`.speaker_face.speaker_template`); ``measured (K,)`` False where it is only filled from the layout
    (None: every marker measured); ``doubt_share (K,)``: :func:`name_doubt_share` of the units it was
    measured from (None: no doubt)."""

    xyz_mm: np.ndarray
    measured: np.ndarray | None = None
    doubt_share: np.ndarray | None = None


@dataclass(frozen=True)
class _Named:
    """Pass 2's last round: ``uv (C, K, 2)`` the named detections, ``xyz (K, 3)`` / ``used (C, K)`` /
    ``err_px (C, K)`` their triangulation, ``pred (K, 3)`` the posed template, ``gates (C, K)`` px."""

    uv: np.ndarray
    xyz: np.ndarray
    used: np.ndarray
    err_px: np.ndarray
    pred: np.ndarray
    gates: np.ndarray


def relabel_markers(detections: dict[str, Detections], cameras: CameraSet, layout: Layout,
                    speaker: SpeakerTemplate, first: Labels, progress: Progress = silent,
                    frames: dict[str, np.ndarray] | None = None) -> Labels:
    """Pass 2: name the first frame's detections from the speaker's template (:class:`SpeakerTemplate`),
    posed on the pass-1 labels ``first``.  With the first frames (``frames``: camera name -> gray
    (H, W) uint8), a view is searched again where the template expects a marker and no detection lies
    (:func:`look_again`).  A kept name of a marker whose ``doubt_share`` is ``TEMPLATE_DOUBT_SHARE`` or
    above is flagged "confirm" (the template cannot settle it).  Returns :class:`Labels` (camera order
    = ``cameras``); when the pose cannot be fitted (fewer than 4 pass-1 markers in 3D) ``first`` is
    returned unchanged."""
    template = np.asarray(speaker.xyz_mm, float)
    k, n_cam = len(layout), len(cameras)
    filled = np.zeros(k, bool) if speaker.measured is None else ~np.asarray(speaker.measured, bool)
    uv_det = [np.asarray(detections[c.name].uv_px, float).reshape(-1, 2) for c in cameras]
    pose = _pose(template, first.xyz_mm)
    if pose is None:
        return first
    normals = template - HEAD_CENTRE_MM
    if frames is not None:
        pred = template @ pose[0].T + pose[1]
        for c, cam in enumerate(cameras):
            proj = _facing_projection(cam, pred, normals @ pose[0].T)
            diameter = float(np.median(detections[cam.name].diameter_px)) if len(uv_det[c]) else TYPICAL_DIAMETER_PX
            extra = look_again(frames[cam.name], np.where(filled[:, None], np.nan, proj), uv_det[c], diameter)
            uv_det[c] = np.vstack([uv_det[c], extra])
    for rnd in range(RELABEL_ROUNDS):
        progress(STAGE, rnd, RELABEL_ROUNDS + 1)
        R, t = pose
        pred = template @ R.T + t
        normal = normals @ R.T
        uv = np.full((n_cam, k, 2), np.nan)
        gates = np.full((n_cam, k), np.nan)
        for c, cam in enumerate(cameras):
            proj = _facing_projection(cam, pred, normal)
            pick, gates[c] = _assign_view(proj, uv_det[c], filled)
            # a pass-1 label inside the gate that pass 2 left open (ambiguous) is kept
            keep1 = (pick < 0) & np.isfinite(first.uv_px[c]).all(axis=1)
            keep1 &= np.linalg.norm(first.uv_px[c] - proj, axis=1) <= gates[c]
            uv[c, pick >= 0] = uv_det[c][pick[pick >= 0]]
            taken = {tuple(p) for p in uv[c][np.isfinite(uv[c]).all(axis=1)]}
            for m in np.flatnonzero(keep1):
                if tuple(first.uv_px[c, m]) not in taken:
                    uv[c, m] = first.uv_px[c, m]
        tri = triangulate(uv[:, None], cameras, outlier_px=TRIANGULATION_OUTLIER_PX)
        xyz, used = tri.xyz_mm[0], tri.used[:, 0]
        new = _pose(template, np.where(filled[:, None], np.nan, xyz))
        if new is None:
            break
        pose = new
    uv[~used & np.isfinite(xyz).all(axis=1)[None]] = np.nan  # a view that disagrees with the others
    share = np.zeros(k) if speaker.doubt_share is None else np.asarray(speaker.doubt_share, float)
    labels = _score(_Named(uv, xyz, used, tri.per_view_err_px[:, 0], pred, gates), cameras, first, layout,
                    progress, template, share)
    expected = np.stack([_facing_projection(cam, pred, normal) for cam in cameras])
    labels.expected_uv_px = np.where(np.isfinite(labels.uv_px), np.nan, expected)
    return labels


def _facing_projection(cam, xyz: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(K, 2) px: the markers at ``xyz (K, 3)`` projected into camera ``cam``, NaN where their outward
    ``normal (K, 3)`` does not face it (cosine at most ``VISIBLE_COS``)."""
    to_cam = cam.centre_mm - xyz
    cos = (normal * to_cam).sum(1) / np.linalg.norm(normal, axis=1) / np.linalg.norm(to_cam, axis=1)
    return np.where((cos > VISIBLE_COS)[:, None], cam.project(xyz), np.nan)


def look_again(gray: np.ndarray, proj: np.ndarray, uv_det: np.ndarray, diameter_px: float) -> np.ndarray:
    """Detections to add to a view where the template expects a marker and none was found.

    The detector's consensus drops a disc on the closed lips' dark line (the line joins it, so it
    measures too large): where a projected marker (``proj (K, 2)`` px, NaN = not expected) has no
    detection ``uv_det (M, 2)`` within ``LOOK_AGAIN_FRACTION`` of a marker diameter
    (``diameter_px``), the detector runs again without the consensus, in the box around those
    markers; a new blob is kept when it lies within that reach of such a marker and is not one of
    ``uv_det``.  Returns ``(N, 2)`` px; the assignment then treats them like any detection."""
    fin = np.isfinite(proj).all(axis=1)
    reach = LOOK_AGAIN_FRACTION * diameter_px
    if len(uv_det):
        near = cKDTree(uv_det).query(np.where(fin[:, None], proj, -1e6), k=1)[0] <= reach
        fin &= ~near
    if not fin.any():
        return np.zeros((0, 2))
    new = detect_around(gray, proj[fin], LOOK_AGAIN_BOX_MARGIN_PX)
    if not len(new):
        return np.zeros((0, 2))
    if len(uv_det):  # the same blob as a detection we have
        new = new[cKDTree(uv_det).query(new, k=1)[0] > SAME_BLOB_FRACTION * diameter_px]
    if not len(new):
        return np.zeros((0, 2))
    close = cKDTree(proj[fin]).query(new, k=1)[0] <= reach
    return new[close]


def _rival(template: np.ndarray, doubtful: np.ndarray, m: int) -> int:
    """The marker whose name ``m`` most likely carries instead: the nearest other doubtful marker in
    the template ``(K, 3)`` (two swapped names are both doubtful), else the nearest marker."""
    d = np.linalg.norm(template - template[m], axis=1)
    d[m] = np.inf
    others = doubtful.copy()
    others[m] = False
    return int(np.argmin(np.where(others, d, np.inf)) if others.any() else np.argmin(d))


def _score(named: _Named, cameras, first: Labels, layout: Layout, progress, template: np.ndarray,
           doubt_share: np.ndarray) -> Labels:
    """Confidence per marker and the operator's flags."""
    uv, xyz, used, err_px, pred, gates = named.uv, named.xyz, named.used, named.err_px, named.pred, named.gates
    seen = np.isfinite(uv).all(axis=-1)  # (C, K)
    nviews = seen.sum(axis=0)
    proj = np.stack([cam.project(pred) for cam in cameras])
    off = np.where(seen, np.linalg.norm(uv - proj, axis=-1) / gates, np.nan)
    worst_off = np.nanmax(np.where(seen, off, -np.inf), axis=0)
    worst_err = np.nanmax(np.where(used, err_px, -np.inf), axis=0)
    reproj = np.clip(1 - (np.maximum(worst_err, 0) / REPROJ_MAX_PX) ** 2, 0, 1)
    conf = np.clip(1 - OFFSET_WEIGHT * worst_off ** 2, 0, 1) * reproj
    conf = np.where(nviews >= 2, np.nan_to_num(conf), 0.0)
    conf[nviews == 1] = ONE_VIEW_FACTOR * np.clip(1 - OFFSET_WEIGHT * worst_off[nviews == 1] ** 2, 0, 1)
    first_seen = np.isfinite(first.uv_px).all(axis=-1)
    changed = (first_seen & seen & (np.linalg.norm(first.uv_px - uv, axis=-1) > 1e-6)).any(axis=0)
    # pass 1's doubt about a name stays until the operator decides: the speaker's template was
    # measured from the same names, so agreeing with it does not settle it
    confirm = {f.marker: f for f in first.flagged if f.outcome == "confirm"}
    doubtful = doubt_share >= TEMPLATE_DOUBT_SHARE
    flagged: list[LabelFlag] = []
    for m, name in enumerate(layout.names):
        relabelled = bool(changed[m])
        if nviews[m] == 0:
            flagged.append(LabelFlag(name, "not_found", "no_view_near_template", relabelled=relabelled))
            continue
        if conf[m] >= FLAG_CONFIDENCE and nviews[m] >= 2:
            if relabelled and not doubtful[m]:
                flagged.append(LabelFlag(name, "relabelled", confidence=float(conf[m]), relabelled=True))
            elif name in confirm and not relabelled:
                flagged.append(replace(confirm[name], confidence=float(conf[m])))
            elif doubtful[m]:  # relabelled or not: the template it agrees with is in doubt
                flagged.append(LabelFlag(name, "confirm", "template_doubtful", float(doubt_share[m]),
                                         float(conf[m]), relabelled, layout.names[_rival(template, doubtful, m)]))
            continue
        why, value = (("one_view", np.nan) if nviews[m] == 1 else
                      ("reprojection", worst_err[m]) if worst_err[m] > 0.5 * REPROJ_MAX_PX else
                      ("off_template", worst_off[m]))
        outcome = "rejected" if conf[m] < REJECT_CONFIDENCE else "low_confidence"
        flagged.append(LabelFlag(name, outcome, why, float(value), float(conf[m]), relabelled))
        if outcome == "rejected":
            uv[:, m], xyz[m], conf[m] = np.nan, np.nan, 0.0
    progress(STAGE, RELABEL_ROUNDS + 1, RELABEL_ROUNDS + 1)
    return Labels(uv, np.where(nviews[:, None] >= 2, xyz, np.nan), conf, flagged)
