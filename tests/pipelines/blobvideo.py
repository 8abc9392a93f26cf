"""Test-only synthetic marker videos with known truth: dark discs on textured grey skin.

A :class:`BlobScene` holds the truth (``uv_px (F, K, 2)`` disc centres, OpenCV pixel-centre
convention: pixel ``(row i, col j)`` has its centre at ``(x=j, y=i)``), and ``visible (F, K)``.
:func:`write_blob_video` renders it as an H.264 MP4 (anti-aliased discs, optional sensor noise,
a static textured background, so a template's background ring changes as a marker moves: harder
than real skin, which moves with its marker).

Scene makers: :func:`wandering_scene` (smooth sub-pixel motion of a grid of markers),
:func:`occlusion_scene` (one marker hidden for some frames), :func:`close_pass_scene` (two markers
passing within a diameter of each other).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import imageio_ffmpeg
import numpy as np
from scipy.ndimage import gaussian_filter

BACKGROUND_GREY = 165.0
TEXTURE_STD = 9.0  # grey levels of the skin texture
MARKER_DARKNESS = 0.75  # a marker reflects 25 % of the skin's light


@dataclass
class BlobScene:
    """Truth of a blob video: ``uv_px (F, K, 2)``, ``visible (F, K)`` bool, frame ``size_px`` (w, h),
    marker ``diameter_px``, ``fps``."""

    uv_px: np.ndarray
    visible: np.ndarray
    size_px: tuple[int, int] = (320, 240)
    diameter_px: float = 6.0
    fps: float = 25.0

    @property
    def frames(self) -> int:
        return self.uv_px.shape[0]


def skin_texture(size_px: tuple[int, int], seed: int = 0) -> np.ndarray:
    """(H, W) float32 grey skin: low-pass noise around :data:`BACKGROUND_GREY` plus a shading ramp."""
    w, h = size_px
    rng = np.random.default_rng(seed)
    tex = gaussian_filter(rng.normal(size=(h, w)), 2.5)
    tex *= TEXTURE_STD / tex.std()
    yy, xx = np.mgrid[0:h, 0:w]
    ramp = 20.0 * (xx / w - 0.5) + 10.0 * (yy / h - 0.5)
    return (BACKGROUND_GREY + tex + ramp).astype(np.float32)


def render_frame(background: np.ndarray, uv_px: np.ndarray, visible: np.ndarray, diameter_px: float,
                 noise_std: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
    """One (H, W) uint8 frame: discs of ``diameter_px`` centred at ``uv_px (K, 2)`` where ``visible (K,)``.
    Edge coverage is the linear ramp ``clip(r + 0.5 - dist, 0, 1)`` (an unbiased anti-aliased disc)."""
    img = background.copy()
    r = diameter_px / 2.0
    h, w = img.shape
    for (u, v), vis in zip(uv_px, visible):
        if not vis or not np.isfinite(u):
            continue
        x0, x1 = max(int(np.floor(u - r - 2)), 0), min(int(np.ceil(u + r + 2)) + 1, w)
        y0, y1 = max(int(np.floor(v - r - 2)), 0), min(int(np.ceil(v + r + 2)) + 1, h)
        if x0 >= x1 or y0 >= y1:
            continue
        yy, xx = np.mgrid[y0:y1, x0:x1]
        cover = np.clip(r + 0.5 - np.hypot(xx - u, yy - v), 0.0, 1.0)
        img[y0:y1, x0:x1] *= 1.0 - MARKER_DARKNESS * cover
    if noise_std > 0:
        rng = rng or np.random.default_rng(0)
        img = img + rng.normal(0.0, noise_std, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def write_blob_video(path: str | Path, scene: BlobScene, noise_std: float = 0.0, crf: int = 12,
                     seed: int = 0) -> Path:
    """Render ``scene`` to an H.264 MP4 at ``path`` (constant rate factor ``crf``; 0 = lossless)."""
    path = Path(path)
    background = skin_texture(scene.size_px, seed)
    rng = np.random.default_rng(seed + 1)
    writer = imageio_ffmpeg.write_frames(
        str(path), scene.size_px, pix_fmt_in="gray", fps=scene.fps, codec="libx264", quality=None,
        macro_block_size=1, output_params=["-crf", str(crf), "-g", "12", "-bf", "0"],
        ffmpeg_log_level="error",
    )
    writer.send(None)
    for f in range(scene.frames):
        frame = render_frame(background, scene.uv_px[f], scene.visible[f], scene.diameter_px, noise_std, rng)
        writer.send(np.ascontiguousarray(frame))
    writer.close()
    return path


def wandering_scene(frames: int = 60, grid: tuple[int, int] = (6, 4), spacing_px: float = 28.0,
                    amplitude_px: float = 6.0, size_px: tuple[int, int] = (320, 240), seed: int = 0,
                    diameter_px: float = 6.0) -> BlobScene:
    """A grid of markers, each on its own smooth sinusoidal path (speeds up to ~1.5 px/frame)."""
    rng = np.random.default_rng(seed)
    nx, ny = grid
    w, h = size_px
    gx = (w - spacing_px * (nx - 1)) / 2 + spacing_px * np.arange(nx)
    gy = (h - spacing_px * (ny - 1)) / 2 + spacing_px * np.arange(ny)
    base = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2) + rng.uniform(-0.5, 0.5, (nx * ny, 2))
    k = len(base)
    t = np.arange(frames)[:, None, None]
    period = rng.uniform(25.0, 45.0, (1, k, 2))
    phase = rng.uniform(0, 2 * np.pi, (1, k, 2))
    amp = amplitude_px * rng.uniform(0.5, 1.0, (1, k, 2))
    uv = base[None] + amp * np.sin(2 * np.pi * t / period + phase)
    return BlobScene(uv, np.ones((frames, k), bool), size_px, diameter_px)


def occlusion_scene(frames: int = 40, hidden: tuple[int, int] = (12, 20), seed: int = 1) -> BlobScene:
    """:func:`wandering_scene` with marker 0 hidden on frames ``hidden[0] .. hidden[1] - 1``."""
    scene = wandering_scene(frames, grid=(4, 3), seed=seed)
    scene.visible[hidden[0]:hidden[1], 0] = False
    return scene


def close_pass_scene(frames: int = 40, min_gap_px: float = 4.0, diameter_px: float = 6.0) -> BlobScene:
    """Two markers (0 and 1) that approach on parallel lines, pass ``min_gap_px`` apart (centre to centre,
    less than a diameter) at mid-sequence and separate again; marker 2 is a still bystander."""
    t = np.linspace(-1.0, 1.0, frames)
    x = 160.0 + 24.0 * t
    uv = np.empty((frames, 3, 2))
    uv[:, 0, 0], uv[:, 0, 1] = x, 120.0 - min_gap_px / 2 - 14.0 * t**2
    uv[:, 1, 0], uv[:, 1, 1] = 320.0 - x, 120.0 + min_gap_px / 2 + 14.0 * t**2
    uv[:, 2] = (90.0, 60.0)
    return BlobScene(uv, np.ones((frames, 3), bool), (320, 240), diameter_px)
