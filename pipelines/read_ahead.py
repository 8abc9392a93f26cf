"""Decode ahead: a video's frames produced by a background thread while the caller works on the
previous ones.

A tracking step and the decoding of the next frame need not wait for each other: OpenCV's video
read and colour conversion release Python's lock, so a thread decoding up to
``READ_AHEAD_FRAMES`` frames ahead runs on the other core while the tracker's step holds this one.
On the sample this raised tracking throughput by 9-14 % (the two commits in turn) once OpenCV's own
worker pool no longer spun on that core (:mod:`pipelines.cv_threads`; docs/benchmarks.md, seventh
round).  The thread needs Python's lock after each OpenCV call, so the tracker's compiled kernels
release it while they run (``nogil``, held by tests/pipelines/test_kernels_release_gil.py): while
they held it, the thread decoded at the steps' pace (tenth round).  Memory stays bounded: at most
``READ_AHEAD_FRAMES`` frames wait in the queue.

The frames and their order are exactly those of the source iterator; an error raised while
producing them is raised to the caller at the point of the stream where it happened.
"""

from __future__ import annotations

import queue
import sys
import threading
from collections.abc import Iterator
from typing import TypeVar

from pipelines.heap import keep_freed_memory

T = TypeVar("T")

#: Frames decoded ahead at most (memory: this many frames wait; 4 covers a step's jitter).
READ_AHEAD_FRAMES = 4
_END = object()


class _Failed:
    def __init__(self, error: BaseException):
        self.error = error


def read_ahead(items: Iterator[T], depth: int = READ_AHEAD_FRAMES) -> ReadAhead[T]:
    """What ``items`` yields, in order, produced by a background thread at most ``depth`` items ahead;
    the thread starts now, so the first items are being made while the caller still works on
    something else.  ``items`` runs (and is closed, when it is a generator) in that thread only;
    :meth:`ReadAhead.close` stops the thread after the item it is producing."""
    return ReadAhead(items, depth)


class ReadAhead(Iterator[T]):
    """The iterator :func:`read_ahead` returns (see there)."""

    def __init__(self, items: Iterator[T], depth: int):
        keep_freed_memory()  # items made in one thread and freed in another (pipelines.heap)
        self._out: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._done = False
        self._worker = threading.Thread(target=_produce, args=(items, self._out, self._stop), name="read-ahead",
                                        daemon=True)  # holds the queue, not this iterator: dropped, it closes
        self._worker.start()

    def __del__(self) -> None:
        if not hasattr(self, "_worker"):  # its thread never started
            return
        if sys.is_finalizing():  # daemon threads no longer run: waiting for one would never end
            self._stop.set()
            return
        self.close()

    def __next__(self) -> T:
        if self._done:
            raise StopIteration
        item = self._out.get()
        if item is _END:
            self.close()
            raise StopIteration
        if isinstance(item, _Failed):
            self.close()
            raise item.error
        return item

    def close(self) -> None:
        """Stop the thread (after the item it is producing) and wait for it: ``items`` is closed then."""
        self._done = True
        self._stop.set()
        while self._worker.is_alive():  # free a producer blocked on a full queue, then let it finish
            try:
                while True:
                    self._out.get_nowait()
            except queue.Empty:
                pass
            self._worker.join(0.01)


def _produce(items: Iterator, out: queue.Queue, stop: threading.Event) -> None:
    """The thread of a :class:`ReadAhead`: ``items`` into ``out`` until they end or ``stop`` is set."""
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
