"""espeak-ng timing, for real through libespeak-ng (installed in development and CI)."""

from __future__ import annotations

import wave

import numpy as np
import pytest

from db.errors import InputError
from synthesis.text import syllables_from_text
from synthesis.timing import espeak
from synthesis.timing.espeak import EspeakTiming, pinyin_script


def _espeak_or_skip():
    try:
        espeak._get_engine()
    except InputError as exc:
        pytest.skip(str(exc))


def test_script_names_every_syllable_position():
    script, positions = pinyin_script(syllables_from_text("你好，世界！行长"))
    assert script == "ni3 hao3， shi4 jie4。 hang2 zhang3"
    words = [p for p in positions if p]
    assert [script[p - 1 : p + 2] for p in words] == ["ni3", "hao", "shi", "jie", "han", "zha"]


def test_espeak_times_every_syllable(tmp_path):
    _espeak_or_skip()
    tokens = syllables_from_text("你好，世界！重庆银行")
    wav_path = tmp_path / "speech.wav"
    t = EspeakTiming(wav_path).timing(tokens)
    assert t.spoken == ["ni", "hao", "shi", "jie", "chong", "qing", "yin", "hang"]
    assert len(t) == 8, "one interval per syllable"
    assert np.all(np.diff(t.start_s) > 0) and np.all(t.end_s > t.start_s)
    assert np.all(t.start_s[1:] >= t.end_s[:-1] - 1e-9), "monotonic, no overlap"
    with wave.open(str(wav_path)) as w:
        assert (w.getframerate(), w.getnchannels(), w.getsampwidth()) == (22050, 1, 2)
        audio_s = w.getnframes() / w.getframerate()
    assert t.audio_wav == wav_path
    assert abs(t.end_time_s - audio_s) < 0.1, "the last syllable ends with the audio"
    # the comma and the exclamation mark leave audible pauses between the syllables
    gaps = t.start_s[1:] - t.end_s[:-1]
    assert gaps[1] > 0.1 and gaps[3] > 0.2


def test_missing_library_is_an_input_error(monkeypatch):
    monkeypatch.setattr(espeak, "_engine", None)
    monkeypatch.setattr(espeak, "LIBRARY_NAMES", ("libespeak-ng-not-here.so",))
    with pytest.raises(InputError, match="libespeak-ng not found: install the Debian package libespeak-ng1"):
        espeak.synthesize_speech("ni3")
