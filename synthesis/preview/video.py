"""Write a preview video: every frame of an animation rendered, H.264 MP4, with the sentence's audio.

The encoder is the ffmpeg binary bundled with imageio-ffmpeg (:class:`db.ffmpeg_pipe.FfmpegPipe`):
raw RGB frames go to its stdin at the animation's frame rate, it encodes H.264 (``libx264``,
``yuv420p``, so every player shows it) and, when there is a sound file, muxes it as AAC.  The file
is written through :func:`db.atomic.atomic_path`: a failure or a Cancel never leaves a partial MP4,
and a failed encode (a full disk, a bad sound file) is one error naming the video.

The animation is duck-typed: anything with ``fps``, ``marker_names`` (K,), ``xyz_mm`` (F, K, 3)
(canonical head frame, mm) and optionally ``audio_wav`` (path or None).  Frame ``i`` is shown at
``i / fps`` seconds and the audio starts at 0 s; a sound longer than the frames makes the file as long
as the sound (the last frame stays on screen).
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable, Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from db.atomic import atomic_path
from db.errors import InputError
from db.ffmpeg_pipe import FfmpegPipe, ffmpeg_exe
from db.layout import Layout, builtin_layouts, load_layout
from db.progress import Progress, silent
from synthesis.preview.renderer import PreviewRenderer

#: x264 constant rate factor (0 lossless .. 51 worst; 18-23 looks clean) and speed preset.  ``ultrafast``:
#: the encoder shares the 2 cores with software OpenGL, and at ``veryfast`` it halved the frames/s of
#: the whole render; at the same CRF the file is about 3x larger (60 KB/s of preview), the picture alike.
H264_CRF = 20
H264_PRESET = "ultrafast"
AUDIO_BITRATE = "128k"
PROGRESS_STAGE = "rendering preview"


def mp4_streams(path: str | Path) -> list[str]:
    """The stream kinds of a media file in order, e.g. ``["video", "audio"]`` (parsed from
    ``ffmpeg -i``, since ffprobe is not bundled)."""
    run = subprocess.run([ffmpeg_exe(), "-hide_banner", "-i", str(path)], capture_output=True, text=True)
    kinds = []
    for line in run.stderr.splitlines():
        line = line.strip()
        if line.startswith("Stream #"):
            kind = line.split(":", 3)[2].strip().split()[0] if line.count(":") >= 3 else ""
            kinds.append(kind.lower())
    return kinds


def _animation_frames(animation: Any) -> tuple[float, tuple[str, ...], np.ndarray]:
    try:
        fps = float(animation.fps)
        names = tuple(str(n) for n in animation.marker_names)
        xyz = np.asarray(animation.xyz_mm, dtype=np.float64)
    except AttributeError as exc:
        raise InputError(f"cannot render {type(animation).__name__}: it has no {exc.name}: pass an Animation "
                         "from synthesis.animate") from None
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"the animation's frame rate {fps} is not a positive number: synthesize it again with --fps")
    if xyz.ndim != 3 or xyz.shape[2] != 3 or xyz.shape[1] != len(names):
        raise InputError(f"the animation's xyz_mm has shape {xyz.shape}, expected (F, {len(names)}, 3): "
                         "synthesize it again")
    if len(xyz) == 0:
        raise InputError("the animation has no frames: synthesize a longer text")
    return fps, names, xyz


def _reorder(xyz: np.ndarray, names: tuple[str, ...], layout_names: Sequence[str]) -> np.ndarray:
    """(F, K_anim, 3) in ``names`` order -> (F, K, 3) in ``layout_names`` order (NaN where absent)."""
    if tuple(layout_names) == names:
        return xyz
    unknown = sorted(set(names) - set(layout_names))
    if unknown:
        raise InputError(f"the animation has markers the layout does not know ({', '.join(unknown[:3])}): "
                         "render it with the database it was synthesized from")
    index = {n: i for i, n in enumerate(names)}
    out = np.full((len(xyz), len(layout_names), 3), np.nan)
    for k, name in enumerate(layout_names):
        if name in index:
            out[:, k] = xyz[:, index[name]]
    return out


def _layout_of(database: Any) -> Layout | None:
    """The database's own layout (groups, rigid flags, roles), else the built-in one it names."""
    layout = getattr(database, "layout", None)
    if isinstance(layout, Layout):
        return layout
    name = getattr(database, "layout_name", None)
    return load_layout(name) if isinstance(name, str) and name in builtin_layouts() else None


def _ffmpeg_args(size: tuple[int, int], fps: float, audio: Path | None) -> list[str]:
    rate = str(Fraction(fps).limit_denominator(1001))
    args = ["-hide_banner", "-loglevel", "error", "-y",
            "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{size[0]}x{size[1]}", "-r", rate, "-i", "-"]
    if audio is not None:
        args += ["-i", str(audio), "-map", "0:v:0", "-map", "1:a:0", "-c:a", "aac", "-b:a", AUDIO_BITRATE]
    return args + ["-c:v", "libx264", "-preset", H264_PRESET, "-crf", str(H264_CRF), "-pix_fmt", "yuv420p",
                   "-r", rate, "-movflags", "+faststart", "-f", "mp4"]


def _encode(frames, out: Path, size: tuple[int, int], fps: float, audio: Path | None) -> None:
    """Pipe RGB frames (H, W, 3) uint8 from the iterable into ffmpeg, writing ``out``."""
    check = "check the output folder" + (f" and the sound file {audio}" if audio is not None else "")
    with FfmpegPipe(_ffmpeg_args(size, fps, audio), out, what="the preview video", check=check) as pipe:
        for frame in frames:
            if not pipe.write(np.ascontiguousarray(frame, dtype=np.uint8).tobytes()):
                break  # ffmpeg stopped early: closing says why


def render_video(animation: Any, out_path: str | Path, mesh: Any = None, neutral_mm: np.ndarray | None = None,
                 marker_names: Sequence[str] | None = None, audio_wav: str | Path | None = None,
                 size: tuple[int, int] = (640, 480), progress: Progress = silent, *, database: Any = None,
                 view: str = "front", show_markers: bool = True, layout: Layout | None = None,
                 notice: Callable[[str], None] | None = None) -> Path:
    """Render every frame of ``animation`` and write an MP4 (H.264, yuv420p; AAC audio if any) to
    ``out_path``.  Returns the path.

    mesh / neutral_mm (K, 3) mm / marker_names (K,): the face and layout to render; each one not given
    is taken from ``database`` (``.face``, ``.neutral_mm``, ``.layout_names``).  No mesh anywhere
    gives the marker puppet.  audio_wav: a sound file to mux; default the animation's ``audio_wav``.
    size: (width, height) px, even numbers (H.264 4:2:0).  progress(stage, done, total) per frame.
    notice(line): called once after the video is written with anything the viewer should know
    (frames with unmeasured markers, filled from the face's model), for the caller to print on its
    own line.
    """
    fps, names, xyz = _animation_frames(animation)
    if database is not None:
        mesh = database.face if mesh is None else mesh
        neutral_mm = database.neutral_mm if neutral_mm is None else neutral_mm
        marker_names = database.layout_names if marker_names is None else marker_names
        layout = _layout_of(database) if layout is None else layout
    if neutral_mm is None:
        raise InputError("the preview needs the neutral face: pass neutral_mm= (or database=) to render_video")
    marker_names = names if marker_names is None else tuple(marker_names)
    if len(size) != 2 or any(int(v) % 2 for v in size):
        raise InputError(f"preview size {tuple(size)} must be two even numbers of pixels (H.264 4:2:0): "
                         "use e.g. 640x480")
    audio = audio_wav if audio_wav is not None else getattr(animation, "audio_wav", None)
    audio = None if audio is None else Path(audio)
    if audio is not None and not audio.is_file():
        raise InputError(f"sound file {audio} is missing: give an existing WAV or leave the audio out")
    frames_xyz = _reorder(xyz, names, marker_names)
    out_path = Path(out_path)
    total = len(frames_xyz)
    with PreviewRenderer(mesh, neutral_mm, marker_names, layout=layout, size=tuple(int(v) for v in size),
                         show_markers=show_markers, view=view) as renderer:

        def frames():
            for i, frame_xyz in enumerate(frames_xyz):
                image = renderer.render(frame_xyz)
                progress(PROGRESS_STAGE, i + 1, total)
                yield image

        progress(PROGRESS_STAGE, 0, total)
        with atomic_path(out_path) as tmp:
            _encode(frames(), tmp, renderer.size, fps, audio)
        held = renderer.missing_marker_frames
    if held and notice is not None:
        notice(f"{held} of {total} preview frames had markers the database did not measure: they were taken from "
               "the face's model (the mirror partner, else interpolated from the measured neighbours) and are not "
               "drawn as dots")
    return out_path

