"""The apparent motion bound (NOTES.md section 5): how far a point may jump between frames on the
screen and still be seen as moving continuously.

The paper fits psychophysics data (viewer 1 m from the screen) with a logarithm of the frame rate F::

    D(F) = 15.45 ln F - 24.6   [screen pixels per frame]     D(15) = 17.2,  D(25) = 25.1

(eq. 6 in our notes; printed as (7) in the paper text).  Turning millimetres on the face into
screen pixels needs the display scale, an explicit setting: ``px_per_mm``.  The default describes
the preview (640 x 480 px) framing about 240 mm of head height: 2 px/mm.  The screen step is the
displacement in the frontal image plane (x, y of the normalized head frame); motion along z
(protrusion) does not move a point on a frontal view.
"""

from __future__ import annotations

import math

import numpy as np

from db.errors import InputError

#: eq. 6: D(F) = APPARENT_MOTION_A_PX * ln F - APPARENT_MOTION_B_PX.
APPARENT_MOTION_A_PX = 15.45
#: eq. 6: the offset of the fit.
APPARENT_MOTION_B_PX = 24.6
#: Below this frame rate D(F) <= 0: the fit says no step reads as continuous motion.
MIN_APPARENT_MOTION_FPS = math.exp(APPARENT_MOTION_B_PX / APPARENT_MOTION_A_PX)  # ~4.92 fps
#: Preview height (px) and the head height it frames (mm): the default display scale.
PREVIEW_HEIGHT_PX = 480
PREVIEW_VIEW_HEIGHT_MM = 240.0
DEFAULT_PX_PER_MM = PREVIEW_HEIGHT_PX / PREVIEW_VIEW_HEIGHT_MM


def apparent_motion_step_px(fps: float) -> float:
    """D(F) of eq. 6: the largest screen step (px per frame) still seen as continuous at ``fps``."""
    if not fps > MIN_APPARENT_MOTION_FPS:
        raise InputError(
            f"the apparent motion bound is only defined above {MIN_APPARENT_MOTION_FPS:.2f} fps (got {fps}): "
            "raise --fps or use --blend bezier"
        )
    return APPARENT_MOTION_A_PX * math.log(fps) - APPARENT_MOTION_B_PX


def px_per_mm_for_view(height_px: int, view_height_mm: float = PREVIEW_VIEW_HEIGHT_MM) -> float:
    """Display scale of a view ``height_px`` pixels tall that frames ``view_height_mm`` of head."""
    if height_px <= 0 or view_height_mm <= 0:
        raise InputError(f"a view needs a positive size (got {height_px} px for {view_height_mm} mm)")
    return height_px / view_height_mm


def step_bound_mm(fps: float, px_per_mm: float) -> float:
    """D(F) converted to mm per frame on the face at display scale ``px_per_mm``."""
    if not px_per_mm > 0:
        raise InputError(f"the display scale must be positive (got {px_per_mm} px/mm): set --px-per-mm")
    return apparent_motion_step_px(fps) / px_per_mm


def screen_steps_mm(xyz_mm: np.ndarray) -> np.ndarray:
    """Per-frame displacement of each marker in the frontal image plane.

    ``xyz_mm`` (..., F, K, 3) -> (..., F-1, K) in mm (NaN where a position is NaN)."""
    xyz = np.asarray(xyz_mm, dtype=np.float64)
    delta = np.diff(xyz[..., :2], axis=-3)
    return np.sqrt(np.sum(delta**2, axis=-1))
