"""Small-patch image operations shared by the trackers, vectorized over markers.

All positions are (N, 2) ``(u, v)`` pixels in the full frame (OpenCV convention, pixel centres at
integers).  A patch of half width ``half`` is ``P = 2 * half + 1`` pixels square, centred on its
position; stacks of patches are (N, P, P) float32.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from pipelines.tracking import kernels as kn
from pipelines.tracking import search_kernels as sk

#: Gauss-Newton stops when every marker's step is below this (px).
REFINE_TOL_PX = 0.01


class FrameView:
    """One gray frame as the patch operations see it: ``img`` is the frame itself (no copy, any real
    dtype; the compiled kernels read it as float64, so a uint8 frame gives exactly what a float32 copy
    of it would).  Samples beyond the frame repeat its edge pixels (OpenCV ``BORDER_REPLICATE``): the
    kernels clamp their taps to the frame.

    ``inside(uv, radius)`` tells which positions keep a window of ``radius`` inside the frame."""

    def __init__(self, gray: np.ndarray):
        self.img = gray
        self.height, self.width = gray.shape

    def inside(self, uv_px: np.ndarray, radius: float) -> np.ndarray:
        """(N,) bool: the square window of ``radius`` px around each position lies in the frame (False
        for a NaN position: comparisons with NaN are False, and quiet)."""
        return ((uv_px[:, 0] - radius >= 0) & (uv_px[:, 0] + radius <= self.width - 1)
                & (uv_px[:, 1] - radius >= 0) & (uv_px[:, 1] + radius <= self.height - 1))

    def sample(self, uv_px: np.ndarray, half: int) -> np.ndarray:
        """(N, P, P) float32 bilinear samples centred exactly on ``uv_px (N, 2)`` (sub-pixel; edge
        pixels replicated beyond the frame; NaN patch for a NaN position)."""
        return kn.sample_patches(self.img, self.local(uv_px), int(half))

    def local(self, uv_px: np.ndarray) -> np.ndarray:
        """``uv_px (N, 2)`` frame px as the kernels take them: (N, 2) float64."""
        return np.asarray(uv_px, np.float64).reshape(-1, 2)


_DISCS: dict[float, tuple[int, np.ndarray, np.ndarray, np.ndarray]] = {}


def appearance_masks(diameter_px: float) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`marker_appearance`'s patch for markers of ``diameter_px``: its half width and the flat
    pixel indices of the centre disc, the near ring and the outer ring (cached per diameter)."""
    key = float(diameter_px)
    if key not in _DISCS:
        r = diameter_px / 2
        half = int(np.ceil(max(r + 3, 0.75 * diameter_px + 2.0)))
        r_out = 0.75 * diameter_px + 1.0
        d = np.arange(-half, half + 1)
        dist = np.hypot(d[None, :], d[:, None]).ravel()
        _DISCS[key] = (half, *(np.flatnonzero(m).astype(np.int64) for m in (
            dist <= max(0.45 * r, 0.75), (dist >= r + 1.0) & (dist <= r + 3.0), np.abs(dist - r_out) <= 0.5)))
    return _DISCS[key]


def gaussian_weights(half: int, sigma_px: float) -> np.ndarray:
    """(P, P) float32 Gaussian weights of ``sigma_px`` centred on the patch (peak 1)."""
    d = np.arange(-half, half + 1, dtype=np.float32)
    return np.exp(-(d[None, :] ** 2 + d[:, None] ** 2) / (2 * sigma_px**2)).astype(np.float32)


def ssd_search(view: FrameView, centres_px: np.ndarray, templates: np.ndarray, search_half: int,
               weights: np.ndarray | None) -> np.ndarray:
    """Eq. 1: the SSD surface of each template over integer offsets ``-search_half..search_half``
    around integer ``centres_px (N, 2)`` (the search blocks inside the frame).  Returns (N, S, S)
    float64, S = 2 * search_half + 1; row = v offset.  ``weights (P, P)`` weight each squared
    difference (None = the plain sum of eq. 1).  Compiled: :func:`search_kernels.ssd_surfaces`."""
    cx, cy, templates, weights = _search_args(centres_px, templates, weights)
    return sk.ssd_surfaces(view.img, cx, cy, templates, int(search_half), weights)


def motion_prior(surface: np.ndarray, templates: np.ndarray, weights: np.ndarray, prior_px: float) -> np.ndarray:
    """A cost surface (N, S, S) for choosing the match: the SSD divided by each template's weighted energy
    about its mean (so ~0 = perfect, ~2 = unrelated), plus ``(offset / prior_px)^2``: of two similar
    blobs the one nearer the prediction wins.  Compiled: :func:`search_kernels.prior_costs`."""
    return sk.prior_costs(np.ascontiguousarray(surface, np.float64), np.ascontiguousarray(templates, np.float64),
                          np.ascontiguousarray(weights, np.float64), float(prior_px))


def block_search(view: FrameView, centres_px: np.ndarray, templates: np.ndarray, search_half: int,
                 weights: np.ndarray | None, prior_weights: np.ndarray | None = None, prior_px: float = 1.0,
                 subpixel: bool = True) -> np.ndarray:
    """Where each template matches best around its integer centre: :func:`ssd_search`, then
    :func:`surface_minimum` (``subpixel``), choosing among the local minima by :func:`motion_prior`
    under ``prior_weights`` and ``prior_px`` when ``prior_weights`` is given (else the global
    minimum).  Returns the offsets (N, 2) (du, dv) px from the centres (NaN for a NaN template).
    One compiled call: :func:`search_kernels.block_offsets`."""
    cx, cy, templates, weights = _search_args(centres_px, templates, weights)
    use = prior_weights is not None
    pw = np.ascontiguousarray(prior_weights if use else weights, np.float64)
    return sk.block_offsets(view.img, cx, cy, templates, int(search_half), weights, pw, float(prior_px), use,
                            bool(subpixel))


def search_weights(weights: np.ndarray | None, half: int) -> np.ndarray:
    """The SSD's per-pixel weights as the compiled search takes them: (P, P) float64, ones for None
    (the plain sum of eq. 1)."""
    return np.ascontiguousarray(np.ones((2 * half + 1,) * 2) if weights is None else weights, np.float64)


def _search_args(centres_px: np.ndarray, templates: np.ndarray, weights: np.ndarray | None):
    """The compiled block search's arguments: integer centres, templates, :func:`search_weights`."""
    c = np.asarray(centres_px)
    return (c[:, 0].astype(np.int64), c[:, 1].astype(np.int64), np.ascontiguousarray(templates),
            search_weights(weights, templates.shape[1] // 2))


def surface_minimum(surface: np.ndarray, subpixel: bool, cost: np.ndarray | None = None,
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum of each SSD surface (N, S, S): ``offset_px (N, 2)`` (du, dv) from the centre, the minimum
    value (N,), and ``at_edge (N,)`` (the minimum lies on the search border: motion may exceed it).
    ``cost`` (same shape), when given, chooses among the local minima of ``surface`` the one of least
    cost (see :func:`motion_prior`): the choice always lands on a blob, not on a slope.
    ``subpixel`` fits a parabola through the minimum and its two neighbours along each axis.
    A surface holding NaN gives a NaN offset and value."""
    surface = np.ascontiguousarray(surface, np.float64)
    use = cost is not None
    c = np.ascontiguousarray(cost, np.float64) if use else np.zeros((1, 1, 1))
    return sk.surface_minimum(surface, c, use, bool(subpixel))


@dataclass
class TemplateModel:
    """Precomputations of :func:`refine_translation` for N templates of P x P pixels: zero-mean
    templates ``t0 (N, P, P)``, their gradients ``grad (N, 2, P, P)``, inverse Hessians
    ``hinv (N, 2, 2)``, the gradients times the normalized weights ``grad_w (N, 2, P*P)`` and the
    templates' weighted standard deviations ``std (N,)``."""

    t0: np.ndarray
    grad: np.ndarray
    hinv: np.ndarray
    grad_w: np.ndarray
    std: np.ndarray

    def take(self, index: np.ndarray) -> TemplateModel:
        """The models of templates ``index`` (an index array or a boolean mask)."""
        return TemplateModel(self.t0[index], self.grad[index], self.hinv[index], self.grad_w[index], self.std[index])

    def put(self, index: np.ndarray, other: TemplateModel) -> None:
        """Replace the models of templates ``index`` by ``other``'s (in place)."""
        for name in _MODEL_FIELDS:
            getattr(self, name)[index] = getattr(other, name)


#: :class:`TemplateModel`'s fields, in order.
_MODEL_FIELDS = tuple(f.name for f in fields(TemplateModel))


def template_model(templates: np.ndarray, weights: np.ndarray) -> TemplateModel:
    """Precomputations for :func:`refine_translation` (inverse compositional Gauss-Newton) of
    ``templates (N, P, P)`` under ``weights (P, P)``; see :class:`TemplateModel` (float64; ``hinv``
    is zero for a template without gradient: it never moves)."""
    return TemplateModel(*kn.template_model(np.ascontiguousarray(templates, np.float64), unit_weights(weights)))


_UNIT_WEIGHTS: dict[tuple[tuple[int, ...], str, bytes], np.ndarray] = {}


def unit_weights(weights: np.ndarray) -> np.ndarray:
    """``weights (P, P)`` as float64 summing to 1 (remembered per weight table: a tracking run passes
    the same one every step; do not modify the result)."""
    w = np.asarray(weights)
    key = (w.shape, w.dtype.str, w.tobytes())
    out = _UNIT_WEIGHTS.get(key)
    if out is None:
        w64 = w.astype(np.float64)
        out = np.ascontiguousarray(w64 / w64.sum())
        if len(_UNIT_WEIGHTS) >= 64:
            _UNIT_WEIGHTS.clear()
        _UNIT_WEIGHTS[key] = out
    return out


def normalized_residual(patches: np.ndarray, zero_mean_templates: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(N,) weighted RMS difference after gain and offset normalization, in units of the template's
    weighted standard deviation: ``sqrt(2 (1 - NCC))``; 0 = identical, ~1.4 = unrelated, 2 = inverted."""
    n, p, _ = patches.shape
    flat = np.ascontiguousarray(np.reshape(patches, (n, p * p)), np.float64)
    t0 = np.ascontiguousarray(np.reshape(zero_mean_templates, (n, p * p)), np.float64)
    return kn.ncc_residuals(flat, t0, unit_weights(weights).ravel())  # the refinement's residual, compiled


def refine_translation(view: FrameView, uv_px: np.ndarray, model: TemplateModel, weights: np.ndarray,
                       iterations: int = 4, max_shift_px: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel alignment of each template to the frame (inverse compositional Gauss-Newton, translation,
    with gain and offset normalization), starting at ``uv_px (N, 2)``.  Returns the refined positions
    (N, 2) and the :func:`normalized_residual` (N,).  Each marker stops once its step is below
    ``REFINE_TOL_PX`` (its residual is that of the last patch sampled, a hundredth of a pixel away), or
    after ``iterations``.  A marker whose refinement wanders more than ``max_shift_px`` from the start
    keeps its start position (and gets the residual there).  Compiled: :func:`kernels.refine`."""
    n, p, _ = model.t0.shape
    f64 = np.float64
    pos, res = kn.refine(view.img, view.local(uv_px), np.ascontiguousarray(model.t0, f64).reshape(n, p * p),
                         np.ascontiguousarray(model.grad_w, f64).reshape(n, 2, p * p),
                         np.ascontiguousarray(model.hinv, f64), np.ascontiguousarray(model.std, f64),
                         unit_weights(weights).reshape(p * p), int(iterations), float(max_shift_px), REFINE_TOL_PX)
    return pos, res


def marker_appearance(view: FrameView, uv_px: np.ndarray, diameter_px: float) -> tuple[np.ndarray, np.ndarray]:
    """How marker-like each position looks, from one patch per position:

    - ``darkness (N,)``, grey levels: median of a ring just outside the marker minus the mean of its
      central disc (about 0 where no marker is; robust to a neighbour's edge in the ring);
    - ``dark_ring (N,)``: the fraction of a wider ring (0.75 diameter + 1 px) at least half as dark as
      the centre, relative to that ring's bright end (90th percentile): a marker on skin is an island
      (~0), on the lip line ~0.2, on the edge of the open mouth or a shadow ~0.5.

    NaN for a NaN position.  Compiled: :func:`kernels.appearance`."""
    half, centre_i, near_i, ring_i = appearance_masks(diameter_px)
    return kn.appearance(view.img, view.local(uv_px), half, centre_i, near_i, ring_i)


def estimate_diameter(view: FrameView, uv_px: np.ndarray, max_diameter_px: float = 16.0) -> np.ndarray:
    """(N,) marker diameter from the darkness volume: ``2 sqrt(sum(dark) / (pi * peak))``, where ``dark``
    is the background (outer-ring median) minus the image, clipped at 0, within ``max_diameter_px``."""
    half = int(np.ceil(max_diameter_px / 2)) + 2
    patch = view.sample(uv_px, half)
    d = np.arange(-half, half + 1)
    dist = np.hypot(d[None, :], d[:, None])
    bg = np.median(patch[:, (dist >= half - 1.5) & (dist <= half)], axis=1)
    dark = np.clip(bg[:, None, None] - patch, 0, None) * (dist <= max_diameter_px / 2)
    peak = dark[:, (dist <= 1.5)].max(axis=1)
    return 2.0 * np.sqrt(dark.sum(axis=(1, 2)) / (np.pi * np.maximum(peak, 1e-6)))


def darkness_centroid(view: FrameView, uv_px: np.ndarray, diameter_px: float, iterations: int = 1,
                      floor_fraction: float = 0.4) -> np.ndarray:
    """Re-centre each position on its marker's darkness centroid (N, 2).  Weights: ``dark - floor_fraction
    * peak`` clipped at 0, where ``dark`` is the mean of a ring around the marker minus the image (for
    isolated markers: nothing else in the ring), within a disc of ``diameter / 2 + 1.5`` px centred on
    the current estimate; iterated so that the window is centred."""
    r = diameter_px / 2
    half = int(np.ceil(r + 3))
    d = np.arange(-half, half + 1, dtype=np.float64)
    dx, dy = np.meshgrid(d, d)
    dist = np.hypot(dx, dy)
    inner = dist <= r + 1.5
    ring = (dist >= r + 1.5) & (dist <= r + 3.0)
    pos = uv_px.astype(np.float64).copy()
    for _ in range(iterations):
        patch = view.sample(pos, half).astype(np.float64)
        bg = patch[:, ring].mean(axis=1)  # isolated markers only: no neighbour in the ring
        dark = (bg[:, None, None] - patch) * inner
        peak = dark.max(axis=(1, 2))
        wgt = np.clip(dark - floor_fraction * peak[:, None, None], 0.0, None)
        tot = wgt.sum(axis=(1, 2))
        ok = tot > 0
        shift = np.stack([(wgt * dx).sum(axis=(1, 2)), (wgt * dy).sum(axis=(1, 2))], 1) / np.maximum(tot, 1e-9)[:, None]
        pos[ok] += np.clip(shift[ok], -1.0, 1.0)
    return pos

