"""The evaluation's figures as PNG files (matplotlib, Agg backend: no display needed).

Each function takes the data an experiment returned and writes one PNG through
:func:`db.atomic.atomic_path` (never a half-written file).
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from db.atomic import atomic_path  # noqa: E402
from synthesis.evaluation.ema import EmaRecording  # noqa: E402
from synthesis.evaluation.ema_experiment import EmaReconstruction, aperture_mm, timeline  # noqa: E402
from synthesis.evaluation.experiments import REAL, Fig6Panel, Fig7Data  # noqa: E402

DPI = 110
#: Line styles: the real speaker always black; methods in fixed colours.
STYLE = {REAL: dict(color="black", lw=2.2, alpha=0.55)}
COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:orange")


def _save(fig, path: str | os.PathLike) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI, bbox_inches="tight")
    plt.close(fig)


def _style(label: str, i: int) -> dict:
    if label.startswith(REAL):
        return dict(STYLE[REAL], ls="-" if label == REAL else "--")
    return dict(color=COLOURS[i % len(COLOURS)], lw=1.4, marker="o", ms=3)


def plot_fig6(panels: tuple[Fig6Panel, Fig6Panel], path: str | os.PathLike) -> None:
    """Fig. 6: chin angle contours, (a) natural rate, (b) slow rate, one panel each."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5))
    for ax, panel, tag in zip(axes, panels, "ab"):
        for i, c in enumerate(panel.contours):
            ax.plot(c.time_s, c.values, label=c.label, **_style(c.label, i))
        ax.set_title(f"({tag}) sentence {panel.sentence}, {panel.rate_syl_per_s:.2f} syllables/s, "
                     f"{panel.fps:g} fps: RMS difference with/without selection "
                     f"{panel.selection_difference_deg:.2f} deg", fontsize=9)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("chin rotation (deg)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    _save(fig, path)


def plot_fig7(data: Fig7Data, path: str | os.PathLike) -> None:
    """Fig. 7: mouth height across one transition for each blend, the real speaker overlaid."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, c in enumerate(data.contours):
        ax.plot(c.time_s, c.values, label=c.label if c.label == REAL else
                f"{c.label} (largest step {data.max_step_mm[c.label]:.1f} mm/frame)", **_style(c.label, i))
    t = data.contours[0].time_s
    lo, hi = data.window
    first = round(t[0] * data.fps)
    ax.axvspan(t[lo - first], t[hi - first], color="grey", alpha=0.12, label="blend window")
    ax.set_title(f"sentence {data.sentence}, transition {data.label} ({data.kind}), {data.fps:g} fps", fontsize=9)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mouth height (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def plot_ema(rec: EmaRecording, runs: dict[float, list[EmaReconstruction]], path: str | os.PathLike) -> None:
    """Lip aperture of the real EMA trajectory and of its reconstructions, one panel per rate
    (``runs``: fps -> reconstructions), word boundaries marked."""
    fig, axes = plt.subplots(len(runs), 1, figsize=(10, 3.2 * len(runs)), squeeze=False)
    t = rec.time_s
    real = rec.lip_aperture_mm()
    for ax, (fps, recs) in zip(axes[:, 0], runs.items()):
        ax.plot(t, real, label=f"{REAL} (EMA, {rec.srate_hz:g} Hz)", **STYLE[REAL])
        for i, r in enumerate(recs):
            ax.plot(t, aperture_mm(r.dense_mm), color=COLOURS[i % len(COLOURS)], lw=1.2,
                    label=f"{r.select} + {r.blend}")
        for iv in timeline(rec):
            ax.axvline(iv.start_s, color="grey", lw=0.5, alpha=0.5)
            if not iv.is_silence:
                ax.text((iv.start_s + iv.end_s) / 2, 1.0, iv.label.lower(), transform=ax.get_xaxis_transform(),
                        ha="center", va="bottom", fontsize=7)
        ax.set_title(f"{fps:g} fps", fontsize=9, pad=12)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("lip aperture (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2, loc="lower right")
    fig.tight_layout()
    _save(fig, path)
