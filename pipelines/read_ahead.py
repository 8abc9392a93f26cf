"""Decode ahead: a video's frames produced by a background thread while the caller works on the
previous ones.

A tracking step and the decoding of the next frame need not wait for each other: OpenCV's video
read, colour conversion and resize release Python's lock, so a thread decoding up to
``READ_AHEAD_FRAMES`` frames ahead runs on the other core while the tracker's step holds this one.
On the sample this raised tracking throughput by 9-14 % (the two commits in turn) once OpenCV's own
worker pool no longer spun on that core (:mod:`pipelines.cv_threads`; docs/benchmarks.md, seventh round).  Memory stays
bounded: at most ``READ_AHEAD_FRAMES`` frames wait in the queue.

The frames and their order are exactly those of the source iterator; an error raised while
producing them is raised to the caller at the point of the stream where it happened.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from typing import TypeVar

T = TypeVar("T")

#: Frames decoded ahead at most (memory: this many frames wait; 4 covers a step's jitter).
READ_AHEAD_FRAMES = 4
_END = object()


class _Failed:
    def __init__(self, error: BaseException):
        self.error = error


def read_ahead(items: Iterator[T], depth: int = READ_AHEAD_FRAMES) -> Iterator[T]:
    """Yield what ``items`` yields, in order, produced by a background thread at most ``depth`` items
    ahead.  ``items`` runs (and is closed, when it is a generator) in that thread only; closing this
    iterator early stops the thread after the item it is producing."""
    out: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def produce() -> None:
        try:
            for item in items:
                out.put(item)
                if stop.is_set():
                    return
            out.put(_END)
        except BaseException as error:  # handed to the consumer, raised there
            out.put(_Failed(error))
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                close()

    worker = threading.Thread(target=produce, name="read-ahead", daemon=True)
    worker.start()
    try:
        while True:
            item = out.get()
            if item is _END:
                return
            if isinstance(item, _Failed):
                raise item.error
            yield item
    finally:
        stop.set()
        while worker.is_alive():  # free a producer blocked on a full queue, then let it finish
            try:
                while True:
                    out.get_nowait()
            except queue.Empty:
                pass
            worker.join(0.01)
