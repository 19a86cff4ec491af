"""A GGX (Trowbridge-Reitz) lobe fitted per texel to the model's surface term: what every export target holds.

Other renderers cannot evaluate a tabulated, NMF-reduced basis; they hold one
microfacet lobe with a roughness and a specular weight. Each texel's surface
term (PAPER.md §1, the first term of Eq. 1; :meth:`SkinModel.surface_term`)

    f_model(wi, wo) = Fr(eta, n.wi) fs(wi, wo)      (fs the basis combination,
                                                     Fr only when ``surface_fresnel``)

is replaced by a dielectric GGX lobe with the model's own eta,

    f_ggx(wi, wo; alpha, s) = s D(h; alpha) G2(wi, wo; alpha) Fr(eta, h.wi) / (4 n.wi n.wo)

with ``D`` the Trowbridge-Reitz distribution (Walter et al. 2007, Eq. 33)

    D(h) = alpha^2 / (pi (cos^2 theta_h (alpha^2 - 1) + 1)^2),

``G2 = G1(wi) G1(wo)`` the separable Smith masking (Walter et al. 2007, Eq. 34)

    G1(w) = 2 / (1 + sqrt(1 + alpha^2 tan^2 theta)),

and ``s`` a specular scale (1 for a bare dielectric interface). This is the
rough dielectric reflection lobe of Mitsuba 3 (``roughconductor`` with
``k = 0`` / ``roughdielectric``), pbrt-v4 (``TrowbridgeReitz`` + ``FrDielectric``),
Blender's Principled BSDF and glTF's ``KHR_materials_specular`` (up to their
Fresnel approximations).

The fit
-------
Per texel ``j``, minimise the cosine-weighted squared error over ``K`` fixed
direction pairs ``(wi_k, wo_k)`` (:func:`sample_directions`; reflected
radiance under unit irradiance is ``f cos theta_i``):

    E_j(alpha, s) = sum_k w_k (f_model,jk - s g_k(alpha))^2,  w_k = cos^2 theta_i,k.

For a fixed ``alpha`` the optimal scale is closed form, ``s* = <f, g>_w / <g, g>_w``
(clipped at 0), and the remaining error is ``<f, f>_w - <f, g>_w^2 / <g, g>_w``;
``alpha`` is chosen on a log-spaced grid (:data:`ALPHA_GRID`, ratio
``1.047`` between neighbours), then refined by a parabola through the best
grid point and its neighbours in ``log alpha``. Everything is matrix
products of ``(texels x K)`` model values with ``(grid x K)`` lobe values:
the basis is isotropic and evaluated in the local frame, so one gather of the
basis at the ``K`` pairs serves every texel.

The relative RMSE ``sqrt(E_j / <f, f>_w)`` per texel is returned
(:class:`SpecularFit`); ``benchmarks/validate_exports.py`` and the README
report it.

References
----------
.. [1] B. Walter, S. Marschner, H. Li, K. Torrance, "Microfacet Models for
   Refraction through Rough Surfaces", EGSR 2007.
.. [2] T. Weyrich et al., "Analysis of Human Faces using a Measurement-Based
   Skin Reflectance Model", SIGGRAPH 2006, §4.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from faceskin.errors import InputError
from faceskin.model.fresnel import fresnel_reflectance
from faceskin.model.skin import SkinModel

__all__ = ["ALPHA_GRID", "SpecularFit", "fit_specular", "ggx_lobe", "model_surface_samples", "sample_directions"]

_CHUNK = 32768  # texels per block (a block's (texels x K) arrays stay ~100 MB)

ALPHA_GRID = np.geomspace(0.01, 1.0, 100)
"""Roughness values ``alpha`` (GGX width, ``alpha = roughness^2`` in glTF / Blender terms) the fit searches."""


@dataclass(eq=False)
class SpecularFit:
    """Per-texel GGX fit of a model's surface term (:func:`fit_specular`).

    Attributes
    ----------
    alpha : (H, W) float32 ndarray
        GGX roughness ``alpha`` in [0.01, 1].
    scale : (H, W) float32 ndarray
        Specular scale ``s >= 0`` (1: a bare dielectric of index eta).
    rel_rmse : (H, W) float32 ndarray
        Cosine-weighted relative RMSE of the fitted lobe against the model's
        surface term over :func:`sample_directions` (0 where the term is 0).
    eta : float
        The index of refraction of the lobe's Fresnel factor (the model's).
    """

    alpha: np.ndarray
    scale: np.ndarray
    rel_rmse: np.ndarray
    eta: float

    @property
    def roughness(self) -> np.ndarray:
        """Perceptual roughness ``sqrt(alpha)`` (glTF ``roughnessFactor``, Blender ``Roughness``)."""
        return np.sqrt(self.alpha)

    def summary(self, mask=None) -> dict:
        """Median / 90th percentile / mean of the fit's relative RMSE and the parameter ranges (over ``mask``)."""
        m = np.ones(self.alpha.shape, bool) if mask is None else np.asarray(mask, bool)
        e, a, s = self.rel_rmse[m], self.alpha[m], self.scale[m]
        return {"rel_rmse_median": float(np.median(e)), "rel_rmse_p90": float(np.percentile(e, 90)),
                "rel_rmse_mean": float(e.mean()), "alpha_median": float(np.median(a)),
                "alpha_range": [float(a.min()), float(a.max())], "scale_median": float(np.median(s)),
                "scale_range": [float(s.min()), float(s.max())], "texels": int(m.sum())}


def sample_directions(theta_i_deg=(0.0, 20.0, 40.0, 60.0, 75.0), n_theta_o: int = 9, n_phi: int = 7,
                      theta_o_max_deg: float = 80.0) -> tuple[np.ndarray, np.ndarray]:
    """Local-frame direction pairs the fit uses: light at ``theta_i`` (phi 0), viewer over a hemisphere grid.

    ``theta_o`` in ``[0, theta_o_max]`` (``n_theta_o`` values), ``phi_o`` in
    ``[0, pi]`` (``n_phi`` values; the lobes are isotropic and symmetric
    about the plane of incidence), plus the exact mirror direction of each
    ``theta_i`` (the peak a grid would miss).

    Returns
    -------
    wi, wo : (K, 3) float64 ndarrays, unit, normal +z
    """
    ti = np.radians(np.asarray(theta_i_deg, float))
    to = np.radians(np.linspace(0.0, theta_o_max_deg, n_theta_o))
    po = np.linspace(0.0, np.pi, n_phi)
    a, b, c = np.meshgrid(ti, to, po, indexing="ij")
    a, b, c = a.ravel(), b.ravel(), c.ravel()
    a = np.concatenate([a, ti])
    b = np.concatenate([b, ti])
    c = np.concatenate([c, np.full(ti.shape, np.pi)])  # the mirror direction
    wi = np.stack([np.sin(a), np.zeros_like(a), np.cos(a)], axis=1)
    wo = np.stack([np.sin(b) * np.cos(c), np.sin(b) * np.sin(c), np.cos(b)], axis=1)
    return wi, wo


def ggx_lobe(wi, wo, alpha, eta) -> np.ndarray:
    """The unit-scale dielectric GGX lobe ``D G2 Fr(eta, h.wi) / (4 n.wi n.wo)`` (module docstring), 1/sr.

    Parameters
    ----------
    wi, wo : (K, 3) array_like
        Unit local-frame directions (normal +z).
    alpha : (A,) array_like or float
        GGX roughness, > 0.
    eta : float
        Index of refraction of the Fresnel factor.

    Returns
    -------
    (A, K) float64 ndarray (``(K,)`` for a scalar ``alpha``); 0 below either horizon.
    """
    wi, wo = np.asarray(wi, float), np.asarray(wo, float)
    scalar = np.ndim(alpha) == 0
    a2 = np.atleast_1d(np.asarray(alpha, float))[:, None] ** 2
    if np.any(a2 <= 0):
        raise InputError(f"alpha must be > 0, got {alpha!r}")
    h = wi + wo
    h /= np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-12)
    ci, co, ch = wi[:, 2], wo[:, 2], h[:, 2]
    d = a2 / (np.pi * (ch ** 2 * (a2 - 1.0) + 1.0) ** 2)

    def g1(c):
        c = np.clip(c, 1e-9, 1.0)
        return 2.0 / (1.0 + np.sqrt(1.0 + a2 * (1.0 - c * c) / (c * c)))

    fr = fresnel_reflectance(np.clip(np.sum(wi * h, axis=1), 0.0, 1.0), eta)
    f = d * g1(ci) * g1(co) * fr / (4.0 * np.clip(ci, 1e-9, 1.0) * np.clip(co, 1e-9, 1.0))
    f = np.where((ci > 0) & (co > 0), f, 0.0)
    return f[0] if scalar else f


def model_surface_samples(model: SkinModel, wi, wo, coeffs=None) -> np.ndarray:
    """The model's surface term ``Fr(eta, n.wi) fs`` at local-frame pairs for every texel: ``(H*W, K)`` float64.

    The basis is gathered once at the ``K`` pairs (trilinear) and combined
    with every texel's coefficients in the model's fit space.
    """
    wi, wo = np.asarray(wi, float), np.asarray(wo, float)
    c = (model.coeffs if coeffs is None else np.asarray(coeffs)).reshape(-1, model.basis.n_basis)
    b = model.basis.gather(wi, wo, interpolation="trilinear").astype(np.float64)  # (K, n_basis), fit space
    return _surface_values(model, c, b, wi)


def fit_specular(model: SkinModel, *, directions=None, alpha_grid=ALPHA_GRID) -> SpecularFit:
    """Fit a GGX lobe (alpha, scale) to every texel's surface term (module docstring).

    Parameters
    ----------
    model : SkinModel
    directions : (wi, wo) pair of (K, 3) arrays, keyword-only
        Local-frame sample pairs; default :func:`sample_directions`.
    alpha_grid : (A,) array_like, keyword-only
        Increasing roughness values searched (refined between neighbours).

    Returns
    -------
    SpecularFit
        Maps of the model's texture size.
    """
    wi, wo = sample_directions() if directions is None else (np.asarray(d, float) for d in directions)
    grid = np.asarray(alpha_grid, float)
    if grid.ndim != 1 or grid.size < 3 or np.any(np.diff(grid) <= 0) or grid[0] <= 0:
        raise InputError("alpha_grid must be >= 3 increasing values > 0")
    h, w = model.coeffs.shape[:2]
    weight = np.clip(wi[:, 2], 0.0, 1.0) ** 2
    g = ggx_lobe(wi, wo, grid, model.eta)                            # (A, K)
    gg = (g * g) @ weight                                            # (A,)
    b = model.basis.gather(wi, wo, interpolation="trilinear").astype(np.float64)  # (K, n_basis), fit space
    coeffs = model.coeffs.reshape(-1, model.basis.n_basis)
    alpha, scale, rel = (np.empty(coeffs.shape[0]) for _ in range(3))
    for start in range(0, coeffs.shape[0], _CHUNK):
        sl = slice(start, start + _CHUNK)
        f = _surface_values(model, coeffs[sl], b, wi)                # (N, K)
        alpha[sl], scale[sl], rel[sl] = _fit_block(f, g, gg, grid, weight, wi, wo, model.eta)
    return SpecularFit(alpha=alpha.reshape(h, w).astype(np.float32), scale=scale.reshape(h, w).astype(np.float32),
                       rel_rmse=rel.reshape(h, w).astype(np.float32), eta=float(model.eta))


def _surface_values(model: SkinModel, coeffs, b, wi) -> np.ndarray:
    fs = np.maximum(coeffs.astype(np.float64) @ b.T, 0.0)
    if model.fit_space == "cube-root":
        fs = fs ** 3
    if model.surface_fresnel:
        fs = fs * fresnel_reflectance(np.clip(wi[:, 2], 0.0, 1.0), model.eta)[None, :]
    return fs


def _fit_block(f, g, gg, grid, weight, wi, wo, eta):
    """Grid search + parabolic refinement in log alpha for one block of texels (module docstring)."""
    ff = (f * f) @ weight                                            # (N,)
    fg = (f * weight) @ g.T                                          # (N, A)
    err = ff[:, None] - np.maximum(fg, 0.0) ** 2 / gg[None, :]
    best = np.clip(np.argmin(err, axis=1), 1, grid.size - 2)
    x = np.log(grid)
    rows = np.arange(err.shape[0])
    e0, e1, e2 = err[rows, best - 1], err[rows, best], err[rows, best + 1]
    denom = e0 - 2.0 * e1 + e2
    step = np.where(denom > 0, 0.5 * (e0 - e2) / np.where(denom > 0, denom, 1.0), 0.0)
    alpha = np.exp(x[best] + np.clip(step, -1.0, 1.0) * (x[best + 1] - x[best]))
    alpha = np.clip(alpha, grid[0], grid[-1])
    # scale and error at the refined alpha, texel by texel (one lobe per texel)
    g_best = ggx_lobe(wi, wo, alpha, eta)
    fgb = np.einsum("nk,nk->n", f * weight[None], g_best)
    ggb = np.einsum("nk,nk->n", g_best * weight[None], g_best)
    scale = np.maximum(fgb, 0.0) / np.maximum(ggb, 1e-300)
    resid = ((f - scale[:, None] * g_best) ** 2) @ weight
    live = ff > 0
    rel = np.where(live, np.sqrt(resid / np.where(live, ff, 1.0)), 0.0)
    return np.where(live, alpha, grid[-1]), np.where(live, scale, 0.0), rel
