"""Timing and audio from espeak-ng's Mandarin voice, through libespeak-ng (ctypes).

The library is driven directly: ``espeak_Initialize(AUDIO_OUTPUT_SYNCHRONOUS, ...)`` with phoneme
events on, ``espeak_SetSynthCallback`` receiving the audio samples and ``espeak_EVENT`` arrays
(WORD, PHONEME, END; ``audio_position`` in ms), ``espeak_SetVoiceByName``, ``espeak_Synth``.  The
samples are written as a WAV (22050 Hz mono 16-bit, espeak's own rate) and the events become one
interval per syllable.  espeak-ng has no syllable event; in Mandarin a WORD event marks a syllable
when the input is pinyin.

What we feed, and why (measured with espeak-ng 1.51):

- The voice is ``cmn-latn-pinyin``, espeak-ng's Mandarin voice that reads Latin letters as pinyin.
  The plain ``cmn`` voice reads Latin as English, and in 1.51 that includes its own hanzi-to-pinyin
  output: 你好 comes out as the English letters "n-I-three".
- The text is given as pinyin with tone digits built from our tokens (``ni3 hao3, shi4 jie4``), not
  as characters.  Then (a) every syllable is one WORD event whose text position names the token,
  so the mapping is exact; (b) the audio says the same readings the animation shows (pypinyin's
  polyphone choice, e.g. 行长 hang2 zhang3), where hanzi input lets espeak choose its own.
  Syllables without a tone are spoken without one.  Pauses become ``，`` (150 ms) or, after a
  sentence end, ``。`` (300 ms); an ASCII ``.`` after pinyin is read as an abbreviation, no pause.
- A syllable runs from its WORD event to its first pause phoneme (``_|``, ``_:``, ``_``) or the next
  word, whichever comes first; the silence after a comma is left as a gap (a pause).
"""

from __future__ import annotations

import ctypes
import threading
import wave
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from db.atomic import atomic_path
from db.errors import InputError
from synthesis.text import Token
from synthesis.timing.base import SyllableTiming

LIBRARY_NAMES = ("libespeak-ng.so.1", "libespeak-ng.so", "libespeak-ng.dylib", "libespeak-ng.dll")
VOICE = "cmn-latn-pinyin"
#: espeak-ng's normal rate, words (here: syllables) per minute.
DEFAULT_RATE_WPM = 175
_MISSING = "libespeak-ng not found: install the Debian package libespeak-ng1 (apt-get install espeak-ng)"
# speak_lib.h
_AUDIO_OUTPUT_SYNCHRONOUS = 2
_INITIALIZE_PHONEME_EVENTS = 0x0001
_INITIALIZE_DONT_EXIT = 0x8000
_POS_CHARACTER = 1
_CHARS_UTF8 = 1
_EVENT_LIST_TERMINATED, _EVENT_WORD, _EVENT_END, _EVENT_PHONEME = 0, 1, 5, 7
_PARAM_RATE = 1
_SENTENCE_END = frozenset("。！？.!?")


class _EventId(ctypes.Union):
    _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8)]


class _Event(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint), ("text_position", ctypes.c_int),
                ("length", ctypes.c_int), ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", _EventId)]


_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(_Event))


@dataclass
class _Engine:
    lib: ctypes.CDLL
    sample_rate: int
    callback: object  # keeps the ctypes callback alive
    samples: list
    events: list


_lock = threading.Lock()
_engine: _Engine | None = None


def _load() -> ctypes.CDLL:
    for name in LIBRARY_NAMES:
        try:
            return ctypes.CDLL(name)
        except OSError:
            continue
    raise InputError(_MISSING)


def _get_engine() -> _Engine:
    """Initialize libespeak-ng once per process (synchronous output, phoneme events)."""
    global _engine
    if _engine is not None:
        return _engine
    lib = _load()
    lib.espeak_Initialize.restype = ctypes.c_int
    lib.espeak_Initialize.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
    lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
    lib.espeak_SetParameter.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
    lib.espeak_Synth.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_uint, ctypes.c_int, ctypes.c_uint,
                                 ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p]
    rate = lib.espeak_Initialize(_AUDIO_OUTPUT_SYNCHRONOUS, 0, None,
                                 _INITIALIZE_PHONEME_EVENTS | _INITIALIZE_DONT_EXIT)
    if rate <= 0:
        raise InputError(f"libespeak-ng failed to start (error {rate}): reinstall espeak-ng-data")
    samples: list = []
    events: list = []

    def on_synth(wav, n, ev) -> int:
        if wav and n > 0:
            samples.append(np.ctypeslib.as_array(wav, shape=(n,)).copy())
        i = 0
        while ev[i].type != _EVENT_LIST_TERMINATED:
            e = ev[i]
            name = bytes(e.id.string).split(b"\0")[0].decode("utf-8", "replace") if e.type == _EVENT_PHONEME else ""
            events.append((e.type, e.text_position, e.audio_position, name))
            i += 1
        return 0

    callback = _CALLBACK(on_synth)
    lib.espeak_SetSynthCallback(callback)
    _engine = _Engine(lib, rate, callback, samples, events)
    return _engine


def pinyin_script(tokens: Sequence[Token]) -> tuple[str, list[int]]:
    """The text espeak speaks (pinyin with tone digits) and, per token, the 1-based character
    position of its syllable in it (0 for a pause)."""
    parts: list[str] = []
    positions: list[int] = []
    length = 0
    for tok in tokens:
        if tok.is_pause:
            mark = "。" if any(c in _SENTENCE_END for c in tok.source_text) else "，"
            parts.append(mark)
            positions.append(0)
            length += len(mark)
            continue
        word = (" " if parts else "") + tok.syllable + (str(tok.tone) if tok.tone else "")
        positions.append(length + (2 if parts else 1))
        parts.append(word)
        length += len(word)
    return "".join(parts), positions


def synthesize_speech(text: str, rate_wpm: int = DEFAULT_RATE_WPM) -> tuple[np.ndarray, int, list[tuple]]:
    """Run espeak-ng on ``text``: (samples int16 (A,), sample rate Hz, events (type, text position,
    audio ms, phoneme name))."""
    with _lock:
        eng = _get_engine()
        if eng.lib.espeak_SetVoiceByName(VOICE.encode()) != 0:
            raise InputError(f"espeak-ng has no voice {VOICE!r}: install the Debian package espeak-ng-data")
        eng.lib.espeak_SetParameter(_PARAM_RATE, int(rate_wpm), 0)
        eng.samples.clear()
        eng.events.clear()
        data = text.encode("utf-8")
        err = eng.lib.espeak_Synth(data, len(data) + 1, 0, _POS_CHARACTER, 0, _CHARS_UTF8, None, None)
        eng.lib.espeak_Synchronize()
        if err != 0:
            raise InputError(f"espeak-ng could not speak the text (error {err}): check the text")
        audio = np.concatenate(eng.samples) if eng.samples else np.zeros(0, np.int16)
        return audio.astype(np.int16), eng.sample_rate, list(eng.events)


def events_to_intervals(events: list[tuple], positions: list[int], n_tokens: int) -> list[tuple[float, float] | None]:
    """Per token: (start_s, end_s) of its syllable from the WORD and PHONEME events, None for a
    pause.  Raises InputError when a syllable got no WORD event."""
    words = [(pos, ms) for kind, pos, ms, _ in events if kind == _EVENT_WORD]
    ends_ms = [ms for kind, _, ms, _ in events if kind == _EVENT_END]
    last_ms = max([ms for _, _, ms, _ in events] or [0])
    start_of = {pos: ms for pos, ms in words}
    word_starts = sorted(ms for _, ms in words)
    result: list[tuple[float, float] | None] = []
    for i in range(n_tokens):
        if positions[i] == 0:
            result.append(None)
            continue
        if positions[i] not in start_of:
            raise InputError(f"espeak-ng did not speak syllable {i + 1} of the text: use --timing or --rate instead")
        start = start_of[positions[i]]
        later = [ms for ms in word_starts if ms > start] + [ms for ms in ends_ms if ms > start] + [last_ms]
        stop = min(later)
        voiced = False
        for kind, pos, ms, name in events:
            if kind != _EVENT_PHONEME or pos != positions[i] or ms < start:
                continue
            if name.startswith("_") and voiced:
                stop = min(stop, ms)
                break
            voiced = voiced or not name.startswith("_")
        result.append((start / 1000.0, stop / 1000.0))
    return result


def write_wav(path: Path, samples: np.ndarray, sample_rate: int) -> None:
    """Write mono 16-bit PCM atomically."""
    with atomic_path(path) as tmp, wave.open(str(tmp), "wb") as wav:
        wav.setnchannels(1)
        wav.setsampwidth(2)
        wav.setframerate(sample_rate)
        wav.writeframes(np.asarray(samples, dtype="<i2").tobytes())


@dataclass(frozen=True)
class EspeakTiming:
    """Timing source: speak the text with espeak-ng, write the audio to ``wav_path``."""

    wav_path: Path
    rate_wpm: int = DEFAULT_RATE_WPM

    def timing(self, tokens: Sequence[Token]) -> SyllableTiming:
        script, positions = pinyin_script(tokens)
        samples, rate, events = synthesize_speech(script, self.rate_wpm)
        intervals = events_to_intervals(events, positions, len(tokens))
        kept = [(tok.syllable, iv) for tok, iv in zip(tokens, intervals) if iv is not None]
        write_wav(Path(self.wav_path), samples, rate)
        return SyllableTiming(tuple(s for s, _ in kept), np.array([iv[0] for _, iv in kept]),
                              np.array([iv[1] for _, iv in kept]), audio_wav=Path(self.wav_path),
                              source="espeak-ng")
