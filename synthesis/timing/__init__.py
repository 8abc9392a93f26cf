"""Syllable timing: when each syllable of the text is spoken.

One record (:class:`~synthesis.timing.base.SyllableTiming`) and one small interface
(:class:`~synthesis.timing.base.TimingSource`: ``timing(tokens) -> SyllableTiming``), with four
sources: a Praat TextGrid (:mod:`.textgrid`), a CSV file (:mod:`.csv_timing`), espeak-ng's
Mandarin voice (:mod:`.espeak`) and a constant speaking rate (:mod:`.constant_rate`).
"""

from __future__ import annotations

from pathlib import Path

from db.errors import InputError
from synthesis.timing.base import SyllableTiming, TimingSource

__all__ = ["SyllableTiming", "TimingSource", "file_timing"]


def file_timing(path: str | Path, tier: str | None = None, audio_wav: str | Path | None = None) -> TimingSource:
    """The timing source for a file, by its suffix: ``.TextGrid`` (optionally a ``tier`` name) or
    ``.csv``.  ``audio_wav`` is the speech the file's times refer to, if any."""
    from synthesis.timing.csv_timing import CsvTiming
    from synthesis.timing.textgrid import TextGridTiming

    path = Path(path)
    audio = Path(audio_wav) if audio_wav is not None else None
    suffix = path.suffix.lower()
    if suffix == ".textgrid":
        return TextGridTiming(path, tier=tier, audio_wav=audio)
    if suffix == ".csv":
        if tier is not None:
            raise InputError("--tier only applies to a TextGrid: leave it out for a CSV timing file")
        return CsvTiming(path, audio_wav=audio)
    raise InputError(f"cannot read timing from {path.name!r}: give a Praat .TextGrid or a .csv with "
                     "syllable,start_s,end_s")
