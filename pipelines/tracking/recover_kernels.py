"""The bookkeeping at the head of re-acquisition and re-detection
(:func:`pipelines.tracking.ssd_recover.reacquire`, :func:`~pipelines.tracking.ssd_recover.redetect_lost`),
compiled (numba): which markers are unseen this frame, for how long, and which of them are due and
inside the frame enough to be looked for.  It had been two dozen small numpy operations a step
(docs/benchmarks.md, tenth round).
"""

from __future__ import annotations

import numpy as np

from pipelines.compiled import kernel
from pipelines.tracking.kernels import window_inside


@kernel
def reacquire_due(new_uv, wanted, has_anchor, unseen_for, guess, every_for, every, reach, width, height):
    """For K markers after following: ``seen (K,)`` (a finite ``new_uv``), the frames each wanted
    marker has been unseen (``unseen_for`` + 1, 0 once seen or not wanted), ``unseen (K,)`` (has an
    anchor, not seen) and the rows to search: unseen, due (unseen at most ``every_for`` frames, or a
    multiple of ``every``) and with the window of ``reach`` px around the rounded ``guess`` inside
    the ``width x height`` frame.  Returns seen, unseen_for, unseen, rows."""
    k = new_uv.shape[0]
    seen = np.empty(k, np.bool_)
    count = np.empty(k, np.int64)
    unseen = np.empty(k, np.bool_)
    rows = np.empty(k, np.int64)
    n = 0
    for m in range(k):
        seen[m] = np.isfinite(new_uv[m, 0]) and np.isfinite(new_uv[m, 1])
        count[m] = unseen_for[m] + 1 if wanted[m] and not seen[m] else 0
        unseen[m] = has_anchor[m] and not seen[m]
        if unseen[m] and (count[m] <= every_for or count[m] % every == 0):
            if window_inside(np.rint(guess[m, 0]), np.rint(guess[m, 1]), reach, width, height):
                rows[n] = m
                n += 1
    return seen, count, unseen, rows[:n].copy()


@kernel
def redetect_due(new_uv, wanted, guess, unseen_for, steps, every_for, every, reach, width, height):
    """For K markers after re-acquisition (:func:`pipelines.tracking.ssd_recover.redetect_lost`):
    ``seen (K,)`` (a finite ``new_uv``), the rows of the lost ones to look for (wanted, unseen, the
    window of ``reach`` px around the rounded ``guess`` inside the ``width x height`` frame, and due:
    unseen at most ``every_for`` frames, or on every ``every``-th of the run's ``steps``), and the
    rows of the other lost ones inside (rivals).  Returns seen, due rows, rival rows."""
    k = new_uv.shape[0]
    seen = np.empty(k, np.bool_)
    due = np.empty(k, np.int64)
    rivals = np.empty(k, np.int64)
    n_due = n_rivals = 0
    phase = steps % every == 0
    for m in range(k):
        seen[m] = np.isfinite(new_uv[m, 0]) and np.isfinite(new_uv[m, 1])
        if not wanted[m] or seen[m]:
            continue
        if not window_inside(np.rint(guess[m, 0]), np.rint(guess[m, 1]), reach, width, height):
            continue  # NaN or inf: not inside
        if unseen_for[m] <= every_for or phase:
            due[n_due] = m
            n_due += 1
        else:
            rivals[n_rivals] = m
            n_rivals += 1
    return seen, due[:n_due].copy(), rivals[:n_rivals].copy()
