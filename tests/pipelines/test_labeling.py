"""Labeling: naming the markers of a take's first frame across views, on synthetic scenes with truth."""

from __future__ import annotations

import numpy as np
import pytest

from db.errors import InputError
from db.layout import load_layout
from pipelines.detection.detect import Detections
from pipelines.geometry.cameras import Camera, CameraSet
from pipelines.labeling import (
    FLAG_CONFIDENCE,
    HEAD_FACING_FRONT,
    SpeakerTemplate,
    label_markers,
    name_doubt_share,
    relabel_markers,
    speaker_template,
    triangulate_rays,
)
from pipelines.labeling.flags import LabelFlag
from pipelines.labeling.naming import CONFIRM_MARGIN_MM

LAYOUT = load_layout("paper56")
SIZE = (640, 480)
#: Two 6 px markers whose centres are closer than this in a view merge into one blob there.
MERGED_PX = 3.5


def look_at(centre: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    fwd = (target - centre) / np.linalg.norm(target - centre)
    right = np.cross([0.0, 1.0, 0.0], fwd)
    right /= np.linalg.norm(right)
    rot = np.stack([right, np.cross(fwd, right), fwd])
    return rot, -rot @ centre


def rig() -> CameraSet:
    """Front camera = world; left/right cameras 40 degrees around a point 550 mm ahead."""
    K = np.array([[1250.0, 0, 320], [0, 1250.0, 240], [0, 0, 1]])
    dist = np.array([-0.08, 0.12, 0.0, 0.0, 0.0])
    pivot = np.array([0.0, 30.0, 550.0])
    cams = [Camera("front", K, dist, np.eye(3), np.zeros(3), SIZE)]
    for name, az in (("left", 40.0), ("right", -40.0)):
        a = np.radians(az)
        centre = pivot + 580.0 * np.array([np.sin(a), 0.0, -np.cos(a)])
        rot, t = look_at(centre, pivot)
        cams.append(Camera(name, K * [[1.01], [1.01], [1]], dist, rot, t, SIZE))
    return CameraSet(tuple(cams))


def scene(seed: int = 0, yaw_deg: float = 5.0, drop: int = 0, clutter: int = 0, jitter_px: float = 0.1):
    """Truth world positions (K, 3), per-view truth uv (C, K, 2) (NaN = hidden) and the detections."""
    rng = np.random.default_rng(seed)
    head = LAYOUT.neutral_mm * [1.04, 0.97, 1.0] + rng.normal(0, 0.5, (len(LAYOUT), 3))  # this speaker
    a = np.radians(yaw_deg)
    yaw = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    rot = HEAD_FACING_FRONT @ yaw
    xyz = head @ rot.T + [3.0, -35.0, 620.0]
    normals = (head - [0.0, -40.0, 0.0]) @ rot.T
    cams = rig()
    truth_uv = np.full((len(cams), len(LAYOUT), 2), np.nan)
    dets = {}
    for c, cam in enumerate(cams):
        to_cam = cam.centre_mm - xyz
        cosang = (normals * to_cam).sum(1) / np.linalg.norm(normals, axis=1) / np.linalg.norm(to_cam, axis=1)
        vis = cosang > 0.15
        proj = cam.project(xyz)
        gap = np.linalg.norm(proj[:, None] - proj[None], axis=-1)
        gap[~vis] = gap[:, ~vis] = np.inf
        np.fill_diagonal(gap, np.inf)
        vis &= gap.min(axis=1) > MERGED_PX  # overlapping markers merge into one blob: not detected
        truth_uv[c, vis] = proj[vis]
        shown = np.flatnonzero(vis)
        if drop:
            shown = np.setdiff1d(shown, rng.choice(shown, drop, replace=False))
        uv = truth_uv[c, shown] + rng.normal(0, jitter_px, (len(shown), 2))
        if clutter:
            centre = np.nanmean(truth_uv[c], axis=0)
            uv = np.vstack([uv, centre + rng.uniform(-150, 150, (clutter, 2))])
        order = rng.permutation(len(uv))
        uv = uv[order]
        dets[cam.name] = Detections(uv, np.full(len(uv), 6.0), np.full(len(uv), 100.0), np.ones(len(uv)))
    return xyz, truth_uv, dets, cams


def check_labels(labels, truth_uv: np.ndarray, tol_px: float = 0.5) -> tuple[int, int]:
    """(correct, wrong) per-view assignments; a NaN label is neither."""
    d = np.linalg.norm(labels.uv_px - truth_uv, axis=-1)
    found = np.isfinite(labels.uv_px).all(axis=-1)
    wrong = found & ~(d < tol_px)
    return int((found & (d < tol_px)).sum()), int(wrong.sum())


def test_triangulate_rays_intersects_exactly():
    origins = np.array([[0.0, 0, 0], [100.0, 0, 0]])
    point = np.array([20.0, 10.0, 500.0])
    dirs = point - origins
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    out = triangulate_rays(origins, dirs[None], np.array([[True, True]]))
    assert np.allclose(out[0], point)
    assert np.isnan(triangulate_rays(origins, dirs[None], np.array([[True, False]]))).all()


def test_all_56_markers_named_in_every_view_that_sees_them():
    xyz, truth_uv, dets, cams = scene()
    labels = label_markers(dets, cams, LAYOUT)
    correct, wrong = check_labels(labels, truth_uv)
    assert wrong == 0
    assert correct == np.isfinite(truth_uv[..., 0]).sum()
    seen2 = np.isfinite(truth_uv[..., 0]).sum(axis=0) >= 2
    assert np.nanmax(np.linalg.norm(labels.xyz_mm[seen2] - xyz[seen2], axis=1)) < 0.5
    assert labels.uv_px.shape == (3, 56, 2) and labels.confidence.shape == (56,)
    assert seen2.all() and (np.isfinite(labels.xyz_mm).all(axis=1)).all()  # all 56 named and in 3D
    assert np.median(labels.confidence[seen2]) > 0.7


@pytest.mark.parametrize("seed, yaw", [(1, -8.0), (2, 10.0), (3, 0.0), (4, -12.0), (5, 6.0)])
def test_missing_markers_and_clutter_are_never_mislabelled(seed, yaw):
    xyz, truth_uv, dets, cams = scene(seed=seed, yaw_deg=yaw, drop=4, clutter=20, jitter_px=0.2)
    labels = label_markers(dets, cams, LAYOUT)
    correct, wrong = check_labels(labels, truth_uv, tol_px=1.2)  # 1.2 px: jitter outliers, not neighbours
    assert correct >= np.isfinite(truth_uv[..., 0]).sum() - 12 - 8  # the dropped ones (+ a few unsure)
    views = np.isfinite(labels.uv_px[..., 0]).sum(axis=0)
    flagged = {f.marker for f in labels.flagged}
    bad = np.isfinite(labels.uv_px[..., 0]) & ~(np.linalg.norm(labels.uv_px - truth_uv, axis=-1) < 1.2)
    assert wrong <= 1 and {LAYOUT.names[m] for m in np.flatnonzero(bad.any(axis=0))} <= flagged  # never silent
    for m in np.flatnonzero(views < 2):
        assert LAYOUT.names[m] in flagged and np.isnan(labels.xyz_mm[m]).all()
    low = np.flatnonzero(labels.confidence < FLAG_CONFIDENCE)
    assert {LAYOUT.names[m] for m in low} <= flagged  # low confidence is never silent


def test_nothing_to_label_flags_every_marker():
    _, _, dets, cams = scene()
    empty = {name: Detections.empty() for name in dets}
    labels = label_markers(empty, cams, LAYOUT)
    assert np.isnan(labels.uv_px).all() and (labels.confidence == 0).all()
    assert len(labels.flagged) == 56


def test_a_view_without_detections_is_an_input_error():
    _, _, dets, cams = scene()
    del dets["right"]
    with pytest.raises(InputError, match="right"):
        label_markers(dets, cams, LAYOUT)


# -- pass 2: the speaker's measured template ------------------------------------------------------------

def speaker_face(seed: int) -> np.ndarray:
    """The scene's speaker face in the head frame (what the build measures as the template)."""
    rng = np.random.default_rng(seed)
    return LAYOUT.neutral_mm * [1.04, 0.97, 1.0] + rng.normal(0, 0.5, (len(LAYOUT), 3))


@pytest.mark.parametrize("seed, yaw", [(1, -8.0), (2, 10.0), (4, -12.0)])
def test_pass_two_names_what_pass_one_missed_and_never_mislabels(seed, yaw):
    xyz, truth_uv, dets, cams = scene(seed=seed, yaw_deg=yaw, drop=4, clutter=20, jitter_px=0.2)
    first = label_markers(dets, cams, LAYOUT)
    second = relabel_markers(dets, cams, LAYOUT, SpeakerTemplate(speaker_face(seed)), first)
    correct1, _ = check_labels(first, truth_uv, tol_px=1.2)
    correct2, wrong2 = check_labels(second, truth_uv, tol_px=1.2)
    assert wrong2 == 0
    assert correct2 >= correct1
    assert correct2 >= np.isfinite(truth_uv[..., 0]).sum() - 12 - 2  # all but the dropped detections
    in3d = np.isfinite(second.xyz_mm).all(axis=1)
    assert np.linalg.norm(second.xyz_mm[in3d] - xyz[in3d], axis=1).max() < 0.5
    flagged = {f.marker for f in second.flagged}
    assert {LAYOUT.names[m] for m in np.flatnonzero(~in3d)} <= flagged


def test_pass_two_corrects_a_pass_one_swap_and_flags_it():
    xyz, truth_uv, dets, cams = scene(seed=3, yaw_deg=0.0)
    first = label_markers(dets, cams, LAYOUT)
    a, b = LAYOUT.names.index("lip_outer_upper_l4"), LAYOUT.names.index("lip_outer_upper_l3")
    first.uv_px[:, [a, b]] = first.uv_px[:, [b, a]]  # pass 1 swapped two neighbours in every view
    first.xyz_mm[[a, b]] = first.xyz_mm[[b, a]]
    second = relabel_markers(dets, cams, LAYOUT, SpeakerTemplate(speaker_face(3)), first)
    correct, wrong = check_labels(second, truth_uv)
    assert wrong == 0 and correct == np.isfinite(truth_uv[..., 0]).sum()
    reasons = {f.marker: f.text for f in second.flagged}
    assert "pass 1 named another blob" in reasons["lip_outer_upper_l4"]
    assert "pass 1 named another blob" in reasons["lip_outer_upper_l3"]


def test_pass_two_without_a_pose_keeps_pass_one():
    _, _, dets, cams = scene()
    first = label_markers(dets, cams, LAYOUT)
    first.xyz_mm[3:] = np.nan
    assert relabel_markers(dets, cams, LAYOUT, SpeakerTemplate(speaker_face(0)), first) is first


def test_speaker_template_is_the_median_and_fills_an_unmeasured_marker_from_its_neighbours():
    face = speaker_face(7)
    frames = [face + np.random.default_rng(i).normal(0, 0.05, face.shape) for i in range(5)]
    frames[0] = frames[0] + 8.0  # one unit badly labelled: the median ignores it
    philtrum = LAYOUT.names.index("lip_outer_philtrum")
    for f in frames:
        f[philtrum] = np.nan
    template, measured = speaker_template(frames, LAYOUT)
    assert not measured[philtrum] and measured.sum() == len(LAYOUT) - 1
    assert np.abs(template[measured] - face[measured]).max() < 0.2
    # the speaker's face is 4% wider and 3% shorter than the layout: the fill follows the neighbours
    assert (np.linalg.norm(template[philtrum] - face[philtrum])
            < np.linalg.norm(LAYOUT.neutral_mm[philtrum] - face[philtrum]))


def test_a_name_measured_on_another_markers_disc_is_not_the_template():
    # held-out h908: pass 1 put lip_inner_upper_l1 on lip_inner_lower_l1's disc (3.6 mm below, the
    # closed lips hiding the upper disc) in most units; the template's median had the two names on one
    # disc, and pass 2 then named every unit that way, unflagged
    face = speaker_face(7)
    upper, lower = LAYOUT.names.index("lip_inner_upper_l1"), LAYOUT.names.index("lip_inner_lower_l1")
    frames = [face + np.random.default_rng(i).normal(0, 0.05, face.shape) for i in range(5)]
    for f in frames[:3]:
        f[upper] = f[lower]
    template, measured = speaker_template(frames, LAYOUT)
    assert not measured[upper] and measured[lower]  # the disc stays with the name it fits
    assert np.linalg.norm(template[lower] - face[lower]) < 0.2
    # the upper name is filled from the layout and its neighbours, not left on the lower disc
    assert np.linalg.norm(template[upper] - face[upper]) < np.linalg.norm(template[upper] - face[lower])
    # right names are never taken for coincident ones
    assert measured.sum() == len(LAYOUT) - 1
    assert speaker_template([face.copy() for _ in range(3)], LAYOUT)[1].all()
    # the operator's layout.toml put the upper marker 1.1 mm above the lower one (h908): its position
    # cannot decide, the lip the disc sits in does
    moved = _layout_with({"lip_inner_upper_l1": LAYOUT.neutral_mm[lower] + [0.2, 1.05, 0.1]})
    _, measured = speaker_template(frames, moved)
    assert not measured[upper] and measured[lower]


def test_second_chance_ignores_a_neighbours_taken_blob_but_not_a_free_one():
    from pipelines.labeling.template import _assign_view

    # marker 0's template projection is 4.2 px off its blob (outside its 2 px gate); marker 1, 5.9 px
    # away, named its own blob 6 px from marker 0's projection (seed 71, lip_outer_upper_l4, front)
    proj = np.array([[0.0, 0.0], [5.9, 0.0], [30.0, 0.0]])
    blobs = np.array([[-4.2, 0.0], [6.0, 0.0], [30.1, 0.0]])
    pick, _ = _assign_view(proj, blobs, np.zeros(3, bool))
    assert pick.tolist() == [0, 1, 2]
    # a free blob as near as the neighbour's (nobody's) still makes marker 0's nearest blob unsure
    pick, _ = _assign_view(proj, np.vstack([blobs, [[-1.0, -6.0]]]), np.zeros(3, bool))
    assert pick.tolist() == [-1, 1, 2]


def _layout_with(moved: dict[str, np.ndarray]):
    """paper56 with some markers' approximate positions replaced (an operator's bad measurement)."""
    from dataclasses import replace

    markers = tuple(replace(m, xyz_mm=tuple(float(x) for x in moved[m.name])) if m.name in moved else m
                    for m in LAYOUT.markers)
    return replace(LAYOUT, markers=markers, roles=dict(LAYOUT.roles), _index={})


def test_a_name_the_layout_cannot_tell_from_its_neighbours_is_kept_and_flagged_confirm():
    xyz, truth_uv, dets, cams = scene(seed=3, yaw_deg=0.0)
    assert not [f for f in label_markers(dets, cams, LAYOUT).flagged if f.outcome == "confirm"]
    a, b = "lip_inner_lower_l1", "lip_middle_lower_l1"
    pa, pb = LAYOUT.neutral_mm[LAYOUT.index(a)], LAYOUT.neutral_mm[LAYOUT.index(b)]
    # the operator measured both at their midpoint: either naming fits the layout about as well
    layout = _layout_with({a: (pa + pb) / 2, b: (pa + pb) / 2})
    labels = label_markers(dets, cams, layout)
    confirm = {f.marker: f for f in labels.flagged if f.outcome == "confirm"}
    assert set(confirm) == {a, b}
    assert confirm[a].rival == b and confirm[b].rival == a
    assert confirm[a].value < CONFIRM_MARGIN_MM and "exchanging its name with lip_middle_lower_l1's" in confirm[a].text
    assert np.isfinite(labels.xyz_mm[[layout.index(a), layout.index(b)]]).all()  # kept, not dropped
    # pass 2 names from the speaker's template (measured from these names): the doubt stays
    second = relabel_markers(dets, cams, layout, SpeakerTemplate(speaker_face(3)), labels)
    assert {f.marker for f in second.flagged if f.outcome == "confirm"} == {a, b}
    assert LabelFlag.from_json(confirm[a].as_json()) == confirm[a]


def test_a_swap_pass_one_doubted_in_most_units_stays_flagged_when_the_template_agrees():
    # held-out h905: pass 1 named two upper-lip neighbours on each other's blob, "off_layout", in most
    # units; the template measured from those names carried the swap and pass 2 agreed, silently
    xyz, truth_uv, dets, cams = scene(seed=3, yaw_deg=0.0)
    a, b = LAYOUT.index("lip_outer_upper_l1"), LAYOUT.index("lip_outer_upper_l2")
    first = label_markers(dets, cams, LAYOUT)
    first.uv_px[:, [a, b]] = first.uv_px[:, [b, a]]
    first.xyz_mm[[a, b]] = first.xyz_mm[[b, a]]
    first.flagged += [LabelFlag(LAYOUT.names[m], "low_confidence", "off_layout", 3.3, 0.4) for m in (a, b)]
    template = speaker_face(3)
    template[[a, b]] = template[[b, a]]  # measured from the swapped names
    calm = label_markers(dets, cams, LAYOUT)  # a unit where pass 1 had no doubt
    share = name_doubt_share([first, first, calm], LAYOUT)
    assert share[a] == share[b] == pytest.approx(2 / 3)
    second = relabel_markers(dets, cams, LAYOUT, SpeakerTemplate(template, doubt_share=share), first)
    assert np.isfinite(second.uv_px[:, [a, b]]).all(axis=-1).sum() >= 4  # the names are kept ...
    assert check_labels(second, truth_uv)[1] > 0  # ... wrong, as the template says ...
    confirm = {f.marker: f for f in second.flagged if f.outcome == "confirm"}
    assert {LAYOUT.names[a], LAYOUT.names[b]} <= set(confirm)  # ... and the operator is asked
    assert confirm[LAYOUT.names[a]].rival == LAYOUT.names[b] and "67% of the units" in confirm[LAYOUT.names[a]].text
    # without the doubt (or below the share) the template's word stands, unflagged
    quiet = relabel_markers(dets, cams, LAYOUT, SpeakerTemplate(template, doubt_share=np.where(share > 0, 0.4, 0.0)),
                            first)
    assert not {LAYOUT.names[a], LAYOUT.names[b]} & {f.marker for f in quiet.flagged if f.outcome == "confirm"}
