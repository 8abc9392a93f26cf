"""Timing at a constant speaking rate: every syllable the same length, every pause a fixed length.

The paper's normal rate is 4-5 syllables per second (NOTES.md section 6); the default 4.5 sits in
the middle.  Useful without audio, for tests and for the selection experiments.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from db.errors import InputError
from synthesis.text import Token
from synthesis.timing.base import SyllableTiming

#: NOTES.md section 6: a normal speaking rate is 4-5 syllables per second.
DEFAULT_RATE_SYL_PER_S = 4.5
#: Length of a pause (punctuation), seconds.
DEFAULT_PAUSE_S = 0.3


@dataclass(frozen=True)
class ConstantRateTiming:
    """Timing source: ``rate_syl_per_s`` syllables per second, pauses ``pause_s`` long."""

    rate_syl_per_s: float = DEFAULT_RATE_SYL_PER_S
    pause_s: float = DEFAULT_PAUSE_S

    def timing(self, tokens: Sequence[Token]) -> SyllableTiming:
        if not (np.isfinite(self.rate_syl_per_s) and self.rate_syl_per_s > 0):
            raise InputError(f"the speaking rate must be a positive number of syllables per second "
                             f"(got {self.rate_syl_per_s}): use e.g. --rate 4.5")
        if not (np.isfinite(self.pause_s) and self.pause_s > 0):
            raise InputError(f"the pause length must be positive (got {self.pause_s} s)")
        lengths = np.array([self.pause_s if t.is_pause else 1.0 / self.rate_syl_per_s for t in tokens])
        ends = np.cumsum(lengths)
        return SyllableTiming(tuple(t.syllable for t in tokens), ends - lengths, ends,
                              source=f"constant rate {self.rate_syl_per_s:g} syllables/s")
