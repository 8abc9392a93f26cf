"""Assemble an animation: timing in, one marker track per output frame out.

For every syllable of the timing (NOTES.md sections 3-5):

1. its viseme's recorded unit, through the database's phone and viseme tables;
2. M = (frames up to the syllable's end) - (frames up to its start), each boundary rounded to the
   output frame grid, so the syllables tile the frames with no drift (M = round(duration * fps)
   up to the rounding of the boundaries);
3. M of the unit's N parameter sets chosen by the frame selection (:mod:`synthesis.selection`),
   or N + interpolated ones when M > N; points whose uncertainty is above the threshold of
   :mod:`synthesis.doubtful` count as unmeasured (NaN);
4. pauses (and gaps in the timing) hold the database's neutral face, as class U1 (a closed mouth
   keeps its shape);
5. every boundary's transition blended (:mod:`synthesis.coarticulation`).

Output frame j is at time j / fps; the animation ends with the last interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from db.errors import InputError
from db.phones import phone
from db.progress import Progress, silent
from db.records import Database
from synthesis.apparent_motion import DEFAULT_PX_PER_MM, apparent_motion_step_px
from synthesis.coarticulation import BLENDS, DEFAULT_BLEND, Segment, Transition, blend_transitions
from synthesis.doubtful import MAX_UNCERTAINTY_MM, drop_doubtful
from synthesis.face_measures import key_signals
from synthesis.limits import MAX_FPS, MAX_FRAMES
from synthesis.selection import DEFAULT_SELECT, METHODS, UnitToSelect, select_frames_each
from synthesis.timing.base import SyllableTiming

DEFAULT_FPS = 25.0
PAUSE_LABEL = "(pause)"
#: The class a pause (neutral, closed mouth) has at both ends: its shape is kept.
PAUSE_CLASS = "U1"


@dataclass(frozen=True)
class SyllableSpan:
    """One interval of the animation: frames ``first_frame`` .. ``stop_frame - 1``.

    syllable : toneless syllable, None for a pause; unit : the recorded unit shown (None for a
    pause); start_s, end_s : the timing's interval; unit_frames : N of the unit (0 for a pause)."""

    syllable: str | None
    unit: str | None
    start_s: float
    end_s: float
    first_frame: int
    stop_frame: int
    unit_frames: int = 0

    @property
    def n_frames(self) -> int:
        return self.stop_frame - self.first_frame


@dataclass(frozen=True, eq=False)
class Animation:
    """A synthesized talking-head animation.

    fps : output frame rate.  marker_names : (K,) layout order.  xyz_mm : (F, K, 3) marker
    positions in the normalized head frame, mm, NaN where the database has no measurement.
    time_s : (F,) frame times j / fps.  syllables : the intervals with their frame spans.
    diagnostics : one line per thing a user should know (widened transitions, syllables too short
    to show).  audio_wav : the speech the timing came from, if any.  select, blend, px_per_mm :
    the settings used.  transitions : what the blend did at each boundary (not stored in files)."""

    fps: float
    marker_names: tuple[str, ...]
    xyz_mm: np.ndarray
    time_s: np.ndarray
    syllables: tuple[SyllableSpan, ...]
    diagnostics: tuple[str, ...] = ()
    audio_wav: Path | None = None
    select: str = DEFAULT_SELECT
    blend: str = DEFAULT_BLEND
    px_per_mm: float = DEFAULT_PX_PER_MM
    transitions: tuple[Transition, ...] = ()

    @property
    def n_frames(self) -> int:
        return int(self.xyz_mm.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.fps


def check_settings(fps: float, select: str, blend: str, px_per_mm: float) -> None:
    """InputError for a frame rate, selection, blend or display scale that cannot work."""
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise InputError(f"the frame rate must be a positive number (got {fps}): use e.g. --fps 25")
    if fps > MAX_FPS:
        raise InputError(f"the frame rate {fps:g} is above the {MAX_FPS:g} fps an animation may have: use e.g. "
                         "--fps 25")
    if select not in METHODS:
        raise InputError(f"unknown frame selection {select!r}: use one of {', '.join(METHODS)}")
    if blend not in BLENDS:
        raise InputError(f"unknown blend {blend!r}: use one of {', '.join(BLENDS)}")
    if not (math.isfinite(px_per_mm) and px_per_mm > 0):
        raise InputError(f"the display scale must be a positive number of px per mm (got {px_per_mm}): "
                         "use e.g. --px-per-mm 2")
    if blend == "bezier-am":
        apparent_motion_step_px(fps)  # InputError below the frame rate the bound is defined for


def _units_for(database: Database, syllables: list[str]) -> dict:
    """syllable -> UnitRecord through the phone and viseme tables (built once, not per syllable);
    a missing entry raises the database's own InputError naming the syllable and the unit."""
    viseme_of = {r.phone: r.viseme for r in database.phones}
    unit_of = {r.viseme: r.unit for r in database.visemes}
    found = {}
    for syl in dict.fromkeys(syllables):
        unit = unit_of.get(viseme_of.get(syl, ""), "")
        found[syl] = database.units[unit] if unit in database.units else database.unit_for_syllable(syl)
    return found


def synthesize(
    database: Database,
    timing: SyllableTiming,
    fps: float = DEFAULT_FPS,
    select: str = DEFAULT_SELECT,
    blend: str = DEFAULT_BLEND,
    px_per_mm: float = DEFAULT_PX_PER_MM,
    progress: Progress = silent,
    *,
    max_uncertainty_mm: float = MAX_UNCERTAINTY_MM,
) -> Animation:
    """The animation of ``timing`` from ``database``'s units (see the module docstring).

    ``max_uncertainty_mm``: a unit's point with a larger uncertainty is treated as unmeasured.
    Raises InputError for bad settings, a syllable the database has no unit for (naming both), or
    a timing shorter than one frame.  ``progress`` is called as ("synthesizing", done, total).
    """
    check_settings(fps, select, blend, px_per_mm)
    tiles = timing.contiguous()
    units = _units_for(database, tiles.spoken)  # errors before work
    bounds = np.rint(np.concatenate([tiles.start_s[:1], tiles.end_s]) * fps).astype(int)
    n_frames = int(bounds[-1])
    if n_frames < 1:
        raise InputError(f"the timing lasts {tiles.end_time_s:.3f} s, less than one frame at {fps:g} fps: "
                         "give longer syllables or a higher --fps")
    if n_frames > MAX_FRAMES:
        raise InputError(f"the animation would have {n_frames} frames ({tiles.end_time_s:.0f} s at {fps:g} fps), "
                         f"more than the {MAX_FRAMES} (an hour at 60 fps) one animation may hold: lower --fps or "
                         "split the text")
    k = database.n_markers
    xyz = np.empty((n_frames, k, 3))
    segments: list[Segment] = []
    spans: list[SyllableSpan] = []
    diagnostics: list[str] = []
    stretched = 0
    total = len(tiles)
    layout = database.layout
    prepared: dict[str, tuple[np.ndarray, np.ndarray | None]] = {}
    doubtful = 0
    shown: list[slice] = []  # the frames each unit of to_select fills
    to_select: list[UnitToSelect] = []
    for syl, unit in units.items():
        xyz_u, dropped = drop_doubtful(unit.xyz_mm, unit.uncertainty_mm, max_uncertainty_mm)
        doubtful += dropped
        prepared[syl] = (xyz_u, key_signals(xyz_u, layout) if select == "anchored" else None)
    for i, (syl, a_s, b_s) in enumerate(zip(tiles.syllables, tiles.start_s, tiles.end_s)):
        first, stop = int(bounds[i]), int(bounds[i + 1])
        m = stop - first
        unit = units[syl] if syl is not None else None
        spans.append(SyllableSpan(syl, unit.syllable if unit else None, float(a_s), float(b_s), first, stop,
                                  unit.n_frames if unit else 0))
        progress("synthesizing", i, total)
        if m == 0:
            if syl is not None:
                diagnostics.append(f"syllable {syl!r} at {a_s:.3f}-{b_s:.3f} s is shorter than one frame at "
                                   f"{fps:g} fps: not shown")
            continue
        if unit is None:
            xyz[first:stop] = database.neutral_mm
            segments.append(Segment(PAUSE_LABEL, first, stop, PAUSE_CLASS, PAUSE_CLASS))
            continue
        xyz_u, signals = prepared[syl]
        shown.append(slice(first, stop))
        to_select.append(UnitToSelect(xyz_u, m, unit.importance, signals))
        stretched += m > unit.n_frames
        # U1/U2 are properties of the phone spoken, not of the unit standing for it: "ban" (ends U1, keep
        # the shape) may be spoken from the unit "bang" (ends U2) when -n and -ng share a viseme.
        spoken = phone(syl)
        segments.append(Segment(syl, first, stop, spoken.start_class, spoken.end_class))
    for frames, chosen in zip(shown, select_frames_each(to_select, select, source_fps=database.fps)):
        xyz[frames] = chosen.xyz_mm
    if doubtful:
        diagnostics.append(f"{doubtful} recorded point(s) with an uncertainty above {max_uncertainty_mm:g} mm were "
                           "treated as unmeasured")
    if stretched:
        diagnostics.append(f"{stretched} syllable(s) last longer than their recorded unit: frames were added "
                           "between the recorded ones by interpolation")
    blended = blend_transitions(xyz, segments, blend, fps, px_per_mm)
    progress("synthesizing", total, total)
    return Animation(
        fps=float(fps), marker_names=tuple(database.layout_names), xyz_mm=blended.xyz_mm,
        time_s=np.arange(n_frames) / fps, syllables=tuple(spans),
        diagnostics=tuple(diagnostics) + blended.diagnostics, audio_wav=timing.audio_wav,
        select=select, blend=blend, px_per_mm=float(px_per_mm),
        transitions=blended.transitions,
    )
