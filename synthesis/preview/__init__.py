"""The preview: a face mesh deformed by the feature points, rendered off screen to frames and MP4.

- :mod:`.mesh_io` loads a face mesh (the database's ``FaceMesh`` or a PLY/OBJ/STL file);
- :mod:`.roles` works out what each marker is for (upper/lower lip, rigid, mirrored face point);
- :mod:`.deform` precomputes the linear map from marker to vertex displacements;
- :mod:`.shading` per-frame normals, skin and lip colours, the mouth cavity;
- :mod:`.renderer` :class:`PreviewRenderer`, one off-screen plotter reused for every frame;
- :mod:`.video` :func:`render_video`, frames to H.264 MP4 with AAC audio;
- :mod:`.standin` a stand-in head for a database without a mesh of its own.

The names below are imported lazily, so ``import synthesis.preview`` does not load VTK.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "render_video": "synthesis.preview.video",
    "PreviewRenderer": "synthesis.preview.renderer",
    "FaceDeformer": "synthesis.preview.deform",
    "load_face_mesh": "synthesis.preview.mesh_io",
    "standin_head": "synthesis.preview.standin",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'synthesis.preview' has no attribute {name!r}")
