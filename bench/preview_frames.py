"""The pictures of docs/preview.md: the widest-open and the most closed frame of a synthesized
sentence, front and three-quarter, with the lip aperture of each (mm).

    .venv/bin/python bench/preview_frames.py DB.h5 ANIMATION.h5 OUT.png [MOUTH.png]

MOUTH.png: the widest-open frame's mouth at 1280x960, front, markers hidden (where a tear would show).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from db.reader import read_database  # noqa: E402
from synthesis.animation_io import read_animation  # noqa: E402
from synthesis.face_measures import lip_aperture_mm  # noqa: E402
from synthesis.preview.renderer import PreviewRenderer  # noqa: E402
from synthesis.preview.video import _layout_of, _reorder  # noqa: E402

db_path, anim_path, out_stem = sys.argv[1:4]
mouth_path = sys.argv[4] if len(sys.argv) > 4 else None
db = read_database(db_path)
anim = read_animation(anim_path)
layout = _layout_of(db)
xyz = _reorder(anim.xyz_mm, anim.marker_names, db.layout_names)
ap = lip_aperture_mm(xyz, layout)
# the most closed frame inside the sentence: the pauses around it hold the neutral face
inner = np.arange(len(ap))[5:-5]
frames = {"open": int(np.nanargmax(ap)), "closed": int(inner[np.nanargmin(ap[inner])])}
print("aperture mm", {k: round(float(ap[v]), 1) for k, v in frames.items()}, frames)
tiles = []
for view in ("front", "three_quarter"):
    with PreviewRenderer(db.face, db.neutral_mm, db.layout_names, layout=layout, size=(480, 360), view=view) as r:
        tiles.append(np.concatenate([r.render(xyz[f]) for f in frames.values()], axis=1))
cv2.imwrite(out_stem, cv2.cvtColor(np.concatenate(tiles, axis=0), cv2.COLOR_RGB2BGR))
print("wrote", out_stem)
if mouth_path:
    with PreviewRenderer(db.face, db.neutral_mm, db.layout_names, layout=layout, size=(1280, 960),
                         show_markers=False) as r:
        mouth = r.render(xyz[frames["open"]])[600:880, 400:880]
    cv2.imwrite(mouth_path, cv2.cvtColor(mouth, cv2.COLOR_RGB2BGR))
    print("wrote", mouth_path)
