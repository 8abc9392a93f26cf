"""What the Preview tab computes, as one Qt-free job: text -> timing -> animation -> frames.

:func:`preview_job` reads the database, turns the text into syllables
(:func:`synthesis.text.syllables_from_text`), times them with the chosen source, synthesizes
(:func:`synthesis.animate.synthesize`) and renders every frame with the synthesis module's
:class:`synthesis.preview.renderer.PreviewRenderer` (in the calling thread: the GUI runs this in
its worker).  :func:`matching_sentence` finds the capture's sentence with the same syllables, so
the real speaker can play beside the synthetic one; its recorded boundaries are then also a
timing source (``"sentence"``), which makes the two line up syllable by syllable.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from db.errors import InputError
from db.progress import Progress, silent

#: Timing sources offered in the Preview tab: id -> label.
TIMING_SOURCES = {
    "constant": "constant rate (4.5 syllables/s)",
    "espeak": "espeak-ng speech (with audio)",
    "file": "timing file (TextGrid or CSV)",
    "sentence": "the recorded sentence's timing",
}
PREVIEW_SIZE_PX = (480, 360)


@dataclass
class PreviewResult:
    """``frames (F, H, W, 3)`` uint8 rendered at ``animation.fps``; ``animation`` the
    :class:`synthesis.animate.Animation`; ``audio_wav`` the speech (or None)."""

    animation: object
    frames: np.ndarray
    audio_wav: Path | None
    timing_source: str


def matching_sentence(capture, syllables: list[str]):
    """The capture's sentence take whose syllables equal ``syllables``, or None."""
    for take in capture.sentences.values():
        if list(take.syllables) == list(syllables):
            return take
    return None


def text_syllables(text: str) -> list[str]:
    from synthesis.text import syllables_from_text

    return [t.syllable for t in syllables_from_text(text) if t.syllable is not None]


def make_timing(kind: str, tokens, timing_file: str | Path | None = None, sentence=None,
                audio_dir: Path | None = None):
    """The :class:`synthesis.timing.SyllableTiming` of ``tokens`` from source ``kind``."""
    if kind == "constant":
        from synthesis.timing.constant_rate import ConstantRateTiming

        return ConstantRateTiming().timing(tokens)
    if kind == "espeak":
        from synthesis.timing.espeak import EspeakTiming

        folder = Path(audio_dir or tempfile.mkdtemp(prefix="workbench-preview-"))
        return EspeakTiming(folder / "speech.wav").timing(tokens)
    if kind == "file":
        if not timing_file:
            raise InputError("choose a timing file (TextGrid or CSV) first, or pick another timing source")
        from synthesis.timing import file_timing

        return file_timing(timing_file).timing(tokens)
    if kind == "sentence":
        if sentence is None:
            raise InputError("the capture has no sentence with these syllables: type a recorded sentence's "
                             "text or pick another timing source")
        from synthesis.timing.base import SyllableTiming

        b = np.asarray(sentence.boundaries_s, float)
        return SyllableTiming(tuple(sentence.syllables), b[:-1] - b[0], b[1:] - b[0],
                              source=f"sentence {sentence.name}")
    raise InputError(f"unknown timing source {kind!r}: use one of {', '.join(TIMING_SOURCES)}")


def preview_job(database_path: str | Path, text: str, timing: str = "constant", fps: float = 25.0,
                select: str = "mdc", blend: str = "bezier-am", timing_file: str | Path | None = None,
                sentence=None, size: tuple[int, int] = PREVIEW_SIZE_PX, progress: Progress = silent,
                audio_dir: Path | None = None) -> PreviewResult:
    """Synthesize and render ``text``; see the module docstring."""
    from db.reader import read_database
    from synthesis.animate import synthesize
    from synthesis.preview.renderer import PreviewRenderer
    from synthesis.text import syllables_from_text

    path = Path(database_path)
    if not path.is_file():
        raise InputError(f"database {path} does not exist: build it on the Export tab first")
    if not text.strip():
        raise InputError("type the Chinese text (or pinyin) to synthesize")
    progress("reading the database", 0, 1)
    database = read_database(path)
    tokens = syllables_from_text(text)
    progress("timing", 0, 1)
    syllable_timing = make_timing(timing, tokens, timing_file, sentence, audio_dir)
    animation = synthesize(database, syllable_timing, fps=fps, select=select, blend=blend, progress=progress)
    frames = np.empty((animation.n_frames, size[1], size[0], 3), np.uint8)
    with PreviewRenderer(database.face, database.neutral_mm, database.layout_names, size=size) as renderer:
        for f in range(animation.n_frames):
            frames[f] = renderer.render(animation.xyz_mm[f])
            progress("rendering the preview", f + 1, animation.n_frames)
    return PreviewResult(animation, frames, syllable_timing.audio_wav, syllable_timing.source)
