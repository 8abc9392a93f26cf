"""How long does opening a whole viseme database take?

Builds a paper-sized database in a temporary folder (105 units of ~25 frames x 56 markers, 408
phones, 3 cameras), then times :func:`db.reader.read_database` (validation included) against the
peer: plain h5py reading every dataset of the same file into numpy, no checks, no records.
Median of repeats.  Target: under 100 ms for the whole database.

    .venv/bin/python bench/bench_db_read.py [--repeats 15]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from db.reader import read_database  # noqa: E402
from db.records import (  # noqa: E402
    CameraRecord,
    Database,
    PhoneRow,
    Provenance,
    UnitRecord,
    VisemeRow,
)
from db.writer import write_database  # noqa: E402

#: NOTES.md section 1: 105 visemes, one unit each; 408 phones; 56 markers.
N_UNITS, N_PHONES, N_MARKERS = 105, 408, 56
#: Frames per unit: about a second of speech at 25 fps, varied around 25.
FRAMES_LOW, FRAMES_HIGH = 18, 33
TARGET_MS = 100.0


def paper_sized_database(seed: int = 0) -> Database:
    """A synthetic database with the paper's sizes (values are random, shapes are real)."""
    rng = np.random.default_rng(seed)
    names = tuple(f"m{i:02d}" for i in range(N_MARKERS))
    units = {}
    for i in range(N_UNITS):
        n = int(rng.integers(FRAMES_LOW, FRAMES_HIGH + 1))
        xyz = rng.normal(0, 30, (n, N_MARKERS, 3))
        xyz[rng.random((n, N_MARKERS)) < 0.02] = np.nan
        importance = rng.random(n)
        importance[[0, -1]] = 1.0
        name = f"u{i:03d}"
        units[name] = UnitRecord(
            name, f"V{i:03d}", "U1", "U2", xyz, xyz + 5.0, importance, rng.random((n, N_MARKERS)),
            rng.random((n, N_MARKERS)),
            Provenance((f"units/{name}/front.mp4",), ("0" * 64,), '{"mask_px": 9}', "0.1.0"))
    cams = {c: CameraRecord(c, np.eye(3) * 800, np.zeros(5), np.eye(3), np.zeros(3), (1280, 720), 0.2)
            for c in ("front", "left", "right")}
    phones = [PhoneRow(f"p{i:03d}", "b", "a", f"V{i % N_UNITS:03d}") for i in range(N_PHONES)]
    visemes = [VisemeRow(f"V{i:03d}", f"u{i:03d}") for i in range(N_UNITS)]
    return Database("BENCH", 25.0, "paper56", names, rng.normal(0, 30, (N_MARKERS, 3)), cams, units,
                    phones, visemes, {}, None, "0.1.0", "2025-01-01T00:00:00+00:00")


def read_plain_h5py(path: Path) -> dict[str, np.ndarray]:
    """The peer: every dataset into numpy with h5py, nothing else."""
    out: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return out


def median_ms(fn, repeats: int) -> tuple[float, float]:
    """Median wall-clock and median CPU time of ``fn()`` in ms (CPU time is steadier on a busy machine)."""
    fn()  # warm the OS cache and imports
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - t0) * 1000.0)
        cpu.append((time.process_time() - c0) * 1000.0)
    return statistics.median(wall), statistics.median(cpu)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = write_database(paper_sized_database(), Path(tmp) / "bench.h5")
        size_mb = path.stat().st_size / 1e6
        ours, ours_cpu = median_ms(lambda: read_database(path), args.repeats)
        peer, peer_cpu = median_ms(lambda: read_plain_h5py(path), args.repeats)
    print(f"database: {N_UNITS} units x {FRAMES_LOW}-{FRAMES_HIGH} frames x {N_MARKERS} markers, "
          f"{N_PHONES} phones, {size_mb:.1f} MB")
    print(f"read_database (validated records): {ours:6.1f} ms wall, {ours_cpu:6.1f} ms CPU, median of "
          f"{args.repeats} (target < {TARGET_MS:.0f} ms)")
    print(f"plain h5py, every dataset:         {peer:6.1f} ms wall, {peer_cpu:6.1f} ms CPU")
    print(f"ratio read_database / plain h5py:  {ours / peer:.2f} wall, {ours_cpu / peer_cpu:.2f} CPU")
    return 0 if ours < TARGET_MS else 1


if __name__ == "__main__":
    sys.exit(main())
