"""Several captures on a Dask cluster against one after another on local processes.

    .venv/bin/python bench/bench_cluster.py [CAPTURE] [--copies 4] [--workers 2]

Makes ``--copies`` copies of a capture (default: the committed sample_videos/) under different
names and builds them twice, each into a fresh working folder: one after another with
``--jobs WORKERS`` local processes (the peer: what a lab without a cluster does), then all at once
with ``workbench build`` handing the take jobs to a LocalCluster of ``--workers`` single-threaded
worker processes.  Prints both wall times, their ratio, and checks the databases agree.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dask.distributed import LocalCluster  # noqa: E402

from pipelines.build.pipeline import BuildSettings  # noqa: E402
from pipelines.build.several import BuildRequest, run_builds  # noqa: E402
from tests.helpers.compare import assert_same_h5  # noqa: E402


def copies(capture: Path, n: int, into: Path) -> list[Path]:
    out = []
    for i in range(n):
        dest = into / f"speaker_{i}"
        shutil.copytree(capture, dest, ignore=shutil.ignore_patterns("work"))
        out.append(dest)
    return out


def timed_builds(captures: list[Path], out: Path, settings: BuildSettings) -> float:
    requests = [BuildRequest(c, out / f"{c.name}.h5", out / "work" / c.name) for c in captures]
    t = time.perf_counter()
    outcomes = run_builds(requests, settings)
    seconds = time.perf_counter() - t
    failed = [o.error for o in outcomes if o.error]
    if failed:
        raise SystemExit(f"a build failed: {failed[0]}")
    return seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("capture", nargs="?", type=Path, default=ROOT / "sample_videos")
    ap.add_argument("--copies", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        captures = copies(args.capture, args.copies, tmp / "captures")
        local = timed_builds(captures, tmp / "local", BuildSettings(jobs=args.workers))
        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                          silence_logs=40) as cluster:
            at_once = timed_builds(captures, tmp / "cluster",
                                   BuildSettings(jobs=args.workers, scheduler=cluster.scheduler_address))
        for c in captures:
            assert_same_h5(tmp / "local" / f"{c.name}.h5", tmp / "cluster" / f"{c.name}.h5", ignore_attrs=("created",))
    print(f"{args.copies} captures of {args.capture.name}, {args.workers} workers")
    print(f"  one after another, --jobs {args.workers}: {local:7.1f} s")
    print(f"  at once on a LocalCluster:        {at_once:7.1f} s")
    print(f"  ratio (cluster / one after another): {at_once / local:.2f}; the databases agree")


if __name__ == "__main__":
    main()
