"""The speaker's measured neutral template, the face pass 2 names every unit from (:mod:`.template`).

:func:`speaker_template`: each marker's median over the units' first frames (canonical head frame),
a never-measured marker filled from the layout moved like its measured neighbours; two names on one
disc are never both kept (:func:`coincident_names`).  :func:`name_doubt_share`: how often pass 1
doubted each name (pass 2 cannot settle a name the template carries from doubtful units).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from db.layout import Layout
from pipelines.labeling.naming import Labels
from pipelines.tracking.guides import LOWER_LIP, UPPER_LIP, lip_guide_groups

#: The pass-1 reasons that doubt the name itself (not a view or a measurement missing).
NAME_DOUBT_REASONS = ("off_layout", "ambiguous", "swap_margin")
#: Two names whose template positions are closer than this (mm) sit on one disc (a marker is 2-3 mm
#: across; no layout puts two so close).  On held-out capture
#: h908 pass 1 named lip_inner_upper_l1 on lip_inner_lower_l1's disc (3.6 mm below it on the closed
#: lips, where the upper disc merges with the lip line) in most units: the template had the two
#: names 0.2 mm apart, and pass 2 named the upper marker on the lower disc in every unit, unflagged.
COINCIDENT_MM = 1.0
#: An upper- and a lower-lip name of one ring on one disc: the disc is in the lip on whose side of the
#: ring's lip line it lies by more than COINCIDENT_SIDE_MM (mm; an inner-lip disc on the closed lips
#: is 1.5-2 mm from it).  The operator's layout.toml of h908 had put the two names
#: 1.1 mm apart, so their layout positions could not decide.
COINCIDENT_SIDE_MM = 0.3
#: Filling a never-measured marker: Gaussian-weighted (sigma, mm) mean offset of its measured
#: neighbours between the speaker's face and the layout.
FILL_SIGMA_MM = 6.0


def speaker_template(first_frames_mm: list[np.ndarray], layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """The speaker's neutral face from first frames already in the canonical head frame (each (K, 3),
    NaN = not measured): per-marker median.  Returns ``template_mm (K, 3)`` and ``measured (K,)``;
    a marker measured in no frame is the layout's position moved by its measured neighbours' mean
    offset from the layout (a smooth correction, not a measurement: ``measured`` is False).  So is a
    name that came out on another marker's disc (:func:`coincident_names`): the median of a name pass 1
    put on the wrong disc in most units is that disc."""
    k = len(layout)
    stack = np.stack(first_frames_mm) if first_frames_mm else np.full((1, k, 3), np.nan)
    counts = np.isfinite(stack).all(axis=-1).sum(axis=0)
    template = np.full((k, 3), np.nan)
    for m in np.flatnonzero(counts):
        rows = stack[:, m][np.isfinite(stack[:, m]).all(axis=1)]
        template[m] = np.median(rows, axis=0)
    measured = counts > 0
    measured &= ~coincident_names(template, measured, layout)
    layout_mm = layout.neutral_mm
    if measured.any() and not measured.all():
        d2 = ((layout_mm[~measured, None] - layout_mm[None, measured]) ** 2).sum(-1)
        w = np.exp(-d2 / (2 * FILL_SIGMA_MM ** 2))
        offset = (w @ (template[measured] - layout_mm[measured])) / np.maximum(w.sum(axis=1), 1e-9)[:, None]
        template[~measured] = layout_mm[~measured] + offset
    elif not measured.any():
        template = layout_mm.copy()
    return template, measured


def coincident_names(template_mm: np.ndarray, measured: np.ndarray, layout: Layout) -> np.ndarray:
    """(K,) True for one name of every pair of measured markers closer than :data:`COINCIDENT_MM` in
    the template: two names on one disc cannot both be right, and the speaker's template is what pass
    2 names every unit from.  The disc keeps the name of the lip it sits in: an upper- and a lower-lip
    name of one ring (:func:`pipelines.tracking.guides.lip_guide_groups`, the layout's group) go by
    the side of the ring's lip line the disc is on (the layout's positions may be as wrong as the
    name); otherwise the name farther from its own layout position is the wrong one."""
    k = len(layout)
    wrong = np.zeros(k, bool)
    idx = np.flatnonzero(measured & np.isfinite(template_mm).all(axis=1))
    if len(idx) < 2:
        return wrong
    off = np.linalg.norm(template_mm - layout.neutral_mm, axis=1)
    lip = lip_guide_groups(layout.names)
    for a, b in cKDTree(template_mm[idx]).query_pairs(COINCIDENT_MM):
        a, b = idx[a], idx[b]
        by_lip = _outside_its_lip(template_mm, idx, layout, lip, a, b)
        wrong[by_lip if by_lip is not None else (a if off[a] > off[b] else b)] = True
    return wrong


def _outside_its_lip(template_mm: np.ndarray, idx: np.ndarray, layout: Layout, lip: np.ndarray,
                     a: int, b: int) -> int | None:
    """Of an upper- and a lower-lip name of one ring (layout group) on one disc, the one whose lip the
    disc is not in: the disc above or below the ring's lip line, midway between the edges the ring's
    other measured (``idx``) upper and lower markers draw (linear in x between them, its corners on
    both), by more than COINCIDENT_SIDE_MM.  None when not such a pair or too near the line to call."""
    groups = np.array([mk.group for mk in layout.markers])
    if {lip[a], lip[b]} != {UPPER_LIP, LOWER_LIP} or groups[a] != groups[b]:
        return None
    ring = idx[(groups[idx] == groups[a]) & (idx != a) & (idx != b)]
    corners = ring[(lip[ring] != UPPER_LIP) & (lip[ring] != LOWER_LIP)]
    disc = 0.5 * (template_mm[a] + template_mm[b])
    edges = []
    for side in (UPPER_LIP, LOWER_LIP):
        pts = template_mm[np.concatenate([ring[lip[ring] == side], corners])]
        if len(pts) < 2:
            return None
        order = np.argsort(pts[:, 0], kind="stable")
        edges.append(np.interp(disc[0], pts[order, 0], pts[order, 1]))
    above = disc[1] - 0.5 * (edges[0] + edges[1])
    if abs(above) <= COINCIDENT_SIDE_MM:
        return None
    in_lip = UPPER_LIP if above > 0 else LOWER_LIP
    return b if lip[a] == in_lip else a


def name_doubt_share(first_labels: list[Labels], layout: Layout) -> np.ndarray:
    """(K,) the share of the units ``first_labels`` (each one unit's pass 1) in which a marker's name
    was doubtful (a flag of :data:`NAME_DOUBT_REASONS`); from ``template.TEMPLATE_DOUBT_SHARE`` on, the
    speaker's template cannot settle that name (:func:`relabel_markers` flags it "confirm")."""
    counts = np.zeros(len(layout))
    for labels in first_labels:
        for m in {f.marker for f in labels.flagged if f.reason in NAME_DOUBT_REASONS}:
            counts[layout.index(m)] += 1
    return counts / max(len(first_labels), 1)
