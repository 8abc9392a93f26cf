"""Preview renderer speed (frames/s at 640x480, ratio to real time at 25 fps) and deformation accuracy.

    .venv/bin/python bench/bench_preview.py [--frames 100]

Speed: PreviewRenderer.render on a mouth opening and closing, for the stand-in head, the synthetic
speaker's head (when synthetic_speaker is there), and the marker puppet, front and three-quarter
views; then render_video end to end (render + H.264/AAC encode).  The target is real time: 25
frames/s.  For each head, in the same run: plain pyvista drawing the same mesh with its points
replaced every frame (the peer; the ratio is printed), and the milliseconds per frame of each step.
Accuracy: the synthetic speaker deforms its own head from articulation parameters; its markers drive
FaceDeformer on the same neutral head, and the skin vertex error against the speaker's own surface is
printed (rms, 95th percentile, and rms relative to the rms motion of the moving skin).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import wave
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from db.layout import load_layout  # noqa: E402
from synthesis.preview.deform import FaceDeformer  # noqa: E402
from synthesis.preview.mesh_io import load_face_mesh  # noqa: E402
from synthesis.preview.renderer import PreviewRenderer  # noqa: E402
from synthesis.preview.standin import standin_head  # noqa: E402
from synthesis.preview.video import render_video  # noqa: E402

REAL_TIME_FPS = 25.0
SIZE = (640, 480)


def synthetic_head(layout):
    """(FaceMesh, neutral (K, 3), truth deformer, marker map, head, shipped FaceMesh) of the synthetic
    speaker, or None.  The first mesh is the speaker's own full head (the accuracy reference); the last
    is the skin a capture ships as face_mesh.ply (what the preview draws: the speed figures)."""
    try:
        from db.records import FaceMesh
        from synthetic_speaker.deform import Deformer
        from synthetic_speaker.head_mesh import build_head, face_mesh_surface
        from synthetic_speaker.markers import attach_markers
    except ImportError:
        return None
    head = build_head()
    markers = attach_markers(head, layout)
    shipped_v, shipped_f = face_mesh_surface()
    return (FaceMesh(vertices_mm=head.vertices_mm, faces=head.faces), markers.centre @ head.vertices_mm,
            Deformer(head), markers, head, FaceMesh(vertices_mm=shipped_v, faces=shipped_f))


def talking(neutral: np.ndarray, names: list[str], frames: int) -> np.ndarray:
    """(F, K, 3): the mouth opening to 12 mm and closing, three times."""
    lower = np.array(["_lower_" in n for n in names])
    chin = np.array([n in ("chin_c", "jaw_l") for n in names])
    profile = np.clip(1 - (neutral[:, 0] / 27.0) ** 2, 0, 1)
    opening = 6.0 * (1 - np.cos(np.linspace(0, 6 * np.pi, frames)))
    xyz = np.repeat(neutral[None], frames, axis=0)
    xyz[:, lower, 1] -= opening[:, None] * profile[lower]
    xyz[:, chin, 1] -= opening[:, None]
    return xyz


def time_renderer(mesh, neutral, names, frames_xyz, view: str) -> float:
    with PreviewRenderer(mesh, neutral, names, size=SIZE, view=view) as renderer:
        renderer.render(frames_xyz[0])  # first frame uploads everything
        start = time.perf_counter()
        for xyz in frames_xyz:
            renderer.render(xyz)
        return len(frames_xyz) / (time.perf_counter() - start)


def stages(mesh, neutral, names, frames_xyz) -> dict[str, float]:
    """Milliseconds per frame of each step of ``PreviewRenderer.render`` (front view): deformation,
    normals, render (rasterize), read-back; and the triangles drawn of the mesh's."""
    out = {"deform": 0.0, "normals": 0.0, "render": 0.0, "read-back": 0.0}
    with PreviewRenderer(mesh, neutral, names, size=SIZE) as r:
        r.render(frames_xyz[0])
        moving = r.deformer.moving
        for xyz in frames_xyz:
            t0 = time.perf_counter()
            moved, _ = r.deformer.deform_moving(xyz)
            r._vertices[moving] = moved
            r._face_poly.points[moving] = moved
            t1 = time.perf_counter()
            r._normals(r._vertices, r._normal_view)
            r._face_poly.GetPoints().Modified()
            r._face_poly.GetPointData().GetNormals().Modified()
            t2 = time.perf_counter()
            r._plotter.ren_win.Render()
            t3 = time.perf_counter()
            r._grab.Modified()
            r._grab.Update()
            t4 = time.perf_counter()
            for key, dt in zip(out, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                out[key] += dt * 1e3 / len(frames_xyz)
        out["triangles drawn"] = r.triangles_drawn
    out["triangles"] = len(load_face_mesh(mesh).faces)
    return out


def plain_pyvista(mesh, neutral, names, frames_xyz_vertices: np.ndarray) -> float:
    """Frames/s of plain pyvista drawing the same mesh at the same size off screen, from the preview's
    camera, without multisampling (as the preview), its points replaced every frame (the positions
    computed beforehand), rendered and read back the same way: the peer."""
    import copy

    import pyvista as pv
    from vtkmodules.vtkRenderingCore import vtkWindowToImageFilter

    with PreviewRenderer(mesh, neutral, names, size=SIZE) as ours:
        cam = ours._plotter.camera
        view = (cam.position, cam.focal_point, cam.up, cam.view_angle, cam.clipping_range)
    faces = load_face_mesh(mesh).faces
    poly = pv.PolyData(frames_xyz_vertices[0].astype(np.float32),
                       np.column_stack([np.full(len(faces), 3), faces]).ravel())
    theme = copy.deepcopy(pv.global_theme)
    theme.multi_samples = 0
    plotter = pv.Plotter(off_screen=True, window_size=list(SIZE), theme=theme)
    try:
        plotter.add_mesh(poly, color=(0.85, 0.65, 0.55), smooth_shading=True)
        cam = plotter.camera
        cam.position, cam.focal_point, cam.up, cam.view_angle, cam.clipping_range = view
        plotter.show(auto_close=False)
        grab = vtkWindowToImageFilter()
        grab.SetInput(plotter.ren_win)
        grab.SetInputBufferTypeToRGB()
        grab.ReadFrontBufferOff()
        grab.ShouldRerenderOff()
        start = time.perf_counter()
        for vertices in frames_xyz_vertices:
            poly.points[:] = vertices
            poly.Modified()
            plotter.ren_win.Render()
            grab.Modified()
            grab.Update()
        return len(frames_xyz_vertices) / (time.perf_counter() - start)
    finally:
        plotter.close()


def write_wav(path: Path, seconds: float, rate: int = 16000) -> Path:
    t = np.arange(int(seconds * rate)) / rate
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes((0.2 * np.sin(2 * np.pi * 200 * t) * 32767).astype(np.int16).tobytes())
    return path


def accuracy(synth, names) -> None:
    from synthetic_speaker.articulation import PARAM_INDEX, P
    from synthetic_speaker.head_mesh import SKIN

    mesh, neutral, truth, markers, head, _ = synth
    deformer = FaceDeformer(mesh.vertices_mm, neutral, marker_names=names, faces=mesh.faces)
    skin = (head.part == SKIN) & (mesh.vertices_mm[:, 2] > 20.0)
    poses = {"open (jaw 12 deg, aperture 14 mm)": {"jaw_deg": 12, "lip_aperture_mm": 14},
             "rounded (u)": {"lip_rounding": 1, "lip_protrusion_mm": 3, "lip_aperture_mm": 5, "jaw_deg": 4},
             "spread (i)": {"lip_spread": 1, "jaw_deg": 3, "lip_aperture_mm": 3}}
    print("\ndeformation vs the synthetic speaker's own surface (front skin vertices, mm):")
    for label, values in poses.items():
        p = np.zeros(P)
        for key, value in values.items():
            p[PARAM_INDEX[key]] = value
        true_vertices = truth.deform(p)
        err = np.linalg.norm(deformer.deform(markers.centre @ true_vertices) - true_vertices, axis=1)[skin]
        motion = np.linalg.norm(true_vertices - mesh.vertices_mm, axis=1)[skin]
        moving = motion > 0.5
        rel = np.sqrt(np.mean(err[moving] ** 2)) / np.sqrt(np.mean(motion[moving] ** 2))
        print(f"  {label:36s} rms {np.sqrt(np.mean(err ** 2)):5.2f}  p95 {np.percentile(err, 95):5.2f}  "
              f"max motion {motion.max():5.1f}  rms error / rms motion {rel:4.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    args = parser.parse_args()
    layout = load_layout("paper56")
    names = layout.names
    print(f"machine load (1 min) {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; {SIZE[0]}x{SIZE[1]} px")
    standin = standin_head(layout.neutral_mm, names)
    cases = [("stand-in head", standin.mesh, standin.neutral_mm)]
    synth = synthetic_head(layout)
    if synth is not None:
        cases.append(("synthetic speaker head", synth[5], synth[1]))
    cases.append(("marker puppet", None, standin.neutral_mm))
    print(f"{'scene':24s} {'vertices':>9s} {'view':>14s} {'frames/s':>9s} {'x real time @25':>16s}")
    for label, mesh, neutral in cases:
        frames_xyz = talking(neutral, names, args.frames)
        for view in ("front", "three_quarter"):
            fps = time_renderer(mesh, neutral, names, frames_xyz, view)
            count = "-" if mesh is None else str(len(mesh.vertices_mm))
            print(f"{label:24s} {count:>9s} {view:>14s} {fps:9.1f} {fps / REAL_TIME_FPS:16.2f}")
        if mesh is not None:
            deformer = FaceDeformer(mesh.vertices_mm, neutral, marker_names=names, faces=mesh.faces)
            vertices = np.stack([deformer.deform(xyz) for xyz in frames_xyz]).astype(np.float32)
            peer = plain_pyvista(mesh, neutral, names, vertices)
            ours = time_renderer(mesh, neutral, names, frames_xyz, "front")  # again, beside the peer
            steps = stages(mesh, neutral, names, frames_xyz)
            print(f"{'':24s} plain pyvista, same mesh: {peer:.1f} frames/s; ours (front, again) {ours:.1f}: "
                  f"{ours / peer:.2f}x the peer")
            print(f"{'':24s} ms/frame: " + ", ".join(f"{k} {v:.2f}" for k, v in steps.items()
                                                     if not k.startswith("triangles"))
                  + f"; triangles drawn {steps['triangles drawn']} of {steps['triangles']}")
    mesh, neutral = cases[1][1], cases[1][2]
    anim = SimpleNamespace(fps=REAL_TIME_FPS, marker_names=tuple(names), xyz_mm=talking(neutral, names, args.frames),
                           audio_wav=None)
    with tempfile.TemporaryDirectory() as tmp:
        wav = write_wav(Path(tmp) / "speech.wav", args.frames / REAL_TIME_FPS)
        start = time.perf_counter()
        render_video(anim, Path(tmp) / "preview.mp4", mesh=mesh, neutral_mm=neutral, marker_names=names,
                     audio_wav=wav, size=SIZE)
        fps = args.frames / (time.perf_counter() - start)
        size_kb = (Path(tmp) / "preview.mp4").stat().st_size / 1024
    print(f"render_video ({cases[1][0]}, H.264 + AAC): {fps:.1f} frames/s, {fps / REAL_TIME_FPS:.2f}x real time "
          f"at 25 fps, {size_kb:.0f} KB for {args.frames} frames")
    if synth is not None:
        accuracy(synth, names)


if __name__ == "__main__":
    main()
