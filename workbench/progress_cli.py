"""The CLI side of the one progress mechanism (:mod:`db.progress`): tqdm bars on
stderr, one bar per stage label."""

from __future__ import annotations

import sys

from tqdm import tqdm


class TqdmProgress:
    """A :class:`db.progress.Progress` that draws a tqdm bar per stage.

    ``TqdmProgress(disable=True)`` reports nothing (``--quiet``)."""

    def __init__(self, disable: bool = False):
        self.disable = disable
        self._bar: tqdm | None = None
        self._stage: str | None = None

    def __call__(self, stage: str, done: int, total: int) -> None:
        if self.disable:
            return
        if stage != self._stage or self._bar is None:
            self.close()
            self._stage = stage
            self._bar = tqdm(total=total or None, desc=stage, file=sys.stderr, leave=True,
                             dynamic_ncols=True, mininterval=0.2)
        if total and self._bar.total != total:
            self._bar.total = total
        self._bar.n = done
        self._bar.refresh()
        if total and done >= total:
            self.close()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
            self._stage = None
