"""Accuracy and speed of ``workbench build`` against the synthetic speaker's ground truth.

    .venv/bin/python bench/bench_build.py [CAPTURE ...] [--set heldout|dev] [--jobs N]
                                          [--tracker ssd|lk] [--work DIR] [--table]

For each capture (default: the committed sample_videos/; pass captures made with
``workbench sample OUT --seed S`` for unseen seeds, or ``--set heldout`` for the held-out speakers of
``bench/label_sets.py``) it builds the database into a temporary folder (``--work DIR``: into
``DIR/<capture name>``, kept, so a second run redoes only what changed) and prints, against ``truth.h5``:

- 3D marker error (world frame): median and 95th percentile, mm; the same for the points made from
  exactly two views and from three; and after one rigid alignment of the whole capture to the truth
  (the error of the shape, without the gauge error of the front camera's own frame);
- markers left NaN: share of marker-frames that at least two cameras see;
- points made with a view that, by the truth, does not see the marker (hidden by the lip, or turned
  away: what the build's edge-on test, docs/geometry.md, tries to leave out), and their 95th percentile;
- identity swaps: measured points nearer another marker's true position than their own, split into
  the silent ones and those of a marker the build flagged "confirm" in that take (the operator is
  asked to look), with the markers that swapped;
- the per-point uncertainty the database stores: median, and the share of points whose error is
  within twice it (about 95 % for an honest one-sigma figure);
- the database's markers (canonical head frame, after head-motion removal) against the truth in the
  synthetic speaker's head frame, after one rigid alignment of the whole capture (the two frames are
  defined differently): what synthesis reads;
- rigid markers after normalization: RMS deviation from their mean position, mm;
- camera centre (mm) and rotation (deg) error of the calibration;
- the labeling's flags: how many marker names the build asks the operator to confirm;
- build wall time and peak RSS, and the ratio of the build time to decoding every video once
  (the peer: what just reading the capture costs).

``--table`` ends with one markdown row per capture (the docs/benchmarks.md tables).
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from db.reader import read_database  # noqa: E402
from pipelines.build.pipeline import BuildSettings, run_build  # noqa: E402
from pipelines.build.take_steps import TrackerSettings  # noqa: E402
from pipelines.build.work_files import StoredLabels, StoredPoints, TakeFiles  # noqa: E402
from pipelines.capture.video import iter_frames  # noqa: E402
from pipelines.capture.workspace import Workspace  # noqa: E402
from pipelines.geometry.cameras import rotation_angle_deg  # noqa: E402
from pipelines.geometry.normalization import rigid_fit  # noqa: E402


def decode_seconds(capture: Path) -> float:
    t = time.perf_counter()
    for video in sorted(capture.rglob("*.mp4")):
        if "work" in video.relative_to(capture).parts:
            continue
        for _ in iter_frames(video):
            pass
    return time.perf_counter() - t


def _swaps(raw: np.ndarray, truth: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """(N, K) bool: the measured point is nearer another marker's true position than its own."""
    d = np.linalg.norm(raw[:, :, None] - truth[:, None], axis=-1)  # (N, K, K)
    own = np.take_along_axis(d, np.arange(d.shape[1])[None, :, None], axis=2)[..., 0]
    other = np.nanmin(np.where(np.eye(d.shape[1], dtype=bool), np.inf, d), axis=2)
    return ok & (other < own)


def _take_work(ws: Workspace, kind: str, name: str) -> tuple[np.ndarray | None, set[str]]:
    """The views each point of a take was made from (C, F, K) (None without points.npz) and the
    markers its labels ask the operator to confirm."""
    files = TakeFiles(ws.take_dir(kind[:-1], name))
    views = StoredPoints.load(ws, files.points).used if files.points.exists() else None
    confirm = set()
    if files.labels().exists():
        confirm = {f.marker for f in StoredLabels.load(ws, files.labels()).labels.flagged if f.outcome == "confirm"}
    return views, confirm


def measure(capture: Path, jobs: int, tracker: str, work_height: int | None = None, work: Path | None = None) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        root = work / capture.name if work is not None else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        out = root / "S.h5"
        t = time.perf_counter()
        report = run_build(capture, out, work_dir=root / "work",
                           settings=BuildSettings(tracker=TrackerSettings(tracker), jobs=jobs,
                                                  work_height_px=work_height))
        build_s = time.perf_counter() - t
        db = read_database(out)
        ws = Workspace(root / "work")
        work_files = {(kind, name): _take_work(ws, kind, name)
                      for kind, takes in (("units", db.units), ("sentences", db.sentences)) for name in takes}
    errs, by_views, nan_visible, visible2, measured, rigid_dev = [], {2: [], 3: []}, 0, 0, 0, []
    swaps, flagged_swaps, swapped = 0, 0, Counter()
    unc, within, blind = [], [], []
    pairs, head_pairs = [], []  # (measured, true) points: gauge-free figures
    rigid = np.asarray(db.layout_rigid, bool)
    names = list(db.layout_names)
    with h5py.File(capture / "truth.h5", "r") as f:
        for kind, takes in (("units", db.units), ("sentences", db.sentences)):
            for name, rec in takes.items():
                truth = f[f"{kind}/{name}/xyz_world_mm"][()]
                visible = f[f"{kind}/{name}/visible"][()]
                vis2 = visible.sum(axis=0) >= 2
                ok = np.isfinite(rec.raw_xyz_mm[..., 0])
                e = np.linalg.norm(rec.raw_xyz_mm - truth, axis=-1)
                errs.append(e[ok])
                used, confirm = work_files[(kind, name)]
                if used is not None:
                    views = used.sum(axis=0)
                    for v in by_views:
                        by_views[v].append(e[ok & (views == v)])
                    if used.shape == visible.shape:
                        blind.append((e[ok], (used & ~visible).any(axis=0)[ok]))
                u = rec.uncertainty_mm
                has_u = ok & np.isfinite(u)
                unc.append(u[has_u])
                within.append(e[has_u] <= 2 * u[has_u])
                pairs.append((rec.raw_xyz_mm[ok], truth[ok]))
                canon = np.isfinite(rec.xyz_mm[..., 0])
                head_pairs.append((rec.xyz_mm[canon], f[f"{kind}/{name}/xyz_head_mm"][()][canon]))
                visible2 += vis2.sum()
                nan_visible += (vis2 & ~ok).sum()
                measured += ok.sum()
                sw = _swaps(rec.raw_xyz_mm, truth, ok)
                for k in np.flatnonzero(sw.any(axis=0)):
                    if names[k] in confirm:
                        flagged_swaps += int(sw[:, k].sum())
                    else:
                        swaps += int(sw[:, k].sum())
                        swapped[f"{name}:{names[k]}"] += int(sw[:, k].sum())
                head = rec.xyz_mm[:, rigid][:, np.isfinite(rec.xyz_mm[:, rigid, 0]).any(axis=0)]
                rigid_dev.append(np.linalg.norm(head - np.nanmean(head, axis=0), axis=-1).ravel())
        cams = {}
        for name, cam in db.cameras.items():
            R, t = f[f"cameras/{name}/R"][()], f[f"cameras/{name}/t_mm"][()]
            cams[name] = (float(np.linalg.norm(-cam.R.T @ cam.t_mm + R.T @ t)), rotation_angle_deg(R, cam.R))
    err = np.concatenate(errs)

    # the world is the front camera as calibrated: one rigid motion of the whole reconstruction (the
    # gauge) separates "the front camera's frame is off" from "the shape is off"
    def after_one_rigid_fit(point_pairs: list) -> np.ndarray:
        src, dst = (np.concatenate(a) for a in zip(*point_pairs))
        R, t, _ = rigid_fit(src, dst)
        return np.linalg.norm(src @ np.asarray(R).T + np.asarray(t) - dst, axis=-1)

    def pct(a: list, q: float) -> float:
        a = np.concatenate(a) if a else np.zeros(0)
        return float(np.percentile(a, q)) if a.size else float("nan")

    aligned, head = after_one_rigid_fit(pairs), after_one_rigid_fit(head_pairs)
    dev = np.concatenate(rigid_dev)
    dev = dev[np.isfinite(dev)]
    within_all = np.concatenate(within) if within else np.zeros(0, bool)
    blind_e = np.concatenate([b[0] for b in blind]) if blind else np.zeros(0)
    blind_m = np.concatenate([b[1] for b in blind]) if blind else np.zeros(0, bool)
    return {
        "median_mm": float(np.median(err)), "p95_mm": float(np.percentile(err, 95)),
        "two_view_median_mm": pct(by_views[2], 50), "two_view_p95_mm": pct(by_views[2], 95),
        "three_view_p95_mm": pct(by_views[3], 95),
        "two_view_points": int(sum(a.size for a in by_views[2])),
        "aligned_median_mm": float(np.median(aligned)), "aligned_p95_mm": float(np.percentile(aligned, 95)),
        "head_median_mm": float(np.median(head)), "head_p95_mm": float(np.percentile(head, 95)),
        "nan_of_visible": nan_visible / max(visible2, 1), "swaps": swaps, "flagged_swaps": flagged_swaps,
        "swapped": swapped, "measured": measured,
        "uncertainty_median_mm": pct(unc, 50),
        "blind_share": float(blind_m.mean()) if blind_m.size else float("nan"),
        "blind_p95_mm": float(np.percentile(blind_e[blind_m], 95)) if blind_m.any() else float("nan"),
        "within_2u": float(within_all.mean()) if within_all.size else float("nan"),
        "confirm": sum(1 for t in report.takes for fl in t.flagged if fl.outcome == "confirm"),
        "rigid_rms_mm": float(np.sqrt(np.mean(dev ** 2))), "cameras": cams, "build_s": build_s,
        "decode_s": decode_seconds(capture),
    }


def _print(capture: Path, m: dict, args) -> None:
    wh = "auto" if args.work_height is None else args.work_height
    print(f"capture {capture} (tracker {args.tracker}, jobs {args.jobs}, work height {wh})")
    print(f"  3D error: median {m['median_mm']:.3f} mm, p95 {m['p95_mm']:.3f} mm over {m['measured']} points")
    print(f"  two-view points ({m['two_view_points']}): median {m['two_view_median_mm']:.3f} mm, p95 "
          f"{m['two_view_p95_mm']:.3f} mm; three-view p95 {m['three_view_p95_mm']:.3f} mm")
    print(f"  after one rigid alignment of the whole capture: median {m['aligned_median_mm']:.3f} mm, "
          f"p95 {m['aligned_p95_mm']:.3f} mm")
    print(f"  database (canonical head frame) vs truth head frame, one rigid alignment: median "
          f"{m['head_median_mm']:.3f} mm, p95 {m['head_p95_mm']:.3f} mm")
    print(f"  NaN where >= 2 cameras see the marker: {m['nan_of_visible']:.2%}; identity swaps: {m['swaps']} silent, "
          f"{m['flagged_swaps']} of markers flagged 'confirm'; names to confirm: {m['confirm']}")
    if m["swapped"]:
        print("  silent swaps (unit:marker frames): " + ", ".join(f"{k} {v}" for k, v in m["swapped"].most_common(8)))
    print(f"  uncertainty: median {m['uncertainty_median_mm']:.3f} mm; errors within 2x it: {m['within_2u']:.1%}")
    print(f"  points made with a view that does not see the marker (truth): {m['blind_share']:.1%}, "
          f"their p95 {m['blind_p95_mm']:.3f} mm")
    print(f"  rigid markers after normalization: RMS deviation {m['rigid_rms_mm']:.3f} mm")
    for name, (centre, rot) in m["cameras"].items():
        print(f"  camera {name}: centre error {centre:.3f} mm, rotation error {rot:.3f} deg")
    print(f"  build {m['build_s']:.1f} s; decoding every video once {m['decode_s']:.1f} s "
          f"(build / decode = {m['build_s'] / m['decode_s']:.1f}); "
          f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("captures", nargs="*", type=Path)
    ap.add_argument("--set", choices=["heldout", "dev"], default=None,
                    help="the capture set of bench/label_sets.py (under --set-root)")
    ap.add_argument("--set-root", type=Path, default=Path("/work/caps"))
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--tracker", default="ssd", choices=["ssd", "lk"])
    ap.add_argument("--work-height", type=int, default=None,
                    help="the build's --work-height (default: chosen from the markers' size; 0 = as recorded)")
    ap.add_argument("--work", type=Path, default=None, help="keep each build's folder in DIR/<capture name>")
    ap.add_argument("--table", action="store_true", help="end with one markdown table row per capture")
    args = ap.parse_args()
    captures = list(args.captures)
    if args.set:
        from label_sets import set_folders

        captures += set_folders(args.set, args.set_root)
    captures = captures or [ROOT / "sample_videos"]
    rows = []
    for capture in captures:
        m = measure(capture, args.jobs, args.tracker, args.work_height, args.work)
        _print(capture, m, args)
        rows.append(f"| {capture.name} | {m['median_mm']:.3f} / {m['p95_mm']:.3f} mm | "
                    f"{m['two_view_p95_mm']:.3f} mm | {m['nan_of_visible']:.2%} | {m['swaps']} | "
                    f"{m['flagged_swaps']} | {m['confirm']} | {m['within_2u']:.0%} | {m['build_s']:.0f} s |")
    if args.table:
        print("| capture | 3D median / p95 | two-view p95 | NaN | silent swaps | flagged swaps | to confirm "
              "| within 2 sigma | build |")
        print("|---|---|---|---|---|---|---|---|---|")
        print("\n".join(rows))


if __name__ == "__main__":
    main()
