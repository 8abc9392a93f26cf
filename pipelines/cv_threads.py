"""OpenCV's worker threads, off while a stage makes many small OpenCV calls.

OpenCV runs each call's ``parallel_for_`` on its own thread pool, and the pool's workers keep spinning
for a while after every call.  The tracker makes hundreds of calls a frame on patches and crops a few
dozen pixels wide (block searches, flow on a crop, morphology on a re-detection box), too small to
gain from a second thread: on the sample the pool added ~0.75 ms of CPU on the other core to each
~1.9 ms tracking step and took nothing off the step (docs/benchmarks.md, seventh round).  That core
is the one the video decoder's own threads (FFmpeg's, not OpenCV's pool: unaffected) want.

:func:`single_threaded` sets OpenCV's thread count to 1 for the duration and restores it after the
last of any overlapping users (threads of one process share the setting); results are unchanged, as
OpenCV's parallel loops split work without changing what each output pixel or point computes.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import cv2

_lock = threading.Lock()
_users = 0
_saved = 0


@contextmanager
def single_threaded() -> Iterator[None]:
    """OpenCV's thread count is 1 inside; the count before the first overlapping user is restored
    when the last one leaves."""
    global _users, _saved
    with _lock:
        if _users == 0:
            _saved = cv2.getNumThreads()
            cv2.setNumThreads(1)
        _users += 1
    try:
        yield
    finally:
        with _lock:
            _users -= 1
            if _users == 0:
                cv2.setNumThreads(_saved)
