"""The one way a step runs independent pieces of work in parallel processes, with progress.

:func:`run_jobs` calls ``job(*args)`` for every ``args`` tuple, in up to ``jobs`` worker processes
(forked: the job and its arguments must be importable module-level functions and picklable
values), reports ``progress(stage, done, total)`` as pieces complete, and returns the results in the
order of the arguments.  With ``jobs <= 1`` (or one piece) everything runs here, in order, and a
job that takes a ``progress`` keyword is given the caller's (``pass_progress``), so its own frame
loop reports inside the step.  A worker's exception is raised here, as the first one to complete.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from db.progress import Progress, silent


def run_jobs(job: Callable[..., Any], arguments: Sequence[tuple], jobs: int, stage: str,
             progress: Progress = silent, pass_progress: bool = False) -> list[Any]:
    """``[job(*args) for args in arguments]`` in ``jobs`` processes; see the module docstring."""
    total = len(arguments)
    results: list[Any] = [None] * total
    if jobs <= 1 or total <= 1:
        for i, args in enumerate(arguments):
            progress(stage, i, total)
            results[i] = job(*args, progress=progress) if pass_progress else job(*args)
        progress(stage, total, total)
        return results
    progress(stage, 0, total)
    with ProcessPoolExecutor(max_workers=min(jobs, total)) as pool:
        futures = {pool.submit(job, *args): i for i, args in enumerate(arguments)}
        for done, fut in enumerate(as_completed(futures), start=1):
            results[futures[fut]] = fut.result()
            progress(stage, done, total)
    return results
