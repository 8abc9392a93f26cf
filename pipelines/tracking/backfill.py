"""Fill a track's gaps backward: where a marker was unseen and then found (again), it is tracked back
from the frame where it was found.

An inner-upper-lip disc on the closed lips is invisible to the detector on a unit's first frame (the
lip line joins it), so the forward run only finds it once the lips part (:class:`SSDTracker
<pipelines.tracking.SSDTracker>`'s ``expected_uv_px``); a disc lost for a few frames as the lips move
is found again the same way.  From that frame on its look is known, and frame-to-frame matching can
follow it back through the gap, where the forward run had nothing to match.  :func:`backfill` runs
the tracker backward from the frame that ends the latest gap, seeded with every marker the forward run
saw there (the others guide and compete, as forward).  That run also fills an earlier gap whose end
lies within the run's reach and whose marker the forward run saw on every frame from that end up to
the run's start (the run follows it back over those frames first), reaching further back for it; the
gaps left get their own runs, latest first.  Taking a gap lengthens a run by fewer frames than the
gap's own run would take.  On the sample capture's build this makes 107 backward runs over 1007
frames where one run per frame ending a gap made 228 over 1783 (1.7 times the 1062 forward frames;
most gaps reach back to the first frame: inner-lip discs found as the lips part).  The positions are
taken only

- for the markers whose gaps the run fills, only inside those gaps;
- where the position is a measurement of the backward run (seed, tracked, re-acquired);
- where no other marker's forward track lies within ``SAME_BLOB_FRACTION`` of a diameter (two tracks
  never sit on one blob).

A filled frame is a measurement like any other (its status and confidence are the backward run's);
nothing is interpolated.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from db.progress import silent
from pipelines.detection.detect import TYPICAL_DIAMETER_PX
from pipelines.tracking.base import KeptFrames, Track2D, TrackRequest
from pipelines.tracking.identity import SAME_BLOB_FRACTION


def gaps(track: Track2D) -> list[tuple[int, int, int]]:
    """``(marker, first unseen row, row where it is seen again)`` for every run of unseen frames that a
    measured frame ends (a gap at the start counts; one at the end does not: nothing to track back from)."""
    seen = track.seen
    out = []
    for k in range(seen.shape[1]):
        s = seen[:, k]
        start = None
        for r, v in enumerate(s):
            if not v and start is None:
                start = r
            elif v and start is not None:
                out.append((k, start, r))
                start = None
    return out


def backfill(tracker, video_path: str | Path, forward: Track2D, request: TrackRequest | None = None,
             markers: list[int] | tuple[int, ...] | None = None) -> Track2D:
    """``forward`` (a forward run, made with ``request``: its guide groups and working height are the
    backward runs'; None = none, as recorded) with its gaps tracked backward (see the module
    docstring); only the gaps of ``markers`` (indices; None = every marker's).  Returns a new
    :class:`Track2D`; ``forward`` itself when there is no gap to fill."""
    found = gaps(forward)
    if markers is not None:
        wanted = {int(m) for m in markers}
        found = [g for g in found if g[0] in wanted]
    if not found:
        return forward
    out = Track2D(forward.uv_px.copy(), forward.confidence.copy(), forward.status.copy(), forward.first_frame,
                  dict(forward.settings))
    diameter = float(forward.settings.get("marker_diameter_px") or TYPICAL_DIAMETER_PX)
    others = np.where(forward.seen[..., None], forward.uv_px, np.nan)  # (F, K, 2) forward measurements
    seen = forward.seen
    todo = sorted(found, key=lambda g: -g[2])  # latest gap end first
    groups, height, kept = ((None, None, None) if request is None
                            else (request.guide_groups, request.work_height_px, request.kept_frames))
    while todo:
        mine, todo = _one_run(todo, seen)
        end = mine[0][2]
        seed = np.where(seen[end][:, None], forward.uv_px[end], np.nan)
        stop = min(a for _, a, _ in mine)
        first = forward.first_frame
        back = tracker.track(video_path, TrackRequest(seed, first + end, -1, first + stop - 1, guide_groups=groups,
                                                      work_height_px=height, kept_frames=kept))
        for k, a, b in mine:
            rows = np.arange(a, b)
            rows = rows[back.seen[rows - stop, k]]
            if not len(rows):
                continue
            uv = back.uv_px[rows - stop, k]
            near = np.linalg.norm(np.delete(others[rows], k, axis=1) - uv[:, None], axis=-1)
            clear = ~(np.nan_to_num(near, nan=np.inf) < SAME_BLOB_FRACTION * diameter).any(axis=1)
            rows = rows[clear]
            out.uv_px[rows, k] = back.uv_px[rows - stop, k]
            out.confidence[rows, k] = back.confidence[rows - stop, k]
            out.status[rows, k] = back.status[rows - stop, k]
    return out


def track_filled(tracker, video_path: str | Path, start_uv_px: np.ndarray, guide_groups: np.ndarray | None = None,
                 markers: list[int] | tuple[int, ...] | None = None, progress=silent, **request) -> Track2D:
    """``tracker.track(video_path, TrackRequest(start_uv_px, guide_groups=..., **request), progress)``
    (``request``: the other :class:`~pipelines.tracking.base.TrackRequest` fields by name), and for a
    forward run of the SSD tracker its gaps (of ``markers``; None = all) tracked backward
    (:func:`backfill`), on the frames the forward run kept (:class:`~pipelines.tracking.base.KeptFrames`).
    LK is the plain comparison tracker and a backward run has no forward fill:
    both are returned as run."""
    asked = TrackRequest(start_uv_px, guide_groups=guide_groups, **request)
    fills = asked.direction > 0 and getattr(tracker, "name", "") == "ssd"
    if fills and asked.kept_frames is None:
        asked = replace(asked, kept_frames=KeptFrames())  # the backward runs take the forward run's frames
    result = tracker.track(video_path, asked, progress)
    if fills:
        result = backfill(tracker, video_path, result, asked, markers=markers)
    return result


def _one_run(todo: list[tuple[int, int, int]], seen: np.ndarray) -> tuple[list, list]:
    """The gaps one backward run fills, and the gaps left.  ``todo`` ``(marker, first row, end row)``
    latest end first; ``seen (F, K)``.  The run starts where the first gap ends and fills the gaps
    ending there; it also fills an earlier gap whose marker the forward run saw on every row from the
    gap's end to the run's start, when that end lies inside the run's reach (so the run gets no longer
    than the gap's own run would have been)."""
    end = todo[0][2]
    mine = [g for g in todo if g[2] == end]
    rest = [g for g in todo if g[2] != end]
    stop = min(a for _, a, _ in mine)
    grown = True
    while grown:
        take = [g for g in rest if g[2] >= stop and seen[g[2]:end + 1, g[0]].all()]
        grown = bool(take)
        mine += take
        rest = [g for g in rest if g not in take]
        stop = min(a for _, a, _ in mine)
    return mine, rest
