"""render_video: an animation to an H.264 MP4 with the right frames, rate and audio, atomically."""

from __future__ import annotations

import wave
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from db.errors import Cancelled, InputError
from db.layout import load_layout
from synthesis.preview.video import _reorder, mp4_streams, render_video

LAYOUT = load_layout("paper56")
NAMES = tuple(LAYOUT.names)
INDEX = {n: i for i, n in enumerate(NAMES)}
SIZE = (240, 180)
FPS = 25.0
FRAMES = 12


def animation(neutral: np.ndarray, frames: int = FRAMES, audio: Path | None = None) -> SimpleNamespace:
    """Closed, then the mouth opening to 12 mm over the frames."""
    lower = np.array(["_lower_" in n for n in NAMES])
    profile = np.clip(1 - (neutral[:, 0] / 27.0) ** 2, 0, 1)
    xyz = np.repeat(neutral[None], frames, axis=0)
    opening = np.linspace(0.0, 12.0, frames)
    xyz[:, lower, 1] -= opening[:, None] * profile[lower]
    xyz[:, INDEX["chin_c"], 1] -= opening
    return SimpleNamespace(fps=FPS, marker_names=NAMES, xyz_mm=xyz, time_s=np.arange(frames) / FPS,
                           audio_wav=audio)


def write_wav(path: Path, seconds: float, rate: int = 16000) -> Path:
    t = np.arange(int(seconds * rate)) / rate
    samples = (0.3 * np.sin(2 * np.pi * 220 * t) * 32767).astype(np.int16)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(samples.tobytes())
    return path


def read_frames(path: Path) -> tuple[list[np.ndarray], float]:
    cap = cv2.VideoCapture(str(path))
    fps = cap.get(cv2.CAP_PROP_FPS)
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    return frames, fps


def test_mp4_has_every_frame_at_the_animation_rate(head, rendering, tmp_path):
    calls = []
    out = render_video(animation(head.neutral_mm), tmp_path / "preview.mp4", mesh=head.mesh,
                       neutral_mm=head.neutral_mm, marker_names=NAMES, size=SIZE,
                       progress=lambda stage, done, total: calls.append((done, total)))
    frames, fps = read_frames(out)
    assert len(frames) == FRAMES and fps == pytest.approx(FPS)
    assert frames[0].shape == (SIZE[1], SIZE[0], 3)
    assert mp4_streams(out) == ["video"]
    assert calls[0] == (0, FRAMES) and calls[-1] == (FRAMES, FRAMES)
    mouth = (slice(int(0.55 * SIZE[1]), int(0.85 * SIZE[1])), slice(int(0.35 * SIZE[0]), int(0.65 * SIZE[0])))
    first, last = frames[0][mouth].astype(int), frames[-1][mouth].astype(int)
    assert np.mean(np.abs(first - last)) > 5  # the mouth opened
    dark = lambda img: np.mean(img.max(axis=2) < 60)  # noqa: E731
    assert dark(last) > dark(first)
    assert not list(tmp_path.glob(".*"))  # no temporary left behind


def test_audio_is_muxed_from_the_animation_or_the_argument(head, rendering, tmp_path):
    wav = write_wav(tmp_path / "speech.wav", FRAMES / FPS)
    db = SimpleNamespace(face=None, neutral_mm=head.neutral_mm, layout_names=NAMES, layout_name="paper56")
    out = render_video(animation(head.neutral_mm, audio=wav), tmp_path / "a.mp4", database=db, size=SIZE)
    assert mp4_streams(out) == ["video", "audio"]
    frames, _ = read_frames(out)
    assert len(frames) == FRAMES
    out2 = render_video(animation(head.neutral_mm), tmp_path / "b.mp4", database=db, size=SIZE, audio_wav=wav)
    assert mp4_streams(out2) == ["video", "audio"]


def test_cancel_leaves_no_file(head, rendering, tmp_path):
    target = tmp_path / "cancelled.mp4"
    target.write_bytes(b"previous version")

    def cancel_at_5(stage, done, total):
        if done == 5:
            raise Cancelled()

    with pytest.raises(Cancelled):
        render_video(animation(head.neutral_mm), target, neutral_mm=head.neutral_mm, size=SIZE,
                     progress=cancel_at_5)
    assert target.read_bytes() == b"previous version"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cancelled.mp4"]


def test_bad_requests_are_input_errors(head, tmp_path):
    anim = animation(head.neutral_mm, frames=2)
    with pytest.raises(InputError, match="neutral"):
        render_video(anim, tmp_path / "x.mp4")
    with pytest.raises(InputError, match="even"):
        render_video(anim, tmp_path / "x.mp4", neutral_mm=head.neutral_mm, size=(241, 180))
    with pytest.raises(InputError, match="sound file .* is missing"):
        render_video(anim, tmp_path / "x.mp4", neutral_mm=head.neutral_mm, audio_wav=tmp_path / "none.wav")
    with pytest.raises(InputError, match="frame rate"):
        render_video(SimpleNamespace(**{**vars(anim), "fps": 0.0}), tmp_path / "x.mp4", neutral_mm=head.neutral_mm)
    with pytest.raises(InputError, match="no frames"):
        render_video(animation(head.neutral_mm, frames=0), tmp_path / "x.mp4", neutral_mm=head.neutral_mm)
    with pytest.raises(InputError, match="has no"):
        render_video(object(), tmp_path / "x.mp4", neutral_mm=head.neutral_mm)
    assert not list(tmp_path.iterdir())


def test_animation_markers_are_matched_by_name():
    xyz = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)
    out = _reorder(xyz, ("b", "a", "c"), ["a", "b", "c", "d"])
    np.testing.assert_array_equal(out[:, 0], xyz[:, 1])
    np.testing.assert_array_equal(out[:, 1], xyz[:, 0])
    assert np.all(np.isnan(out[:, 3]))  # not in the animation: held at the neutral by the renderer
    with pytest.raises(InputError, match="does not know"):
        _reorder(xyz, ("a", "b", "zz"), ["a", "b", "c"])
