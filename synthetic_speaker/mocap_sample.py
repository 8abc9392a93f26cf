"""``workbench sample OUT --mocap``: the synthetic speaker recorded by an ideal optical mocap system.

The same speaker, units, sentences and head motion as the video sample of the same seed (the truth
is computed the same way, frame by frame at ``t = i / fps``), written as a mocap capture
(CONTRACT.md section 1b) instead of videos: every take's true world positions (``xyz_world_mm``,
the front camera frame) as ``take.c3d`` (or ``take.trc``), with labels as Vicon Nexus writes them
(``SYN01:lip_outer_00``: a subject prefix the build takes off), no calibration and no rendering.

``layout.toml`` is paper56 with each marker's ``xyz`` where it sits on this synthetic head (the
truth's ``/layout/neutral_mm``), so the canonical head frame of a build is the truth's and the
built database can be compared with the truth without alignment.  ``truth.h5`` follows
docs/truth.md; with no render its ``visible`` has no depth test (in the image and facing the
camera) and ``blur_samples`` is 1.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from db.atomic import atomic_dir, check_replaceable
from db.c3d_io import write_c3d
from db.layout import DEFAULT_LAYOUT, load_layout
from db.phones import phone
from db.progress import Progress, silent
from db.schema import software_version
from db.trc_io import write_trc
from synthetic_speaker import head_mesh as hm
from synthetic_speaker import motion as mo
from synthetic_speaker.generate import SPEAKER_ID, SampleRequest, sentence_plan
from synthetic_speaker.rig import CAMERA_NAMES, HEAD_R0, HEAD_T0_MM, make_rig
from synthetic_speaker.speaker import Speaker
from synthetic_speaker.takes import TakeTruth, facing
from synthetic_speaker.writer import write_ply, write_toml, write_truth

FORMATS = ("c3d", "trc")
LAYOUT_FILE = "layout.toml"


def take_truth(speaker: Speaker, timeline: mo.Timeline, cameras, head_motion: float) -> TakeTruth:
    """The truth of one take without rendering it (see the module docstring)."""
    K, C, N = len(speaker.markers), len(cameras), timeline.frames
    truth = TakeTruth(name=timeline.name, xyz_head_mm=np.empty((N, K, 3)), xyz_world_mm=np.empty((N, K, 3)),
                      head_R=np.empty((N, 3, 3)), head_t_mm=np.empty((N, 3)), uv_px=np.empty((C, N, K, 2)),
                      visible=np.zeros((C, N, K), dtype=bool),
                      articulation=np.empty((N, len(speaker.param_names))), aperture_mm=np.empty(N),
                      syllables=timeline.syllables, boundaries_s=np.asarray(timeline.boundaries_s, dtype=np.float64),
                      blur_samples=np.ones(N, dtype=np.int16))
    for i in range(N):
        t = np.array([i / timeline.fps])
        params = timeline.params_at(t)[0]
        if head_motion:
            Rs, ts = timeline.pose_at(t, HEAD_R0, HEAD_T0_MM)
            R, tt = Rs[0], ts[0]
        else:
            R, tt = HEAD_R0, HEAD_T0_MM
        st = speaker.state(params)
        world = st.markers_mm @ R.T + tt
        truth.xyz_head_mm[i], truth.xyz_world_mm[i] = st.markers_mm, world
        truth.head_R[i], truth.head_t_mm[i] = R, tt
        truth.articulation[i] = params
        truth.aperture_mm[i] = speaker.deformer.aperture_mm(st.points)
        normals = st.marker_normals @ R.T
        for c, cam in enumerate(cameras):
            uv = cam.project(world)
            w, h = cam.size_px
            inside = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
            truth.uv_px[c, i] = uv
            truth.visible[c, i] = inside & facing(normals, world, cam)
    return truth


def _layout_toml(layout, neutral_mm: np.ndarray) -> dict:
    markers = [{"name": m.name, "group": m.group, "rigid": m.rigid, "xyz": [float(v) for v in xyz]}
               for m, xyz in zip(layout.markers, neutral_mm)]
    roles = {r: list(v) if isinstance(v, tuple) else v for r, v in layout.roles.items()}
    return {"name": f"{layout.name}_{SPEAKER_ID}", "marker": markers, "roles": roles}


def _write_take(folder: Path, truth: TakeTruth, labels: list[str], fps: float, fmt: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    writer = write_c3d if fmt == "c3d" else write_trc
    writer(folder / f"take.{fmt}", truth.xyz_world_mm, labels, fps)


def generate_mocap_capture(request: SampleRequest, fmt: str = "c3d", progress: Progress = silent) -> Path:
    """Write the mocap capture of ``request`` (takes as ``fmt``: c3d or trc); returns its path."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown mocap format {fmt!r}")
    out = Path(request.out_dir)
    check_replaceable(out, request.force)
    layout = load_layout(DEFAULT_LAYOUT)
    progress("building the synthetic speaker", 0, 1)
    speaker = Speaker(layout, seed=request.seed)
    cameras = make_rig(request.size_px)
    head = request.options.head_motion
    plan = sentence_plan(request.units, request.sentences, request.seed, request.preset.syllables,
                         request.preset.scripted)
    timelines = {("unit", s): mo.unit_timeline(phone(s), request.fps, request.seed, head) for s in request.units}
    timelines.update({("sentence", n): mo.sentence_timeline(n, [phone(s) for s in syl], request.fps, request.seed, head)
                      for n, syl, _ in plan})
    labels = [f"{SPEAKER_ID}:{name}" for name in layout.names]
    results: dict = {"unit": {}, "sentence": {}}
    with atomic_dir(out) as tmp:
        for i, ((kind, name), tl) in enumerate(timelines.items()):
            progress("recording", i, len(timelines))
            truth = take_truth(speaker, tl, cameras, head)
            results[kind][name] = truth
            _write_take(tmp / f"{kind}s" / name, truth, labels, request.fps, fmt)
        progress("recording", len(timelines), len(timelines))
        for name, syl, text in plan:
            write_toml(tmp / "sentences" / name / "sentence.toml", {
                "syllables": list(syl), "boundaries_s": [round(float(b), 6) for b in timelines[("sentence", name)]
                                                         .boundaries_s], "text": text})
        write_toml(tmp / LAYOUT_FILE, _layout_toml(layout, speaker.neutral_mm))
        write_toml(tmp / "capture.toml", {
            "source": "mocap", "speaker": SPEAKER_ID, "fps": float(request.fps), "layout": LAYOUT_FILE,
            "synthetic": {"generator": "workbench sample --mocap", "seed": int(request.seed),
                          "preset": request.preset.name, "format": fmt, "truth": "truth.h5",
                          "face_mesh": "face_mesh.ply", "software_version": software_version()}})
        face_v, face_f = speaker.head.skin_surface()
        write_truth(tmp / "truth.h5",
                    attrs={"fps": float(request.fps), "seed": int(request.seed), "speaker": SPEAKER_ID,
                           "layout": DEFAULT_LAYOUT, "cameras": list(CAMERA_NAMES),
                           "size_px": np.array(request.size_px, dtype=np.int64),
                           "software_version": software_version(), "source": "mocap"},
                    names=layout.names, neutral_mm=speaker.neutral_mm, cameras=cameras,
                    units=results["unit"], sentences=results["sentence"], board_R=np.zeros((0, 3, 3)),
                    board_t_mm=np.zeros((0, 3)), face_vertices_mm=face_v, face_faces=face_f,
                    param_names=speaker.param_names, marker_diameter_mm=speaker.markers.diameter_mm)
        write_ply(tmp / "face_mesh.ply", *hm.face_mesh_surface())
    return out
