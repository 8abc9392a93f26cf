"""The state machine of one SSD tracking run (one video, one direction): seed on the start frame,
then per frame: follow (fast alignment or eq. 1 block matching, drift control), identity check,
re-acquisition, re-centring, predictions.  The options and the method are described in
:mod:`pipelines.tracking.ssd`; the thresholds are here.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from db.errors import InputError
from pipelines.tracking import patches as pt
from pipelines.tracking.base import FrameRange, Track2D, TrackStatus
from pipelines.tracking.guides import ANY_GROUP, guide_order, guided_motion
from pipelines.tracking.identity import SAME_BLOB_FRACTION, resolve_conflicts
from pipelines.tracking.redetect import BOX_MARGIN_PX, LIP_BOX_MARGIN_PX, redetect

#: A match is rejected (LOST) above this normalized residual to the anchor (NCC below 0.82).
MAX_RESIDUAL = 0.6
#: A match whose darkness is below this fraction of the seed's is OCCLUDED.
MIN_CONTRAST_RATIO = 0.45
#: A match at least this fraction of the seed's darkness gets the full contrast term of the confidence.
FULL_CONTRAST_RATIO = 0.8
#: Re-acquisition is stricter: residual at most this, darkness at least this fraction of the seed's.
REACQUIRE_MAX_RESIDUAL = 0.45
REACQUIRE_MIN_CONTRAST_RATIO = 0.6
#: Motion prior on the SSD (normalized) when choosing a match: + (offset / scale)^2, with scale
#: ``TRACK_PRIOR_FRACTION * b/2`` when tracking and ``REACQUIRE_PRIOR_PX`` when re-acquiring.
TRACK_PRIOR_FRACTION = 1.0
REACQUIRE_PRIOR_PX = 4.0
#: Marker-likeness: a match whose surrounding ring is darker than this fraction (see
#: ``patches.marker_appearance``) is LOST (it slid onto an edge); re-acquisition needs at most the
#: second, and must be nearer its own prediction than REACQUIRE_OWNERSHIP times any other lost one's.
MAX_RING_FRACTION = 0.5
REACQUIRE_MAX_RING_FRACTION = 0.35
REACQUIRE_OWNERSHIP = 0.9
#: Confidence of a marker found again as a detection (no template confirms it; ours).
REDETECT_CONFIDENCE = 0.5
#: Re-acquisition is tried every frame for the first REACQUIRE_EVERY_FRAME_FOR frames a marker is
#: unseen, then every REACQUIRE_EVERY frames (a long-hidden marker costs little).
REACQUIRE_EVERY_FRAME_FOR = 4
REACQUIRE_EVERY = 3
#: Fast path: a marker whose anchor template aligns at the prediction within QUICK_MAX_SHIFT_PX and
#: with a residual of at most QUICK_MAX_RESIDUAL skips the block search (most markers, most frames).
QUICK_MAX_SHIFT_PX = 2.0
QUICK_MAX_RESIDUAL = 0.3
#: Drift control keeps the anchor alignment when it lands within this of the previous-template one (px).
DRIFT_AGREE_PX = 0.75
#: Confidence factor for a match that drift control could not confirm.
FALLBACK_CONFIDENCE = 0.7
#: Re-centring on the darkness centroid only for markers with no other track within
#: ``RECENTRE_CLEARANCE * diameter + RECENTRE_RING_PX`` (the centroid's background ring would see it),
#: and only when the centroid lies within ``RECENTRE_MAX_SHIFT_PX`` of the template match.
RECENTRE_CLEARANCE = 1.0
RECENTRE_RING_PX = 3.0
RECENTRE_MAX_SHIFT_PX = 1.0
#: Prediction of a seen marker: pyramidal Lucas-Kanade flow of a FLOW_WIN_PX window (FLOW_LEVELS levels),
#: started at the constant-velocity guess.
FLOW_WIN_PX = 31
FLOW_LEVELS = 2
#: A flow prediction farther than this many half search blocks from the constant-velocity guess is wild.
FLOW_MAX_CORRECTION = 3.0
#: Constant-velocity prediction: next = now + this * (now - before).
VELOCITY_DAMPING = 0.8
#: Gaussian weight sigma on the marker, as a fraction of its diameter (at least MIN_WEIGHT_SIGMA_PX).
WEIGHT_SIGMA_FRACTION = 0.6
MIN_WEIGHT_SIGMA_PX = 2.0
#: An unseen marker's prediction follows its guides (``pipelines.tracking.guides``) when at least this
#: many are seen, else its own damped velocity.
MIN_GUIDES = 2
#: A followed marker whose frame displacement differs from its guides' mean by more than this many
#: diameters jumped onto another blob (ours: neighbouring discs are 1.4-1.7 diameters apart; the
#: inner lip outruns the middle lip by up to ~0.5 diameter per frame when the mouth opens).
MAX_GUIDE_DEVIATION = 1.0
#: Frames between progress reports.
PROGRESS_EVERY = 10


def match_confidence(residual: np.ndarray, contrast_ratio: np.ndarray) -> np.ndarray:
    """Confidence in [0, 1] of a match from its normalized residual and its darkness relative to the
    seed's: ``(1 - (residual / MAX_RESIDUAL)^2)`` times a ramp from 0 at ``MIN_CONTRAST_RATIO`` to 1 at
    ``FULL_CONTRAST_RATIO``."""
    r_term = np.clip(1.0 - (np.asarray(residual) / MAX_RESIDUAL) ** 2, 0.0, 1.0)
    c_term = (np.asarray(contrast_ratio) - MIN_CONTRAST_RATIO) / (FULL_CONTRAST_RATIO - MIN_CONTRAST_RATIO)
    return r_term * np.clip(c_term, 0.0, 1.0)


def check_complete(track: Track2D, frames: FrameRange, video_path: str | Path, done: int) -> None:
    if done == 0:
        raise InputError(f"video {video_path} has no frame {frames.start}: it may be truncated; record it again")


class Run:
    """The state of one tracking run (one video, one direction)."""

    def __init__(self, tracker, uv0: np.ndarray, guide_groups: np.ndarray):
        self.t = tracker
        self.o = tracker.options
        self.half = tracker.mask_px // 2
        self.search_half = tracker.search_px // 2
        self.has_seed = np.isfinite(uv0).all(axis=1)
        self.uv = uv0.copy() if self.o["subpixel"] else np.rint(uv0)
        k = len(uv0)
        self.status = np.where(self.has_seed, TrackStatus.SEED, TrackStatus.NONE).astype(np.uint8)
        self.conf = self.has_seed.astype(np.float64)
        self.vel = np.zeros((k, 2))
        self.coast_vel = np.zeros((k, 2))  # an unseen marker's own (damped) velocity
        self.unseen_for = np.zeros(k, int)  # frames since last seen
        self.lost_in_conflict = np.zeros(k, bool)
        self.pred = self.uv.copy()  # where an unseen marker is expected
        self.guides, self.guide_ok = guide_order(uv0, guide_groups)  # same-lip neighbours, nearest first
        self.on_a_lip = np.asarray(guide_groups) != ANY_GROUP  # moves with its guides (the jump check)

    # --- start frame -------------------------------------------------------------------------
    def seed(self, gray: np.ndarray) -> None:
        self.prev_gray = gray
        view = pt.FrameView(gray, self.uv, self._margin())
        s = self.has_seed
        diam = self.t.marker_diameter_px
        if diam is None:
            diam = float(np.nanmedian(pt.estimate_diameter(view, self.uv[s])))
        self.diameter = float(np.clip(diam, 2.0, 4.0 * self.half))
        sigma = max(WEIGHT_SIGMA_FRACTION * self.diameter, MIN_WEIGHT_SIGMA_PX)
        self.weights = pt.gaussian_weights(self.half, sigma) if self.o["subpixel"] else None
        self.fit_weights = pt.gaussian_weights(self.half, sigma)
        uv_safe = np.where(s[:, None], self.uv, 0.0)
        self.prev_templates = view.sample(uv_safe, self.half)
        self.anchor_raw = self.prev_templates.copy()
        self.anchor = pt.template_model(self.anchor_raw, self.fit_weights)
        self.seed_contrast = np.maximum(pt.marker_appearance(view, uv_safe, self.diameter)[0], 1e-3)
        inside = view.inside(uv_safe, self.half)
        self._mark(s & ~inside, TrackStatus.LOST)

    # --- every later frame -------------------------------------------------------------------
    def step(self, gray: np.ndarray) -> None:
        old_uv, old_seen = self.uv.copy(), self._seen()
        if self.o["predict"]:
            guess = np.where(old_seen[:, None], self.uv + VELOCITY_DAMPING * self.vel, self.pred)
            guess[old_seen] = self._flow_prediction(gray, guess[old_seen], old_seen)
        else:
            guess = np.where(old_seen[:, None], self.uv, self.pred)
        self.prev_gray = gray
        view = pt.FrameView(gray, np.vstack([guess, old_uv]), self._margin())
        new_uv = np.full_like(self.uv, np.nan)
        status = self.status.copy()
        conf = np.zeros(len(self.uv))
        cost = np.full(len(self.uv), np.inf)
        act = np.flatnonzero(old_seen)
        if len(act):
            uv, st, cf, cs = self._follow(view, guess[act], act)
            new_uv[act], status[act], conf[act], cost[act] = uv, st, cf, cs
        if self.o["identity_check"]:
            keep = resolve_conflicts(new_uv, cost, SAME_BLOB_FRACTION * self.diameter)
            clash = np.isfinite(new_uv).all(axis=1) & ~keep
            new_uv[clash], status[clash], conf[clash] = np.nan, TrackStatus.CONFLICT, 0.0
        if self.o["occlusion"]:
            if self.o["predict"]:  # judge and look for unseen markers where their own lip went this frame
                guess = self._lip_prediction(old_uv, old_seen, guess, new_uv, status, conf)
                view = self._covering(view, gray, guess, old_uv)
            self._reacquire(view, guess, new_uv, status, conf)
            if self.o["redetect"]:
                self._redetect(gray, view, guess, new_uv, status, conf)
        seen_now = np.isfinite(new_uv).all(axis=1)
        if self.o["recentre"] and self.o["subpixel"]:
            self._recentre(view, new_uv, seen_now)
        both = seen_now & old_seen
        disp = np.where(both[:, None], new_uv - old_uv, np.nan)
        self.vel = np.where(both[:, None], disp, np.where(seen_now[:, None], 0.0, self.vel))
        self._carry_predictions(new_uv, seen_now, disp, status)
        self.uv, self.status, self.conf = new_uv, status, conf
        if seen_now.any():
            safe = np.where(seen_now[:, None], new_uv, 0.0)
            fresh = view.sample(safe, self.half)
            self.prev_templates[seen_now] = fresh[seen_now]

    def _lip_prediction(self, old_uv: np.ndarray, old_seen: np.ndarray, guess: np.ndarray, new_uv: np.ndarray,
                        status: np.ndarray, conf: np.ndarray) -> np.ndarray:
        """Where each lip-group marker should be after this frame's motion of its seen same-lip guides
        (:mod:`pipelines.tracking.guides`): last position + their mean displacement, (K, 2) px; ``guess``
        for ``ANY_GROUP`` markers and with fewer than ``MIN_GUIDES`` guides seen.  A followed lip marker
        that moved more than ``MAX_GUIDE_DEVIATION`` diameters unlike its guides jumped onto another
        blob: it is made LOST (in place) and looked for again at this prediction."""
        for _ in range(2):  # once more without the jumps: they must not guide the others
            seen = np.isfinite(new_uv).all(axis=1)
            both = seen & old_seen
            disp = np.where(both[:, None], new_uv - old_uv, np.nan)
            motion, counts = guided_motion(disp, self.guides, self.guide_ok)
            # a marker in a conflict coasts (see _carry_predictions): its neighbour is the other track
            guided = (counts >= MIN_GUIDES) & ~self.lost_in_conflict & (status != TrackStatus.CONFLICT)
            off = np.linalg.norm(disp - motion, axis=1) > MAX_GUIDE_DEVIATION * self.diameter
            jump = both & guided & self.on_a_lip & off
            if not jump.any():
                break
            new_uv[jump], status[jump], conf[jump] = np.nan, TrackStatus.LOST, 0.0
        base = np.where(old_seen[:, None], old_uv, self.pred)
        use = guided & self.on_a_lip & np.isfinite(base).all(axis=1)
        return np.where(use[:, None], base + motion, guess)

    def _covering(self, view: pt.FrameView, gray: np.ndarray, guess: np.ndarray, old_uv: np.ndarray) -> pt.FrameView:
        """``view``, or a new one when a prediction moved outside what it covers."""
        g = guess[np.isfinite(guess).all(axis=1)]
        h, w = view.img.shape
        m = self._margin()
        if len(g) == 0 or ((g >= [view.x0 + m, view.y0 + m]) & (g <= [view.x0 + w - m, view.y0 + h - m])).all():
            return view
        return pt.FrameView(gray, np.vstack([guess, old_uv]), m)

    def _flow_prediction(self, gray: np.ndarray, fallback: np.ndarray, seen: np.ndarray) -> np.ndarray:
        """Where the seen markers went: pyramidal Lucas-Kanade with a window much larger than a marker
        (it sees the lip contour around it, so a fast-moving row of identical markers is not mistaken for
        the next row); ``fallback`` (constant velocity) where it fails."""
        pts = self.uv[seen].reshape(-1, 1, 2).astype(np.float32)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03)
        out, ok, _ = cv2.calcOpticalFlowPyrLK(self.prev_gray, gray, pts, fallback.reshape(-1, 1, 2).astype(np.float32),
                                              winSize=(FLOW_WIN_PX, FLOW_WIN_PX), maxLevel=FLOW_LEVELS,
                                              criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        out = out.reshape(-1, 2).astype(np.float64)
        good = ok.ravel().astype(bool) & np.isfinite(out).all(axis=1)
        good &= np.linalg.norm(out - fallback, axis=1) <= FLOW_MAX_CORRECTION * self.search_half  # not wild
        return np.where(good[:, None], out, fallback)

    def _follow(self, view: pt.FrameView, guess: np.ndarray, act: np.ndarray):
        """Eq. 1 for the markers seen in the previous frame (+ our refinements).  Returns new uv (A, 2),
        status (A,), confidence (A,), identity cost (A,)."""
        n = len(act)
        status = np.full(n, TrackStatus.TRACKED, np.uint8)
        centre = np.rint(guess)
        inside = view.inside(centre, self.half + self.search_half)
        uv = np.full((n, 2), np.nan)
        conf = np.zeros(n)
        cost = np.full(n, np.inf)
        status[~inside] = TrackStatus.LOST
        i = np.flatnonzero(inside)
        if len(i) == 0:
            return uv, status, conf, cost
        tmpl = self.prev_templates[act[i]]
        found = np.empty((len(i), 2))
        res, factor = np.zeros(len(i)), np.ones(len(i))
        done = np.zeros(len(i), bool)  # settled by the fast path
        anchor = tuple(a[act[i]] for a in self.anchor)
        if self.o["subpixel"] and self.o["predict"] and self.o["drift_control"]:
            # fast path: the anchor template aligns right at the prediction (no search, no drift)
            quick, res_q = pt.refine_translation(view, guess[i], anchor, self.fit_weights,
                                                 max_shift_px=QUICK_MAX_SHIFT_PX)
            done = res_q <= QUICK_MAX_RESIDUAL
            found[done], res[done] = quick[done], res_q[done]
        s_ = np.flatnonzero(~done)
        if len(s_):  # eq. 1: block matching of the previous-frame template over the search block
            surface = pt.ssd_search(view, centre[i[s_]], tmpl[s_], self.search_half, self.weights)
            choose = None
            if self.o["predict"]:
                choose = pt.motion_prior(surface, tmpl[s_], self.fit_weights, self.search_half * TRACK_PRIOR_FRACTION)
            offset, _, _ = pt.surface_minimum(surface, self.o["subpixel"], choose)
            found[s_] = centre[i[s_]] + offset
        if not self.o["subpixel"]:  # eq. 1 exactly: integer positions, residual for information only
            prev_model = pt.template_model(tmpl, self.fit_weights)
            res = pt.normalized_residual(view.sample(found, self.half), prev_model[0], self.fit_weights)
            uv[i], conf[i], cost[i] = found, np.clip(1.0 - res / MAX_RESIDUAL, 0.0, 1.0), res
            status[i[~view.inside(found, self.half)]] = TrackStatus.LOST
            uv[status == TrackStatus.LOST] = np.nan
            return uv, status, conf, cost
        redo = ~done  # refine against the previous-frame template unless the anchor confirms
        if self.o["drift_control"] and len(s_):
            anchored, res_a = pt.refine_translation(view, found[s_], tuple(a[s_] for a in anchor), self.fit_weights)
            agree = (np.linalg.norm(anchored - found[s_], axis=1) <= DRIFT_AGREE_PX) & (res_a <= MAX_RESIDUAL)
            found[s_[agree]], res[s_[agree]] = anchored[agree], res_a[agree]
            redo[s_[agree]] = False
            factor[s_[~agree]] = FALLBACK_CONFIDENCE
        if redo.any():
            r = np.flatnonzero(redo)
            prev_model = pt.template_model(tmpl[r], self.fit_weights)
            found[r], res_p = pt.refine_translation(view, found[r], prev_model, self.fit_weights)
            res[r] = res_p  # unconfirmed by the anchor: judged frame to frame (appearance may change)
        ok = view.inside(found, self.half)
        contrast, ring = pt.marker_appearance(view, np.where(ok[:, None], found, 0.0), self.diameter)
        ratio = contrast / self.seed_contrast[act[i]]
        c = factor * self._confidence(res, ratio)
        st = np.full(len(i), TrackStatus.TRACKED, np.uint8)
        if self.o["occlusion"]:
            st[(res > MAX_RESIDUAL) | (ring > MAX_RING_FRACTION)] = TrackStatus.LOST
            st[ratio < MIN_CONTRAST_RATIO] = TrackStatus.OCCLUDED
        st[~ok] = TrackStatus.LOST
        good = st == TrackStatus.TRACKED
        uv[i[good]], conf[i[good]], cost[i[good]] = found[good], c[good], res[good]
        status[i] = st
        return uv, status, conf, cost

    def _reacquire(self, view: pt.FrameView, guess: np.ndarray, new_uv: np.ndarray, status: np.ndarray,
                   conf: np.ndarray) -> None:
        """Search for every unseen marker near its prediction with its anchor template; accept a strict
        match that no other track holds (status REACQUIRED)."""
        unseen = self.has_seed & ~np.isfinite(new_uv).all(axis=1)
        self.unseen_for = np.where(unseen, self.unseen_for + 1, 0)
        due = (self.unseen_for <= REACQUIRE_EVERY_FRAME_FOR) | (self.unseen_for % REACQUIRE_EVERY == 0)
        centre = np.rint(guess)
        cand = np.flatnonzero(unseen & due & view.inside(centre, self.half + self.search_half))
        if len(cand) == 0:
            return
        surface = pt.ssd_search(view, centre[cand], self.anchor_raw[cand], self.search_half, self.weights)
        prior = pt.motion_prior(surface, self.anchor_raw[cand], self.fit_weights, REACQUIRE_PRIOR_PX)
        offset, _, _ = pt.surface_minimum(surface, True, prior)
        coarse = centre[cand] + offset
        ratio, ring = pt.marker_appearance(view, coarse, self.diameter)  # cheap screen before refining
        keep = (ratio / self.seed_contrast[cand] >= MIN_CONTRAST_RATIO) & (ring <= MAX_RING_FRACTION)
        cand, coarse = cand[keep], coarse[keep]
        if len(cand) == 0:
            return
        anchor = tuple(a[cand] for a in self.anchor)
        found, res = pt.refine_translation(view, coarse, anchor, self.fit_weights)
        ok = view.inside(found, self.half)
        ratio, ring = pt.marker_appearance(view, np.where(ok[:, None], found, 0.0), self.diameter)
        ratio = ratio / self.seed_contrast[cand]
        ok &= (res <= REACQUIRE_MAX_RESIDUAL) & (ratio >= REACQUIRE_MIN_CONTRAST_RATIO)
        ok &= ring <= REACQUIRE_MAX_RING_FRACTION  # a marker-like island, not an edge
        seen = np.isfinite(new_uv).all(axis=1)
        for j in np.flatnonzero(ok)[np.argsort(res[ok])]:
            others = new_uv[seen]
            if len(others) and np.min(np.linalg.norm(others - found[j], axis=1)) < self.diameter:
                continue
            k = cand[j]
            rivals = np.delete(np.where(unseen[:, None], guess, np.nan), k, axis=0)  # other lost markers
            d_rival = np.nanmin(np.linalg.norm(rivals - found[j], axis=1), initial=np.inf)
            if not np.linalg.norm(found[j] - guess[k]) < REACQUIRE_OWNERSHIP * d_rival:
                continue  # nearer to where another lost marker is expected: not clearly this one
            new_uv[k], status[k], conf[k] = found[j], TrackStatus.REACQUIRED, self._confidence(res[j], ratio[j])
            seen[k] = True

    def _redetect(self, gray: np.ndarray, view: pt.FrameView, guess: np.ndarray, new_uv: np.ndarray,
                  status: np.ndarray, conf: np.ndarray) -> None:
        """Lost markers no template matches any more, found again as detections near their prediction
        (:func:`pipelines.tracking.redetect.redetect`); the blob's look becomes the marker's new anchor."""
        lost = self.has_seed & ~np.isfinite(new_uv).all(axis=1)
        lost = np.flatnonzero(lost & view.inside(np.nan_to_num(np.rint(guess), nan=-1e6), self.half + self.search_half))
        if len(lost) == 0:
            return
        margin = LIP_BOX_MARGIN_PX if self.on_a_lip.any() else BOX_MARGIN_PX  # see redetect.py
        found = redetect(gray, guess[lost], new_uv[np.isfinite(new_uv).all(axis=1)], self.diameter, margin)
        hit = np.isfinite(found).all(axis=1)
        if not hit.any():
            return
        k, uv = lost[hit], found[hit]
        new_uv[k], status[k], conf[k] = uv, TrackStatus.REACQUIRED, REDETECT_CONFIDENCE
        self.anchor_raw[k] = view.sample(uv, self.half)
        self.anchor = pt.template_model(self.anchor_raw, self.fit_weights)
        self.seed_contrast[k] = np.maximum(pt.marker_appearance(view, uv, self.diameter)[0], 1e-3)

    def _recentre(self, view: pt.FrameView, new_uv: np.ndarray, seen: np.ndarray) -> None:
        """Move isolated markers (no other track within ``RECENTRE_CLEARANCE``) onto their darkness
        centroid; a centroid more than ``RECENTRE_MAX_SHIFT_PX`` away is not trusted."""
        idx = np.flatnonzero(seen)
        if len(idx) == 0:
            return
        pts = new_uv[idx]
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        iso = idx[d.min(axis=1) > RECENTRE_CLEARANCE * self.diameter + RECENTRE_RING_PX]
        iso = iso[view.inside(new_uv[iso], self.diameter / 2 + RECENTRE_RING_PX + 1)]
        if len(iso) == 0:
            return
        cen = pt.darkness_centroid(view, new_uv[iso], self.diameter)
        near = np.linalg.norm(cen - new_uv[iso], axis=1) <= RECENTRE_MAX_SHIFT_PX
        new_uv[iso[near]] = cen[near]

    # --- helpers -----------------------------------------------------------------------------
    def _confidence(self, residual: np.ndarray, ratio: np.ndarray) -> np.ndarray:
        return match_confidence(residual, ratio)

    def _carry_predictions(self, new_uv: np.ndarray, seen_now: np.ndarray, disp: np.ndarray,
                           status: np.ndarray) -> None:
        """Unseen markers' predictions move with the mean motion of their seen neighbours when at least
        ``MIN_GUIDES`` of them are seen, else with their own last velocity, damped every frame.  A marker
        lost in a conflict coasts on its own velocity: its neighbourhood holds the very track it ran into
        (two markers passing each other move apart, not together)."""
        mean, counts = guided_motion(disp, self.guides, self.guide_ok)
        coast = self.coast_vel * VELOCITY_DAMPING
        just_lost = self._seen() & ~seen_now
        self.lost_in_conflict = np.where(just_lost, status == TrackStatus.CONFLICT, self.lost_in_conflict)
        guided = (counts >= MIN_GUIDES) & ~self.lost_in_conflict
        motion = np.where(guided[:, None], mean, coast)
        last = np.where(self._seen()[:, None], self.uv, self.pred)
        self.pred = np.where(seen_now[:, None], new_uv, last + motion)
        self.coast_vel = np.where(seen_now[:, None], self.vel, coast)

    def _seen(self) -> np.ndarray:
        return np.isfinite(self.uv).all(axis=1) & np.isin(self.status, (1, 2, 3))

    def _mark(self, mask: np.ndarray, status: TrackStatus) -> None:
        self.uv[mask], self.status[mask], self.conf[mask] = np.nan, status, 0.0

    def _margin(self) -> int:
        return self.half + self.search_half + 4
