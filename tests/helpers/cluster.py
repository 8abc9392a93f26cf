"""A Dask LocalCluster for the tests, and jobs that misbehave the way a real cluster's do.

The jobs are module-level functions so a Dask worker (another process) can import them by name.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

from db.errors import InputError


@contextmanager
def local_cluster(workers: int = 2):
    """A LocalCluster of ``workers`` worker processes of one thread each; yields its address.  Its
    dashboard takes a free port: with None distributed still asked for 8787, which two test
    processes' clusters at once fight over (a UserWarning under ``make test``)."""
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                      silence_logs=40) as cluster:
        yield cluster.scheduler_address


def square(x: int) -> int:
    return x * x


def refuse(x: int) -> int:
    """Bad input on the worker: an InputError like any step's."""
    raise InputError(f"piece {x} refuses: fix its input")


def die_once(x: int, flag_dir: str) -> tuple[int, int]:
    """The first time a piece runs, its worker process dies mid-piece (as a machine that loses power);
    the retry finishes.  Returns (x, this worker's process id)."""
    flag = Path(flag_dir) / f"started-{x}"
    if not flag.exists():
        flag.write_text(str(os.getpid()))
        os._exit(1)
    return x, os.getpid()
