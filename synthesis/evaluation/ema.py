"""Real articulator motion: a Haskins EMA recording (MATLAB v5, ``../shared/fixtures/ema/README.md``).

The file holds one variable, an array of structs with fields NAME, SRATE, SIGNAL, ..., LABELS:
``AUDIO`` (its LABELS hold the word alignment: NAME, OFFSET and VALUE = start and duration in
ms, ``sp`` silence) and one struct per sensor (``UL``, ``LL``, ``JAW``, ...) sampled at SRATE Hz
with 6 values a sample, the first three x, y, z in mm.  The phone alignment (PHONES: LABEL,
OFFS = start and end in s, ARPAbet) tells whether a word starts or ends on a vowel.

Axes: the recording's x points forward (the lips lie ahead of the jaw sensor), y to the side and
z up (the upper lip above the lower).  :attr:`EmaRecording.head_frame_mm` turns them into this
project's head frame (x to the side, y up, z forward), so that the apparent motion bound sees the
frontal plane (x, y) as it does for a face.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.io

from db.errors import InputError

#: The sensors a frame selection and a blend see: the visible articulators (lips, mouth corner, jaw).
VISIBLE_SENSORS = ("UL", "LL", "ML", "JAW")
#: Labels of silence in the alignment.
SILENCE = "sp"
#: Milliseconds per second (the alignment's OFFSET and VALUE are in ms).
MS_PER_S = 1000.0


@dataclass(frozen=True)
class EmaInterval:
    """One aligned interval: ``label`` (a word, an ARPAbet phone or ``sp``), ``start_s``, ``end_s``."""

    label: str
    start_s: float
    end_s: float

    @property
    def is_silence(self) -> bool:
        return self.label.lower() == SILENCE


@dataclass(frozen=True, eq=False)
class EmaRecording:
    """One EMA recording.  srate_hz : sensor sample rate.  sensors : name -> (N, 3) x, y, z in mm
    (the recording's axes, NaN where a sample is missing).  words, phones : the alignments in time
    order.  sentence : the text read."""

    name: str
    srate_hz: float
    sensors: dict[str, np.ndarray]
    words: tuple[EmaInterval, ...]
    phones: tuple[EmaInterval, ...]
    sentence: str = ""

    @property
    def n_samples(self) -> int:
        return int(len(next(iter(self.sensors.values()))))

    @property
    def time_s(self) -> np.ndarray:
        """(N,) sample times, s."""
        return np.arange(self.n_samples) / self.srate_hz

    def head_frame_mm(self, names=VISIBLE_SENSORS) -> np.ndarray:
        """(N, K, 3) the sensors ``names`` in the project's head-frame axes (side, up, forward)."""
        missing = [n for n in names if n not in self.sensors]
        if missing:
            raise InputError(f"the EMA recording {self.name} has no sensor {missing[0]!r}: use a recording with "
                             f"{', '.join(names)}")
        xyz = np.stack([self.sensors[n] for n in names], axis=1)
        return xyz[..., [1, 2, 0]]

    def lip_aperture_mm(self) -> np.ndarray:
        """(N,) distance between the upper and lower lip sensors, mm."""
        return np.linalg.norm(self.sensors["UL"] - self.sensors["LL"], axis=-1)


def _field(struct, name: str, where: str):
    if not hasattr(struct, name):
        raise InputError(f"{where} has no field {name}: pass a Haskins EMA .mat file (see "
                         "shared/fixtures/ema/README.md)")
    return getattr(struct, name)


def _words(audio, where: str) -> tuple[EmaInterval, ...]:
    labels = np.atleast_1d(_field(audio, "LABELS", where))
    return tuple(EmaInterval(str(lab.NAME), float(lab.OFFSET) / MS_PER_S,
                             float(lab.OFFSET + lab.VALUE) / MS_PER_S) for lab in labels)


def _phones(audio) -> tuple[EmaInterval, ...]:
    phones = np.atleast_1d(getattr(audio, "PHONES", []))
    out = []
    for p in phones:
        if hasattr(p, "LABEL") and np.size(getattr(p, "OFFS", [])) == 2:
            a, b = np.asarray(p.OFFS, dtype=np.float64)
            out.append(EmaInterval(str(p.LABEL), float(a), float(b)))
    return tuple(out)


def read_ema(path: str | os.PathLike) -> EmaRecording:
    """Read a Haskins EMA recording (module docstring).  InputError for anything else."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file: give a Haskins EMA .mat file (e.g. shared/fixtures/ema/)")
    try:
        mat = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
    except (ValueError, OSError, NotImplementedError, TypeError, scipy.io.matlab.MatReadError) as exc:
        raise InputError(f"{path} is not a MATLAB v5 file ({' '.join(str(exc).split())[:80]}): give a Haskins "
                         "EMA .mat file") from None
    variables = [k for k in mat if not k.startswith("__")]
    if len(variables) != 1:
        raise InputError(f"{path} holds {len(variables)} variables, a Haskins EMA file holds one: give the "
                         "recording's .mat file")
    structs = np.atleast_1d(mat[variables[0]])
    by_name = {str(_field(s, "NAME", f"{path} struct")): s for s in structs}
    if "AUDIO" not in by_name:
        raise InputError(f"{path} has no AUDIO struct with the word alignment: give a Haskins EMA .mat file")
    audio = by_name.pop("AUDIO")
    sensors: dict[str, np.ndarray] = {}
    rates = set()
    for name, s in by_name.items():
        signal = np.asarray(_field(s, "SIGNAL", f"{path} {name}"), dtype=np.float64)
        if signal.ndim != 2 or signal.shape[1] < 3:
            raise InputError(f"{path}: sensor {name} has signal shape {signal.shape}, expected (N, >= 3): "
                             "give a Haskins EMA .mat file")
        sensors[name] = signal[:, :3]
        rates.add(float(_field(s, "SRATE", f"{path} {name}")))
    if len(rates) != 1 or len({len(v) for v in sensors.values()}) != 1:
        raise InputError(f"{path}: the sensors have different rates or lengths: resample them to one rate")
    return EmaRecording(name=variables[0], srate_hz=rates.pop(), sensors=sensors, words=_words(audio, f"{path} AUDIO"),
                        phones=_phones(audio), sentence=str(getattr(audio, "SENTENCE", "")))


def is_vowel(arpabet: str) -> bool:
    """ARPAbet vowels carry a stress digit (``AH0``, ``UW1``)."""
    return arpabet[-1:].isdigit()


def boundary_classes(rec: EmaRecording, interval: EmaInterval) -> tuple[str, str]:
    """(start_class, end_class) of an interval, by the rule Mandarin units follow (NOTES.md section 4):
    a consonant keeps its shape (U1), a vowel is eaten into (U2).  The interval's first and last
    phone decide; silence and intervals without phones are U1 (a resting mouth keeps its shape)."""
    if interval.is_silence:
        return "U1", "U1"
    inside = [p for p in rec.phones if p.start_s >= interval.start_s - 1e-6 and p.end_s <= interval.end_s + 1e-6]
    if not inside:
        return "U1", "U1"
    return ("U2" if is_vowel(inside[0].label) else "U1", "U2" if is_vowel(inside[-1].label) else "U1")
