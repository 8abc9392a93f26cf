"""The state machine of one SSD tracking run (one video, one direction): seed on the start frame,
then per frame: predict, follow (:mod:`pipelines.tracking.ssd_follow`), identity check, find unseen
markers again (:mod:`pipelines.tracking.ssd_recover`), carry the predictions.  The options and the
method are described in :mod:`pipelines.tracking.ssd`; the thresholds live in
:mod:`pipelines.tracking.ssd_params`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from db.errors import InputError
from pipelines.tracking import flow_kernels as fk
from pipelines.tracking import flow_pyramid as fp
from pipelines.tracking import patches as pt
from pipelines.tracking import step_kernels as sk
from pipelines.tracking.base import FrameRange, Track2D, TrackStatus
from pipelines.tracking.guides import ANY_GROUP, GUIDE_NEIGHBOURS, guide_order
from pipelines.tracking.identity import SAME_BLOB_FRACTION, all_apart, resolve_conflicts
from pipelines.tracking.ssd_follow import follow, quick_match
from pipelines.tracking.ssd_params import (
    FLOW_LEVELS,
    FLOW_MAX_CORRECTION,
    FLOW_WIN_PX,
    GUIDE_DIRECTION_MIN_PX,
    MAX_GUIDE_ACROSS,
    MAX_GUIDE_DEVIATION,
    MAX_GUIDE_STILL,
    MAX_RING_ALLOWANCE,
    MIN_GUIDES,
    MIN_WEIGHT_SIGMA_PX,
    VELOCITY_DAMPING,
    WEIGHT_SIGMA_FRACTION,
    ring_limit,
)
from pipelines.tracking.ssd_recover import reacquire, recentre, redetect_lost

#: Statuses whose uv is a measurement, as a lookup table over the status codes.
_SEEN = np.zeros(256, bool)
_SEEN[[TrackStatus.SEED, TrackStatus.TRACKED, TrackStatus.REACQUIRED]] = True
#: How far around the markers and their guesses the flow can look, px (before the largest accepted
#: correction is added): the half window on the coarsest pyramid level in full-resolution pixels,
#: with 4 coarse pixels for the pyramid filters.
FLOW_WINDOW_REACH_PX = (FLOW_WIN_PX // 2 + 4) * 2**FLOW_LEVELS

__all__ = ["Run", "check_complete", "jumped"]


def check_complete(track: Track2D, frames: FrameRange, video_path: str | Path, done: int) -> None:
    """InputError when not even the start frame could be decoded."""
    if done == 0:
        raise InputError(f"video {video_path} has no frame {frames.start}: it may be truncated; record it again")


def jumped(disp_px: np.ndarray, motion_px: np.ndarray, diameter_px: float) -> np.ndarray:
    """(K,) bool: a lip marker's frame displacement ``disp_px (K, 2)`` left its guides' mean motion
    ``motion_px (K, 2)``: by more than ``MAX_GUIDE_DEVIATION`` diameters (the inner lip outruns the
    middle lip when the mouth opens), or by more than ``MAX_GUIDE_ACROSS`` across that motion; guides
    slower than ``GUIDE_DIRECTION_MIN_PX`` give no direction: then the whole deviation may be at most
    ``MAX_GUIDE_STILL`` diameters.  NaN: False.  Compiled: :func:`step_kernels.jumped`."""
    return sk.jumped(np.ascontiguousarray(disp_px, np.float64), np.ascontiguousarray(motion_px, np.float64),
                     float(diameter_px), *_JUMP_LIMITS)


#: :func:`jumped`'s thresholds, in the compiled kernels' order.
_JUMP_LIMITS = (MAX_GUIDE_DEVIATION, MAX_GUIDE_ACROSS, GUIDE_DIRECTION_MIN_PX, MAX_GUIDE_STILL)
#: Status codes as plain integers for the compiled kernels.
_CONFLICT, _LOST = int(TrackStatus.CONFLICT), int(TrackStatus.LOST)


class Run:
    """The state of one tracking run (one video, one direction)."""

    def __init__(self, tracker, uv0: np.ndarray, guide_groups: np.ndarray, expected: np.ndarray | None = None,
                 diameter_px: float | None = None):
        self.t = tracker
        self.o = tracker.options
        self.given_diameter_px = diameter_px  # in the frames' px (None: measured on the seed)
        self.half = tracker.mask_px // 2
        self.search_half = tracker.search_px // 2
        self.has_seed = np.isfinite(uv0).all(axis=1)
        # has_anchor: a template to match (the seed's look, or a re-detected blob's); wanted: followed
        # or looked for (seeded, or expected at a place without a seed)
        self.expected = np.zeros(len(uv0), bool) if expected is None else np.isfinite(expected).all(axis=1)
        self.expected &= ~self.has_seed
        self.has_anchor = self.has_seed.copy()
        self.wanted = self.has_seed | self.expected
        self.uv = uv0.copy() if self.o["subpixel"] else np.rint(uv0)
        k = len(uv0)
        self.status = np.where(self.has_seed, TrackStatus.SEED,
                               np.where(self.expected, TrackStatus.OCCLUDED, TrackStatus.NONE)).astype(np.uint8)
        self.conf = self.has_seed.astype(np.float64)
        self.vel = np.zeros((k, 2))
        self.coast_vel = np.zeros((k, 2))  # an unseen marker's own (damped) velocity
        self.unseen_for = np.zeros(k, int)  # frames since last seen
        self.steps = 0  # frames tracked after the start frame (the phase of periodic look-ups)
        self.lost_in_conflict = np.zeros(k, bool)
        start = self.uv.copy()
        if expected is not None:
            start[self.expected] = expected[self.expected]
        self.pred = start.copy()  # where an unseen marker is expected
        self.guides, self.guide_ok = guide_order(start, guide_groups)  # same-lip neighbours, nearest first
        self.on_a_lip = np.asarray(guide_groups) != ANY_GROUP  # moves with its guides (the jump check)
        self.lip_rows = np.flatnonzero(self.on_a_lip)

    # --- start frame -------------------------------------------------------------------------
    def seed(self, gray: np.ndarray) -> None:
        self.prev_gray = gray
        view = pt.FrameView(gray)
        s = self.has_seed
        diam = self.given_diameter_px
        if diam is None:
            diam = float(np.nanmedian(pt.estimate_diameter(view, self.uv[s])))
        self.diameter = float(np.clip(diam, 2.0, 4.0 * self.half))
        sigma = max(WEIGHT_SIGMA_FRACTION * self.diameter, MIN_WEIGHT_SIGMA_PX)
        self.weights = pt.gaussian_weights(self.half, sigma) if self.o["subpixel"] else None
        self.fit_weights = pt.gaussian_weights(self.half, sigma)
        # the same tables as the compiled stages take them, made once a run, not once a step
        self.unit_fit_weights = pt.unit_weights(self.fit_weights)
        self.search_weights = pt.search_weights(self.weights, self.half)
        self.prior_weights = np.ascontiguousarray(self.fit_weights, np.float64)
        uv_safe = np.where(s[:, None], self.uv, 0.0)
        self.anchor_raw = view.sample(uv_safe, self.half)
        self.anchor = pt.template_model(self.anchor_raw, self.fit_weights)
        contrast, ring = pt.marker_appearance(view, uv_safe, self.diameter)
        self.seed_contrast = np.maximum(contrast, 1e-3)
        # an expected marker the first frame could not show sits on something dark (the closed lips'
        # line): it may be followed there once found
        self.ring_limit = np.where(self.expected, MAX_RING_ALLOWANCE, ring_limit(ring))
        inside = view.inside(uv_safe, self.half)
        self._mark(s & ~inside, TrackStatus.LOST)

    # --- every later frame -------------------------------------------------------------------
    def step(self, gray: np.ndarray) -> None:
        """Track one more frame ``gray (H, W) uint8``: updates ``uv``, ``status``, ``conf``."""
        o = self.o
        self.steps += 1
        old_uv = self.uv.copy()
        prev = pt.FrameView(self.prev_gray)
        old_seen, act, guess = sk.step_start(self.uv, self.status, _SEEN, self.vel, self.pred, VELOCITY_DAMPING,
                                             bool(o["predict"]))
        view = pt.FrameView(gray)
        quick = None
        if o["predict"] and len(act):
            # the fast path at the constant-velocity guess first: a marker it settles needs no flow
            flow = act
            if o["subpixel"] and o["drift_control"]:
                quick = quick_match(self, view, guess[act], act)
                flow = act[~quick.done]
            if len(flow):
                guess[flow] = self._flow_prediction(gray, guess[flow], flow)
        self.prev_gray = gray
        new_uv = np.full_like(self.uv, np.nan)
        status = self.status.copy()
        conf = np.zeros(len(self.uv))
        cost = np.full(len(self.uv), np.inf)
        if len(act):
            uv, st, cf, cs = follow(self, view, prev, old_uv, guess[act], act, quick)
            new_uv[act], status[act], conf[act], cost[act] = uv, st, cf, cs
        if o["identity_check"] and not all_apart(new_uv, SAME_BLOB_FRACTION * self.diameter):
            keep = resolve_conflicts(new_uv, cost, SAME_BLOB_FRACTION * self.diameter)
            clash = np.isfinite(new_uv).all(axis=1) & ~keep
            new_uv[clash], status[clash], conf[clash] = np.nan, TrackStatus.CONFLICT, 0.0
        if o["occlusion"]:
            if o["predict"]:  # judge and look for unseen markers where their own lip went this frame
                guess = self._lip_prediction(old_uv, old_seen, guess, new_uv, status, conf)
            reacquire(self, view, guess, new_uv, status, conf)
            if o["redetect"]:
                redetect_lost(self, gray, view, guess, new_uv, status, conf)
        seen_now = np.isfinite(new_uv).all(axis=1)
        if o["recentre"] and o["subpixel"]:
            recentre(self, view, new_uv, seen_now)
        self._carry_predictions(new_uv, old_uv, old_seen, status)
        self.uv, self.status, self.conf = new_uv, status, conf

    def _lip_prediction(self, old_uv: np.ndarray, old_seen: np.ndarray, guess: np.ndarray, new_uv: np.ndarray,
                        status: np.ndarray, conf: np.ndarray) -> np.ndarray:
        """Where each lip-group marker should be after this frame's motion of its seen same-lip guides
        (:mod:`pipelines.tracking.guides`): last position + their mean displacement, (K, 2) px; ``guess``
        for ``ANY_GROUP`` markers and with fewer than ``MIN_GUIDES`` guides seen.  A followed lip marker
        that moved unlike its guides (:func:`jumped`) jumped onto another blob: it is made LOST (in
        place) and looked for again at this prediction; the others are checked once more without it (a
        jump must not guide them).  A marker in a conflict coasts (see :meth:`_carry_predictions`): its
        neighbour is the other track.  Compiled: :func:`step_kernels.lip_prediction`."""
        if len(self.lip_rows) == 0:
            return guess
        return sk.lip_prediction(old_uv, old_seen, guess, new_uv, status, conf, self.pred, self.lip_rows, self.guides,
                                 self.guide_ok, GUIDE_NEIGHBOURS, self.lost_in_conflict, self.on_a_lip, self.diameter,
                                 MIN_GUIDES, _CONFLICT, _LOST, *_JUMP_LIMITS)

    def _flow_prediction(self, gray: np.ndarray, fallback: np.ndarray, index: np.ndarray) -> np.ndarray:
        """Where the seen markers ``index (N,)`` went: pyramidal Lucas-Kanade with a window much larger
        than a marker (it sees the lip contour around it, so a fast-moving row of identical markers is
        not mistaken for the next row); ``fallback (N, 2)`` (constant velocity) where it fails.  Runs on
        the part of the frames that the flow windows of every pyramid level can reach
        (``FLOW_WINDOW_REACH_PX`` plus the largest accepted correction around the markers and their
        guesses; origin on the coarsest level's grid)."""
        reach = FLOW_WINDOW_REACH_PX + FLOW_MAX_CORRECTION * self.search_half
        h, w = gray.shape
        x0, y0, x1, y1, pts, init = fk.flow_crop(self.uv[index], fallback, reach, 2**FLOW_LEVELS, w, h)
        out, ok = fp.crop_flow(self.prev_gray, gray, (x0, y0, x1, y1), pts, init)
        return fk.flow_result(out, ok, x0, y0, fallback, FLOW_MAX_CORRECTION * self.search_half)

    def _carry_predictions(self, new_uv: np.ndarray, old_uv: np.ndarray, old_seen: np.ndarray,
                           status: np.ndarray) -> None:
        """The velocities (displacement of a marker seen in both frames, 0 for one seen now only, kept
        while unseen) and the unseen markers' predictions: they move with the mean motion of their
        seen neighbours when at least ``MIN_GUIDES`` of them are seen, else with their own last
        velocity, damped every frame.  A marker lost in a conflict coasts on its own velocity: its
        neighbourhood holds the very track it ran into (two markers passing each other move apart,
        not together).  Compiled: :func:`step_kernels.carry`."""
        self.vel, self.coast_vel, self.pred, self.lost_in_conflict = sk.carry(
            new_uv, old_uv, old_seen, status, self.vel, self.coast_vel, self.pred, self.lost_in_conflict, self.guides,
            self.guide_ok, GUIDE_NEIGHBOURS, MIN_GUIDES, _CONFLICT, VELOCITY_DAMPING)

    def _mark(self, mask: np.ndarray, status: TrackStatus) -> None:
        self.uv[mask], self.status[mask], self.conf[mask] = np.nan, status, 0.0
