"""Texture-space diffusion: the fast path of the subsurface term (d'Eon & Luebke 2007).

The subsurface exitance of the skin model (ARCHITECTURE.md "The model";
:mod:`faceskin.render.subsurface` is the accurate path),

    ``M(xo) = (1/pi) ∫ Rd(|xi - xo|; params at xo) E_t(xi) dA(xi)``,

is evaluated on the texture atlas instead of on surfels: with the dipole
profile of every texel approximated by a sum of Gaussians,
``Rd(r) ~ sum_k w_k G_{v_k}(r)`` (:mod:`faceskin.render.sum_of_gaussians`),
``M = (1/pi) sum_k w_k(xo) (G_{v_k} * E_t)(xo)`` is a weighted sum of
Gaussian blurs of the irradiance texture (d'Eon & Luebke 2007, GPU Gems 3
ch. 14, §14.4-14.5).  Because Gaussians are separable and
``G_a * G_b = G_{a+b}``, each blur is two 1-D passes applied incrementally to
the previous one (variance ``v_k - v_{k-1}``).

Pieces
------
* :func:`stretch_map` -- mm per texel along u and v, from the mesh (the
  columns of the Jacobian of the uv -> 3D map of each triangle, rasterised
  with :func:`faceskin.geometry.uv_raster.rasterize_uv`);
* :func:`diffuse_texture` / :class:`TextureDiffusion` -- the blurs with a
  spatially varying kernel width (``sigma_texels = sqrt(v) / (mm per texel)``
  at the output texel) and the weighted combination, the widest blurs on
  grids 2x and 4x coarser (:data:`COARSE_SIGMA_TEXELS`);
  :func:`diffuse_texture_from_maps` does
  :func:`~faceskin.render.sum_of_gaussians.sog_weights` +
  :func:`diffuse_texture`.

Boundaries
----------
Texels outside the chart(s) (``coverage = 0``) have no surface.  Blurring
``E coverage`` alone would darken the chart's edge (the kernel would average
in zeros), so each blur is normalised by the equally blurred coverage:
``(G * (E c)) / (G * c)`` (normalised convolution), which keeps a uniform
irradiance uniform up to the edge; at the edge the missing neighbourhood is
treated as if lit like the surface that is there.  (The hierarchical
integrator instead lets the edge darken, physically: surface that is not
there does not scatter light in.)  Diffusion does not cross uv seams, and
charts closer in the atlas than the widest kernel (~3 x 6.3 mm) bleed into
each other: leave a gutter.  The stretch is treated per axis
(``mm/texel`` along u and v), exact for parameterisations that are
conformal or stretch along the u and v axes.

In the lit interior of a plane and of a spherical cap the result agrees with
the hierarchical integrator to ~0.1 % RMS; the largest differences are in the
shadow's tail (the Gaussians' tails fall faster than the dipole's
exponential) and at the mesh border (measured: ``docs/experiments.md``,
"Texture-space diffusion against the hierarchical integrator").

References
----------
.. [1] E. d'Eon, D. Luebke, "Advanced Techniques for Realistic Real-Time Skin
   Rendering", GPU Gems 3, ch. 14, 2007 (sum-of-Gaussians diffusion profiles,
   texture-space diffusion, stretch correction).
.. [2] H. W. Jensen, S. R. Marschner, M. Levoy, P. Hanrahan, "A Practical
   Model for Subsurface Light Transport", SIGGRAPH 2001, Eqs. 4-5.
.. [3] H. Knutsson, C.-F. Westin, "Normalized and Differential Convolution",
   CVPR 1993 (normalisation by the blurred coverage).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy import ndimage

from faceskin.errors import GeometryError, InputError
from faceskin.geometry.uv_raster import rasterize_uv
from faceskin.model.checks import as_real, nonnegative, positive
from faceskin.model.mesh import TriMesh

# the sum-of-Gaussians fit this module blurs with
from faceskin.render.sum_of_gaussians import (
    DEFAULT_VARIANCES_MM2,
    SoGTable,
    check_variances,
    default_sog_table,
    sog_weights,
)

__all__ = [
    "COARSE_SIGMA_TEXELS",
    "TextureDiffusion",
    "diffuse_texture",
    "diffuse_texture_from_maps",
    "stretch_map",
]

_DEFAULT_TRUNCATE = 4.0  # kernel radius in standard deviations
COARSE_SIGMA_TEXELS = 2.0
"""A blur whose input is already this smooth (standard deviations, in texels of a grid 2x coarser) runs on that grid."""


# ----------------------------------------------------------------------------
# stretch map
# ----------------------------------------------------------------------------
def _face_jacobians(mesh: TriMesh, size: int) -> np.ndarray:
    """(F, 3, 2) Jacobian d(position)/d(texel u, texel v) of each triangle, mm per texel."""
    v = mesh.vertices[mesh.faces]  # (F, 3, 3)
    t = mesh.uvs[mesh.faces] * size  # (F, 3, 2), texel units
    dp = np.stack([v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]], axis=-1)  # (F, 3, 2)
    dt = np.stack([t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]], axis=-1)  # (F, 2, 2)
    det = dt[:, 0, 0] * dt[:, 1, 1] - dt[:, 0, 1] * dt[:, 1, 0]
    safe = np.where(det != 0.0, det, 1.0)
    inv = np.empty_like(dt)
    inv[:, 0, 0] = dt[:, 1, 1] / safe
    inv[:, 1, 1] = dt[:, 0, 0] / safe
    inv[:, 0, 1] = -dt[:, 0, 1] / safe
    inv[:, 1, 0] = -dt[:, 1, 0] / safe
    jac = dp @ inv  # dP = J dT  =>  J = dP dT^-1
    jac[det == 0.0] = np.nan
    return jac


def stretch_map(mesh: TriMesh, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Millimetres per texel along u and v, per texel, from the mesh (d'Eon & Luebke 2007 §14.5.2).

    For each triangle the Jacobian ``J`` of the map from texel coordinates to
    3D (``dP = J dT``, from its edge vectors in 3D and in uv) gives
    ``|dP/du|`` and ``|dP/dv|``, the lengths in mm of one texel step along u
    (columns) and v (rows); the triangles are rasterised at texel centres.

    Parameters
    ----------
    mesh : TriMesh
        With per-vertex uvs in [0, 1] (glTF convention: v down, row 0 at the top).
    size : int
        Texture size (square, ``size x size``).

    Returns
    -------
    stretch : (size, size, 2) ndarray, mm per texel
        ``[..., 0]`` along u (a step in column), ``[..., 1]`` along v (a step
        in row); 0 where no triangle covers the texel.
    covered : (size, size) bool ndarray
        Texel centres inside a (non-degenerate) uv triangle.

    Raises
    ------
    InputError
        ``size < 1``.
    GeometryError
        The mesh has no uvs, or no triangle covers any texel.
    """
    if not isinstance(mesh, TriMesh):
        raise InputError(f"mesh must be a TriMesh, got {type(mesh).__name__}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
        raise InputError(f"size must be an integer >= 1, got {size!r}")
    if mesh.uvs is None:
        raise GeometryError(f"mesh {mesh.name!r} has no uvs: a stretch map needs a uv parameterisation")
    if not np.all(np.isfinite(mesh.uvs)):
        raise GeometryError(f"mesh {mesh.name!r} has non-finite uvs")
    face_id, _, _ = rasterize_uv(mesh, int(size))
    covered = face_id >= 0
    if not np.any(covered):
        raise GeometryError(f"mesh {mesh.name!r}: no uv triangle covers a texel centre at size {size}")
    jac = _face_jacobians(mesh, int(size))
    lengths = np.linalg.norm(jac, axis=1)  # (F, 2): |dP/du|, |dP/dv|
    stretch = np.zeros((size, size, 2))
    stretch[covered] = lengths[face_id[covered]]
    return stretch, covered


# ----------------------------------------------------------------------------
# texture-space diffusion
# ----------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _tap_constants(sigma, truncate, radius, q, step):
    """Per texel of one pass: the kernel radius ``ceil(truncate sigma)`` and the constants of the weights' recurrence.

    ``g_d = exp(-d^2 / (2 sigma^2))`` comes from ``g_{d+1} = g_d q_d``,
    ``q_{d+1} = q_d step`` with ``q_0 = exp(-1 / (2 sigma^2))`` and
    ``step = exp(-1 / sigma^2)``.
    """
    h, w = sigma.shape
    for i in range(h):
        for j in range(w):
            s = sigma[i, j]
            r = int(math.ceil(truncate * s)) if s > 0.0 else 0
            radius[i, j] = r
            if r > 0:
                inv2s2 = 0.5 / (s * s)
                q[i, j] = math.exp(-inv2s2)
                step[i, j] = math.exp(-2.0 * inv2s2)
            else:
                q[i, j] = 0.0
                step[i, j] = 0.0


@numba.njit(cache=True, nogil=True, parallel=True)
def _blur_rows_t_kernel(src, radius, q_tab, step_tab, out_t, weights_k, acc):
    """1-D Gaussian blur along axis 1 of 4-channel rows with a per-output-texel width, written transposed.

    ``out_t[j, i, c] = sum_d g_d src[i, j + d, c] / sum_d g_d`` with the
    weights of :func:`_tap_constants` (``|d| <= radius[i, j]``), taps outside
    the row dropped from the sum but kept in the normalisation (the
    normalisation by blurred coverage makes the border handling
    irrelevant); per distance the left tap is added before the right one.
    With ``weights_k`` non-empty (the pass that completes a Gaussian) the
    normalised convolution is accumulated as well, in the transposed
    (original) layout: ``acc[j, i, c] += w_k[j, i, c] out[c] / out[3]`` where
    the blurred coverage ``out[3] > 1e-300``.
    """
    h, w, _ = src.shape
    do_acc = weights_k.shape[0] > 0
    for i in numba.prange(h):
        for j in range(w):
            r = radius[i, j]
            a0 = src[i, j, 0]
            a1 = src[i, j, 1]
            a2 = src[i, j, 2]
            a3 = src[i, j, 3]
            total = 1.0
            if r > 0:
                g = 1.0
                q = q_tab[i, j]
                step = step_tab[i, j]
                both = min(r, j, w - 1 - j)
                for d in range(1, both + 1):
                    g *= q
                    q *= step
                    a0 += g * src[i, j - d, 0]
                    a1 += g * src[i, j - d, 1]
                    a2 += g * src[i, j - d, 2]
                    a3 += g * src[i, j - d, 3]
                    a0 += g * src[i, j + d, 0]
                    a1 += g * src[i, j + d, 1]
                    a2 += g * src[i, j + d, 2]
                    a3 += g * src[i, j + d, 3]
                    total += 2.0 * g
                for d in range(both + 1, r + 1):
                    g *= q
                    q *= step
                    if j - d >= 0:
                        a0 += g * src[i, j - d, 0]
                        a1 += g * src[i, j - d, 1]
                        a2 += g * src[i, j - d, 2]
                        a3 += g * src[i, j - d, 3]
                    if j + d < w:
                        a0 += g * src[i, j + d, 0]
                        a1 += g * src[i, j + d, 1]
                        a2 += g * src[i, j + d, 2]
                        a3 += g * src[i, j + d, 3]
                    total += 2.0 * g
            o0 = a0 / total
            o1 = a1 / total
            o2 = a2 / total
            o3 = a3 / total
            out_t[j, i, 0] = o0
            out_t[j, i, 1] = o1
            out_t[j, i, 2] = o2
            out_t[j, i, 3] = o3
            if do_acc and o3 > 1e-300:
                acc[j, i, 0] += weights_k[j, i, 0] * o0 / o3
                acc[j, i, 1] += weights_k[j, i, 1] * o1 / o3
                acc[j, i, 2] += weights_k[j, i, 2] * o2 / o3


@numba.njit(cache=True, nogil=True, parallel=True)
def _downsample_kernel(src, out):
    """2x2 box average of ``(h, w, c)`` into ``(ceil(h/2), ceil(w/2), c)``; the last row / column repeated if odd.

    Coarse texel ``I`` covers fine texels ``2I, 2I + 1``: its centre lies at
    fine index ``2I + 0.5``, and the average adds a variance of 1/4 fine
    texel^2 along each axis (two taps at +-1/2).
    """
    h, w, nc = src.shape
    ho, wo, _ = out.shape
    for i in numba.prange(ho):
        i0 = 2 * i
        i1 = min(2 * i + 1, h - 1)
        for j in range(wo):
            j0 = 2 * j
            j1 = min(2 * j + 1, w - 1)
            for c in range(nc):
                out[i, j, c] = 0.25 * (src[i0, j0, c] + src[i0, j1, c] + src[i1, j0, c] + src[i1, j1, c])


@numba.njit(cache=True, nogil=True)
def _catmull_rom(t, w):
    """The four Catmull-Rom weights of taps -1, 0, 1, 2 at fraction ``t`` in [0, 1) (they sum to 1)."""
    t2 = t * t
    t3 = t2 * t
    w[0] = 0.5 * (-t3 + 2.0 * t2 - t)
    w[1] = 0.5 * (3.0 * t3 - 5.0 * t2 + 2.0)
    w[2] = 0.5 * (-3.0 * t3 + 4.0 * t2 + t)
    w[3] = 0.5 * (t3 - t2)


@numba.njit(cache=True, nogil=True, parallel=True)
def _upsample_accumulate_kernel(state, factor, weights_k, acc):
    """``acc += w_k * up(state[..., :3] / state[..., 3])``: a coarse level's normalised blur at every texel.

    ``state`` is a level ``factor = 2^L`` times coarser than ``acc``; fine
    texel ``i`` sits at coarse coordinate ``(i + 0.5) / factor - 0.5``
    (indices clamped to the grid). ``up`` is Catmull-Rom, clamped at 0
    (cubic: at a hard shadow edge its error is ~50x below bilinear's;
    measured: ``docs/experiments.md``, "Texture-space diffusion on coarse
    grids"). The ratio is 0
    where the blurred coverage is ``<= 1e-300`` (as at the finest level).
    At ``factor = 1`` this adds the ratio itself.
    """
    hc, wc, _ = state.shape
    h, w, _ = acc.shape
    ratio = np.zeros((hc, wc, 3))
    for i in numba.prange(hc):
        for j in range(wc):
            c3 = state[i, j, 3]
            if c3 > 1e-300:
                for c in range(3):
                    ratio[i, j, c] = state[i, j, c] / c3
    if factor == 1.0:
        for i in numba.prange(h):
            for j in range(w):
                for c in range(3):
                    acc[i, j, c] += weights_k[i, j, c] * ratio[i, j, c]
        return
    inv = 1.0 / factor
    xs = np.empty((w, 4), dtype=np.int64)  # per fine column: its four coarse columns and weights
    wx = np.empty((w, 4))
    for j in range(w):
        x = (j + 0.5) * inv - 0.5
        x0 = int(math.floor(x))
        _catmull_rom(x - x0, wx[j])
        for a in range(4):
            xs[j, a] = min(max(x0 - 1 + a, 0), wc - 1)
    for i in numba.prange(h):
        y = (i + 0.5) * inv - 0.5
        y0 = int(math.floor(y))
        wy = np.empty(4)
        _catmull_rom(y - y0, wy)
        ys = np.empty(4, dtype=np.int64)
        for a in range(4):
            ys[a] = min(max(y0 - 1 + a, 0), hc - 1)
        for j in range(w):
            for c in range(3):
                v = 0.0
                for a in range(4):
                    row = 0.0
                    for b in range(4):
                        row += wx[j, b] * ratio[ys[a], xs[j, b], c]
                    v += wy[a] * row
                acc[i, j, c] += weights_k[i, j, c] * max(v, 0.0)


def _pyramid_levels(variances, mpt, covered, coarse_sigma_texels, min_size: int = 16) -> list[int]:
    """The grid level of each incremental blur: 0 (the texture) or ``L`` (``2^L`` times coarser).

    Blur ``k`` acts on a state already blurred by ``v_{k-1}``; it runs at the
    coarsest level ``L`` where that blur's standard deviation is still
    ``>= coarse_sigma_texels`` of the level's texels (at the 90th percentile
    of the covered texels' size, the larger axis), so that the 2x2 averages
    down and the Catmull-Rom lookup back lose little of a signal that smooth.
    ``None`` keeps every blur on the texture. Levels never go below
    ``min_size`` texels a side.
    """
    if coarse_sigma_texels is None:
        return [0] * len(variances)
    t = float(coarse_sigma_texels)
    if not math.isfinite(t) or t <= 0.0:
        raise InputError(f"coarse_sigma_texels must be finite and > 0 (or None), got {coarse_sigma_texels!r}")
    ref = float(np.percentile(np.max(mpt[covered], axis=1), 90))
    max_level = 0
    while min(mpt.shape[:2]) / 2 ** (max_level + 1) >= min_size:
        max_level += 1
    levels, prev = [], 0.0
    for v in variances:
        smooth_texels = math.sqrt(prev) / ref
        lv = 0
        while lv < max_level and smooth_texels / 2 ** (lv + 1) >= t:
            lv += 1
        levels.append(lv)
        prev = float(v)
    return levels


def _fill_uncovered(values: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """Copy each uncovered texel's value from its nearest covered texel (EDT)."""
    if np.all(covered):
        return values
    _, (ii, jj) = ndimage.distance_transform_edt(~covered, return_indices=True)
    return values[ii, jj]


def diffuse_texture(
    irradiance_tex,
    weights_tex,
    mm_per_texel,
    coverage,
    *,
    variances_mm2=DEFAULT_VARIANCES_MM2,
    truncate: float = _DEFAULT_TRUNCATE,
    coarse_sigma_texels: float | None = COARSE_SIGMA_TEXELS,
) -> np.ndarray:
    """Texture-space diffusion: ``M_tex = (1/pi) sum_k w_k (G_k * E)`` (d'Eon & Luebke 2007 §14.5).

    Parameters
    ----------
    irradiance_tex : (H, W, 3) array_like
        Fresnel-transmitted irradiance ``E_t`` per texel (finite, >= 0).
    weights_tex : (H, W, 3, K) array_like
        Sum-of-Gaussians weights per texel and channel
        (:func:`~faceskin.render.sum_of_gaussians.sog_weights`),
        finite, >= 0.
    mm_per_texel : (H, W) or (H, W, 2) array_like, mm
        Texel size in mm, isotropic, or along u (columns) and v (rows)
        (:func:`stretch_map`).  Must be finite and > 0 on covered texels;
        ignored elsewhere (uncovered texels take their nearest covered value).
    coverage : (H, W) array_like of bool or float in [0, 1]
        Texels on the surface (1), off it (0), or partially covered.
    variances_mm2 : (K,) array_like, keyword-only, mm^2
        The variances the weights were fitted for.
    truncate : float, keyword-only
        Kernel radius in standard deviations (default 4; > 0).

    Returns
    -------
    M_tex : (H, W, 3) ndarray, float64
        Subsurface exitance per pi (units of ``E_t``; ``L = Ft(eta, wo) M``);
        0 on uncovered texels.

    Raises
    ------
    InputError
        Shapes that disagree, negative or non-finite values, no covered texel.

    Notes
    -----
    The blurs are incremental (``G_{v_k} = G_{v_k - v_{k-1}} * G_{v_{k-1}}``),
    separable (rows, then columns) and spatially varying: at the output texel
    the width is ``sqrt(v_k - v_{k-1}) / (mm per texel)`` along each axis.
    Each blur is applied to ``E c`` and to ``c`` together and the weighted
    sum uses their ratio (normalised convolution), so a uniform irradiance
    stays uniform up to the chart's edge.  Cost ~ ``sum_k 2 truncate
    sqrt(v_k - v_{k-1}) / (mm per texel)`` taps per texel and pass over 4
    channels: ~750 at 0.25 mm per texel for the default variances.

    Examples
    --------
    >>> from faceskin.render.sum_of_gaussians import fit_sum_of_gaussians
    >>> w = np.broadcast_to(fit_sum_of_gaussians(0.4, 1.0).weights, (32, 32, 3, 10))
    >>> m = diffuse_texture(np.ones((32, 32, 3)), w, np.full((32, 32), 0.5), np.ones((32, 32)))
    >>> bool(np.allclose(m, 0.4 / np.pi))
    True
    """
    e = as_real(irradiance_tex, "irradiance_tex")
    if e.ndim != 3 or e.shape[2] != 3:
        raise InputError(f"irradiance_tex must have shape (H, W, 3), got {e.shape}")
    return TextureDiffusion(weights_tex, mm_per_texel, coverage, variances_mm2=variances_mm2, truncate=truncate,
                            coarse_sigma_texels=coarse_sigma_texels, _shape=e.shape[:2])(e)


def _checked_inputs(weights_tex, mm_per_texel, coverage, variances_mm2, truncate, shape=None):
    """The checks of :func:`diffuse_texture` on everything but the irradiance; ``(wt, mpt filled, cov, v, trunc)``."""
    v = check_variances(variances_mm2)
    wt = as_real(weights_tex, "weights_tex")
    if shape is None:
        if wt.ndim != 4:
            raise InputError(f"weights_tex must have shape (H, W, 3, {v.size}), got {wt.shape}")
        shape = wt.shape[:2]
    h, w_px = shape
    if wt.shape != (h, w_px, 3, v.size):
        raise InputError(
            f"weights_tex must have shape ({h}, {w_px}, 3, {v.size}) (one weight per variance), got {wt.shape}"
        )
    nonnegative(wt, "weights_tex")
    cov = as_real(coverage, "coverage")
    if cov.shape != (h, w_px):
        raise InputError(f"coverage must have shape ({h}, {w_px}), got {cov.shape}")
    if not np.all(np.isfinite(cov)) or np.any(cov < 0.0) or np.any(cov > 1.0):
        raise InputError("coverage must lie in [0, 1]")
    covered = cov > 0.0
    if not np.any(covered):
        raise InputError("coverage is zero everywhere: no texel on the surface")
    mpt = as_real(mm_per_texel, "mm_per_texel")
    if mpt.shape == (h, w_px):
        mpt = np.stack([mpt, mpt], axis=-1)
    if mpt.shape != (h, w_px, 2):
        raise InputError(f"mm_per_texel must have shape ({h}, {w_px}) or ({h}, {w_px}, 2), got {mpt.shape}")
    positive(mpt[covered], "mm_per_texel on covered texels")
    try:
        trunc = float(truncate)
    except (TypeError, ValueError):
        raise InputError(f"truncate must be a real number, got {truncate!r}") from None
    if not math.isfinite(trunc) or trunc <= 0.0:
        raise InputError(f"truncate must be finite and > 0, got {truncate!r}")
    return wt, _fill_uncovered(mpt, covered), cov, v, trunc


class TextureDiffusion:
    """:func:`diffuse_texture` with everything but the irradiance fixed: prepared once, applied per light.

    The checks, the fill of uncovered texels' widths, the per-pass kernel
    radii and recurrence constants and the per-variance weight planes are
    computed once; each call blurs one irradiance texture. The result equals
    :func:`diffuse_texture`'s bit for bit (the same kernels do the work).

    Parameters
    ----------
    weights_tex, mm_per_texel, coverage : as in :func:`diffuse_texture`
    variances_mm2, truncate : keyword-only, as in :func:`diffuse_texture`
    grid_variance_texels2 : float, keyword-only
        The variance (texels^2 per axis) that the texture grid itself adds to every blur and that the
        blurs therefore leave out: ``sigma_k^2 = max(v_k / mpt^2 - g, 0) - max(v_{k-1} / mpt^2 - g, 0)``
        on the full grid (the coarse grids' increments carry the offset on). A texel's irradiance as
        the mean of ``f x f`` sub-texel samples is a box of variance ``(f^2 - 1) / (12 f^2)``; the
        bilinear lookup of ``M_tex`` a tent of variance ``1/6``: with both, the Gaussians come out
        of the grid with their own widths instead of ``sqrt(v_k + g)`` (a shadow edge ~0.5 texel too
        soft). Default 0 (the plain scheme).

    Examples
    --------
    >>> from faceskin.render.sum_of_gaussians import fit_sum_of_gaussians
    >>> w = np.broadcast_to(fit_sum_of_gaussians(0.4, 1.0).weights, (32, 32, 3, 10))
    >>> td = TextureDiffusion(w, np.full((32, 32), 0.5), np.ones((32, 32)))
    >>> bool(np.allclose(td(np.ones((32, 32, 3))), 0.4 / np.pi))
    True
    """

    def __init__(self, weights_tex, mm_per_texel, coverage, *, variances_mm2=DEFAULT_VARIANCES_MM2,
                 truncate: float = _DEFAULT_TRUNCATE, coarse_sigma_texels: float | None = COARSE_SIGMA_TEXELS,
                 grid_variance_texels2: float = 0.0, _shape=None):
        wt, mpt, cov, v, trunc = _checked_inputs(weights_tex, mm_per_texel, coverage, variances_mm2, truncate,
                                                 _shape)
        h, w_px = cov.shape
        self.shape = (h, w_px)
        self.coverage = cov
        self.uncovered = cov <= 0.0
        self.weights = np.ascontiguousarray(np.moveaxis(wt, 3, 0))  # (K, H, W, 3): one plane per Gaussian
        self.levels = _pyramid_levels(v, mpt, cov > 0.0, coarse_sigma_texels)
        mpt_level = {0: mpt}
        for lv in range(1, max(self.levels) + 1):  # mm per texel of the coarser grids (2x the finer average)
            finer = mpt_level[lv - 1]
            coarse = np.empty(((finer.shape[0] + 1) // 2, (finer.shape[1] + 1) // 2, 2))
            _downsample_kernel(finer, coarse)
            mpt_level[lv] = 2.0 * coarse
        self.passes = []  # per variance: (radius, q, step) along u, then along v (transposed), at its level
        prev = 0.0
        prev_level = 0
        for k in range(v.size):
            dv = v[k] - prev
            prev = v[k]
            sd = math.sqrt(dv)
            lv = self.levels[k]
            # the box averages down to this level already blurred by 1/4 texel^2 of each finer level
            box = sum(0.25 * 4.0 ** (m - lv) for m in range(prev_level, lv))
            prev_level = lv
            m_l = mpt_level[lv]
            inv_u = 1.0 / m_l[..., 0]  # texels per mm along u (columns)
            inv_v_t = np.ascontiguousarray((1.0 / m_l[..., 1]).T)  # along v (rows), transposed
            taps = []
            for inv in (inv_u, inv_v_t):
                if lv == 0 and grid_variance_texels2 > 0.0:  # the grid's own variance left out (docstring)
                    g = grid_variance_texels2
                    sigma = np.sqrt(np.maximum(v[k] * inv * inv - g, 0.0) - np.maximum((v[k] - dv) * inv * inv - g, 0.0))
                else:
                    sigma = sd * inv if box == 0.0 else np.sqrt(np.maximum(dv * inv * inv - box, 0.0))
                radius = np.empty(sigma.shape, dtype=np.int64)
                q = np.empty(sigma.shape)
                step = np.empty(sigma.shape)
                _tap_constants(sigma, trunc, radius, q, step)
                taps.append((radius, q, step))
            # a blur whose nearest tap weighs < 2^-60 of the centre's changes no float64 texel: skipped
            identity = coarse_sigma_texels is not None and all(float(t[1].max()) < 2.0 ** -60 for t in taps)
            self.passes.append(None if identity else tuple(taps))

    def gutter_filled(self, values: np.ndarray) -> np.ndarray:
        """``values`` (H, W, ...) with each uncovered texel set to its nearest covered texel's value.

        A bilinear lookup near a chart's edge or a uv seam reads texels whose
        centres lie just outside the chart; with 0 there (what
        :meth:`__call__` returns) the seam renders as a dark line. Filled, the
        lookup sees the chart's own values (the EDT's nearest-texel indices are
        found once and reused for every light).
        """
        if not self.uncovered.any():
            return values
        if getattr(self, "_nearest", None) is None:
            _, self._nearest = ndimage.distance_transform_edt(self.uncovered, return_indices=True)
        ii, jj = self._nearest
        return values[ii, jj]

    def __call__(self, irradiance_tex) -> np.ndarray:
        """``M_tex`` (H, W, 3) float64 of one irradiance texture (see :func:`diffuse_texture`)."""
        e = as_real(irradiance_tex, "irradiance_tex")
        h, w_px = self.shape
        if e.shape != (h, w_px, 3):
            raise InputError(f"irradiance_tex must have shape ({h}, {w_px}, 3), got {e.shape}")
        nonnegative(e, "irradiance_tex")
        state = np.empty((h, w_px, 4))  # E c (RGB) and c, blurred incrementally
        state[..., :3] = e * self.coverage[..., None]
        state[..., 3] = self.coverage
        tmp_t = np.empty((w_px, h, 4))
        acc = np.zeros((h, w_px, 3))
        none = np.empty((0, 0, 0))
        level = 0
        for k, taps in enumerate(self.passes):
            if taps is None:  # an identity blur: accumulate the state as it is
                _upsample_accumulate_kernel(state, float(2 ** level), self.weights[k], acc)
                continue
            (ru, qu, su), (rv, qv, sv) = taps
            while level < self.levels[k]:  # the state is smooth enough for a grid twice as coarse
                coarse = np.empty(((state.shape[0] + 1) // 2, (state.shape[1] + 1) // 2, 4))
                _downsample_kernel(state, coarse)
                state = coarse
                tmp_t = np.empty((state.shape[1], state.shape[0], 4))
                level += 1
            _blur_rows_t_kernel(state, ru, qu, su, tmp_t, none, acc)  # along u, transposed out
            if level == 0:
                _blur_rows_t_kernel(tmp_t, rv, qv, sv, state, self.weights[k], acc)  # along v, back; accumulate
            else:
                _blur_rows_t_kernel(tmp_t, rv, qv, sv, state, none, acc)
                _upsample_accumulate_kernel(state, float(2 ** level), self.weights[k], acc)
        acc /= np.pi
        acc[self.uncovered] = 0.0
        return acc


def diffuse_texture_from_maps(
    irradiance_tex,
    rd_tex,
    translucency_tex,
    mm_per_texel,
    coverage,
    *,
    table: SoGTable | None = None,
    truncate: float = _DEFAULT_TRUNCATE,
) -> np.ndarray:
    """:func:`sog_weights` of the albedo / translucency maps, then :func:`diffuse_texture`.

    Parameters
    ----------
    irradiance_tex : (H, W, 3) array_like
    rd_tex : (H, W, 3) array_like
        Albedo ``Rd`` per texel, in (0, 1) on covered texels (uncovered
        texels are not used; any value is replaced).
    translucency_tex : (H, W, 3) array_like, mm
        ``1/sigma_tr`` per texel (> 0 on covered texels).
    mm_per_texel, coverage, truncate : as in :func:`diffuse_texture`
    table : SoGTable, keyword-only
        Default :func:`default_sog_table`.

    Returns
    -------
    M_tex : (H, W, 3) ndarray
    """
    cov = as_real(coverage, "coverage")
    rd = as_real(rd_tex, "rd_tex").copy()
    tr = as_real(translucency_tex, "translucency_tex").copy()
    if rd.shape != tr.shape or rd.ndim != 3 or rd.shape[:2] != cov.shape:
        raise InputError(
            f"rd_tex {rd.shape} and translucency_tex {tr.shape} must both be (H, W, 3) with (H, W) = {cov.shape}"
        )
    off = ~(cov > 0.0)
    rd[off] = 0.5
    tr[off] = 1.0
    tab = default_sog_table() if table is None else table
    weights = sog_weights(rd, tr, table=tab)
    return diffuse_texture(
        irradiance_tex, weights, mm_per_texel, cov, variances_mm2=tab.variances_mm2, truncate=truncate
    )
