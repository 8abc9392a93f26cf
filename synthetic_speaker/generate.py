"""``workbench sample``: generate a complete synthetic capture folder with its truth.

:func:`generate_capture` renders the calibration video, the units and the
sentences of a :class:`SampleRequest` (in ``jobs`` worker processes, each with
its own render window; every take's randomness comes from (seed, take name),
so the result does not depend on ``jobs``), writes capture.toml,
sentence.toml files, truth.h5 and face_mesh.ply, and swaps the folder in
atomically (:func:`db.atomic.atomic_dir`).  The markers are those of the request's layout (a
built-in one, a layout file or a ring spec: :mod:`synthetic_speaker.layouts`); a capture whose
layout is not a built-in one as it stands, or whose layout was measured (:class:`LayoutMeasurement`),
carries it as ``layout.toml``.
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from db.atomic import atomic_dir, check_replaceable, write_text_atomic
from db.errors import InputError
from db.layout import DEFAULT_LAYOUT, builtin_layouts
from db.phones import nearest_syllables, normalize_syllable, phone
from db.progress import Progress, silent
from db.schema import software_version
from db.visemes import default_grouping, example_character
from synthetic_speaker import head_mesh as hm
from synthetic_speaker import motion as mo
from synthetic_speaker.board import BoardSpec
from synthetic_speaker.imaging import distortion_margin_px
from synthetic_speaker.layouts import layout_toml, measured_layout, resolve_layout
from synthetic_speaker.presets import Preset, get_preset, preset_units
from synthetic_speaker.rig import CAMERA_NAMES, make_rig
from synthetic_speaker.speaker import Speaker
from synthetic_speaker.takes import RenderOptions, TakeRenderer
from synthetic_speaker.writer import VideoSink, capture_toml, write_ply, write_toml, write_truth

SPEAKER_ID = "SYN01"
#: The capture's own layout file, when it has one.
LAYOUT_FILE = "layout.toml"


@dataclass(frozen=True)
class LayoutMeasurement:
    """How the capture's ``layout.toml`` positions were measured (:func:`synthetic_speaker.layouts.measured_layout`):
    the median error ``noise_mm`` and ``outliers`` markers off by ``outlier_mm``."""

    noise_mm: float = 1.0
    outliers: int = 0
    outlier_mm: float = 3.0


@dataclass(frozen=True)
class SampleRequest:
    """What to generate.  ``units`` resolved syllables; ``sentences`` count; ``size_px`` (w, h);
    ``layout``: a built-in name, a layout file or a ring spec, without the markers ``drop_markers``;
    ``measurement``: None = ``layout.toml`` (if any) holds the layout's own positions."""

    out_dir: Path
    units: tuple[str, ...]
    sentences: int
    seed: int
    size_px: tuple[int, int] = (640, 480)
    fps: float = 25.0
    preset: Preset = field(default_factory=lambda: get_preset("sample"))
    jobs: int = 2
    force: bool = False
    options: RenderOptions = RenderOptions()
    layout: str = DEFAULT_LAYOUT
    drop_markers: tuple[str, ...] = ()
    measurement: LayoutMeasurement | None = None


def resolve_units(text: str | None, preset: Preset) -> tuple[str, ...]:
    """``--units``: None -> the preset's units; ``all`` -> the 105 units of the default
    grouping; else comma-separated syllables (each checked; unknown -> InputError)."""
    if text is None:
        return tuple(preset_units(preset))
    if text.strip().lower() == "all":
        return tuple(default_grouping().units())
    out: list[str] = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        key = normalize_syllable(item)
        try:
            p = phone(key)
        except InputError:
            raise InputError(f"unknown unit {item!r} in --units: did you mean "
                             f"{', '.join(nearest_syllables(key))}?") from None
        if p.syllable not in out:
            out.append(p.syllable)
    if not out:
        raise InputError("--units is empty: give syllables like 'ba,ma,fu' or 'all'")
    return tuple(out)


def sentence_plan(units: tuple[str, ...], count: int, seed: int, syllables: tuple[int, int],
                  scripted: tuple[tuple[str, tuple[str, ...]], ...] = ()) -> list[tuple[str, tuple[str, ...], str]]:
    """(name, syllables, text) of each sentence.  The first ones are the preset's scripted
    sentences whose visemes are all recorded; the rest are drawn deterministically from
    (seed, sentence name) among the syllables whose viseme (default grouping) has a recorded
    unit, so synthesis can rebuild them: with the grouping's own units that is exactly the
    syllables ``s`` with ``unit_for(s)`` recorded."""
    from db.phones import PHONES

    grouping = default_grouping()
    recorded = {grouping.viseme_of(u) for u in units}
    allowed = sorted(p.syllable for p in PHONES if grouping.viseme_of(p.syllable) in recorded)
    plan = []
    usable = [(text, syl) for text, syl in scripted if all(grouping.viseme_of(s) in recorded for s in syl)]
    for k in range(count):
        name = f"s{k + 1:02d}"
        if k < len(usable):
            plan.append((name, tuple(usable[k][1]), usable[k][0]))
            continue
        rng = mo.take_rng(seed, f"sentence-text:{name}")
        n = int(rng.integers(syllables[0], syllables[1] + 1))
        picks = tuple(allowed[int(i)] for i in rng.integers(0, len(allowed), n))
        plan.append((name, picks, "".join(example_character(s) for s in picks)))
    return plan


# --- worker side -----------------------------------------------------------------------------------

_STATE: dict = {}


def _worker_renderer() -> TakeRenderer:
    if "renderer" not in _STATE:
        _STATE["renderer"] = TakeRenderer(_STATE["speaker"], _STATE["cameras"], _STATE["margin"], _STATE["options"])
    return _STATE["renderer"]


def _run_task(task: tuple) -> tuple:
    kind, name, folder, fps, seed, crf = task[:6]
    renderer = _worker_renderer()
    cams = _STATE["cameras"]
    sinks: list[VideoSink] = []
    try:
        sinks += [VideoSink(Path(folder) / f"{c.name}.mp4", c.size_px, fps, crf) for c in cams]
        if kind == "calibration":
            result = renderer.render_board(task[6], fps, seed, sinks)
        else:
            result = renderer.render(task[6], seed, sinks)
    except BaseException:
        for s in sinks:
            s.kill()
        raise
    for i, s in enumerate(sinks):
        try:
            s.close()
        except BaseException:
            for rest in sinks[i + 1:]:
                rest.kill()
            raise
    return kind, name, result


def _init_pool(state: dict) -> None:
    _STATE.update(state)


def _timeline_frames(fps: float) -> int:
    from synthetic_speaker.board import CALIBRATION_S

    return int(round(CALIBRATION_S * fps))


def _layout_provenance(request: SampleRequest) -> dict:
    """How the capture's layout was made, for the ``[synthetic]`` table (nothing for the default)."""
    out: dict = {}
    if request.layout != DEFAULT_LAYOUT or request.drop_markers:
        out["layout"] = request.layout
    if request.drop_markers:
        out["drop_markers"] = list(request.drop_markers)
    if request.measurement is not None:
        m = request.measurement
        out.update(layout_noise_mm=float(m.noise_mm), layout_outliers=int(m.outliers),
                   layout_outlier_mm=float(m.outlier_mm))
    return out


def generate_capture(request: SampleRequest, progress: Progress = silent) -> Path:
    """Generate the capture folder of ``request``; returns its path."""
    out = Path(request.out_dir)
    if request.fps <= 0:
        raise InputError(f"bad --fps {request.fps}: the frame rate must be positive (e.g. 25)")
    check_replaceable(out, request.force)
    layout = resolve_layout(request.layout, tuple(request.drop_markers))
    progress("building the synthetic speaker", 0, 1)
    speaker = Speaker(layout, seed=request.seed)
    own_file = request.measurement is not None or request.layout not in builtin_layouts() or bool(request.drop_markers)
    written = layout
    if request.measurement is not None:
        m = request.measurement
        written, _ = measured_layout(layout, speaker.neutral_mm, m.noise_mm, m.outliers, m.outlier_mm, request.seed)
    _ = speaker.atlas  # made once here, shared by the forked workers
    cameras = make_rig(request.size_px)
    margin = distortion_margin_px(cameras)
    board = BoardSpec()
    preset = request.preset
    units = {s: mo.unit_timeline(phone(s), request.fps, request.seed, request.options.head_motion)
             for s in request.units}
    plan = sentence_plan(request.units, request.sentences, request.seed, preset.syllables, preset.scripted)
    sentences = {name: mo.sentence_timeline(name, [phone(s) for s in syl], request.fps, request.seed,
                                            request.options.head_motion) for name, syl, _ in plan}
    total = _timeline_frames(request.fps) + sum(t.frames for t in units.values()) + sum(
        t.frames for t in sentences.values())
    with atomic_dir(out) as tmp:
        tasks = [("calibration", "calibration", str(tmp / "calibration"), request.fps, request.seed, preset.crf,
                  board, _timeline_frames(request.fps))]
        tasks += [("unit", s, str(tmp / "units" / s), request.fps, request.seed, preset.crf, tl, tl.frames)
                  for s, tl in units.items()]
        tasks += [("sentence", n, str(tmp / "sentences" / n), request.fps, request.seed, preset.crf, tl, tl.frames)
                  for n, tl in sentences.items()]
        for t in tasks:
            Path(t[2]).mkdir(parents=True, exist_ok=True)
        state = {"speaker": speaker, "cameras": cameras, "margin": margin, "options": request.options}
        results: dict = {"unit": {}, "sentence": {}}
        frames_of = {(t[0], t[1]): t[7] for t in tasks}
        done = 0
        progress("rendering", 0, total)
        jobs = max(1, min(int(request.jobs), len(tasks)))
        if jobs == 1:
            _init_pool(state)
            try:
                for t in tasks:
                    kind, name, res = _run_task(t)
                    results.setdefault(kind, {})[name] = res
                    done += frames_of[(kind, name)]
                    progress("rendering", done, total)
            finally:
                if "renderer" in _STATE:
                    _STATE.pop("renderer").close()
        else:
            ctx = mp.get_context("fork")
            # longest first, so the last worker does not finish long after the others
            order = sorted(tasks, key=lambda t: -t[7])
            with ctx.Pool(jobs, initializer=_init_pool, initargs=(state,)) as pool:
                for kind, name, res in pool.imap_unordered(_run_task, order):
                    results.setdefault(kind, {})[name] = res
                    done += frames_of[(kind, name)]
                    progress("rendering", done, total)
        progress("writing truth", 0, 1)
        board_R, board_t = results["calibration"]["calibration"]
        for name, syl, text in plan:
            tl = sentences[name]
            write_toml(tmp / "sentences" / name / "sentence.toml", {
                "syllables": list(syl), "boundaries_s": [round(float(b), 6) for b in tl.boundaries_s],
                "text": text})
        if own_file:
            write_text_atomic(tmp / LAYOUT_FILE, layout_toml(written))
        write_toml(tmp / "capture.toml", capture_toml(
            SPEAKER_ID, request.fps, CAMERA_NAMES, LAYOUT_FILE if own_file else layout.name, board.to_toml(),
            {"generator": "workbench sample", "seed": int(request.seed), "preset": preset.name,
             "truth": "truth.h5", "face_mesh": "face_mesh.ply", "software_version": software_version(),
             **_layout_provenance(request)}))
        face_v, face_f = speaker.head.skin_surface()
        write_truth(tmp / "truth.h5",
                    attrs={"fps": float(request.fps), "seed": int(request.seed), "speaker": SPEAKER_ID,
                           "layout": layout.name, "cameras": list(CAMERA_NAMES),
                           "size_px": np.array(request.size_px, dtype=np.int64),
                           "software_version": software_version()},
                    names=layout.names, neutral_mm=speaker.neutral_mm, cameras=cameras,
                    units=results["unit"], sentences=results["sentence"], board_R=board_R, board_t_mm=board_t,
                    face_vertices_mm=face_v, face_faces=face_f,
                    param_names=speaker.param_names, marker_diameter_mm=speaker.markers.diameter_mm)
        write_ply(tmp / "face_mesh.ply", *hm.face_mesh_surface())
        progress("writing truth", 1, 1)
    return out
