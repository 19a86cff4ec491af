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
Per texel ``j``, minimise a weighted squared error in the paper's cube-root
space (PAPER.md §4: the NMF is fitted there because it evens out the dynamic
range between the specular peak and the tails that cover most of an image):

    E_j(alpha, s) = sum_k w_k (f_model,jk^(1/3) - s^(1/3) g_k(alpha)^(1/3))^2,
    w_k = m_k cos^2 theta_i,k cos theta_o,k,

over ``K`` direction pairs (:func:`sample_directions`) with solid-angle
weights ``m_k`` (a quadrature over both hemispheres) times ``cos^2 theta_i``
(reflected radiance under unit irradiance is ``f cos theta_i``) times
``cos theta_o`` (an image covers a surface element in proportion to its
projected area). For a fixed
``alpha`` the optimal ``t = s^(1/3)`` is closed form, ``t* = <F, G>_w / <G, G>_w``
(``F``, ``G`` the cube roots, clipped at 0), and the remaining error is
``<F, F>_w - <F, G>_w^2 / <G, G>_w``; ``alpha`` is chosen on a log-spaced
grid (:data:`ALPHA_GRID`, ratio 1.047 between neighbours), then refined by
a parabola through the best grid point and its neighbours in ``log alpha``.
Everything is matrix products of ``(texels x K)`` model values with
``(grid x K)`` lobe values: the basis is isotropic and evaluated in the local
frame, so one gather of the basis at the ``K`` pairs serves every texel.
``space="linear"`` fits the values themselves (the peak then dominates).

Per texel the relative RMSE ``sqrt(sum w (f - s g)^2 / sum w f^2)`` (linear
values) and its cube-root counterpart are returned (:class:`SpecularFit`);
``benchmarks/validate_exports.py`` and the README report them. A single lobe
cannot hold every basis combination (sheen / retro-reflective parts, the
``Fr(eta, n.wi)`` factor that rises at grazing angles): the residual is what
the export loses of the surface term.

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
    rel_rmse_cbrt : (H, W) float32 ndarray
        The same in the cube-root space the fit minimises in.
    eta : float
        The index of refraction of the lobe's Fresnel factor (the model's).
    """

    alpha: np.ndarray
    scale: np.ndarray
    rel_rmse: np.ndarray
    rel_rmse_cbrt: np.ndarray
    eta: float

    @property
    def roughness(self) -> np.ndarray:
        """Perceptual roughness ``sqrt(alpha)`` (glTF ``roughnessFactor``, Blender ``Roughness``)."""
        return np.sqrt(self.alpha)

    def summary(self, mask=None) -> dict:
        """Median / 90th percentile / mean of the fit's relative RMSE and the parameter ranges (over ``mask``)."""
        m = np.ones(self.alpha.shape, bool) if mask is None else np.asarray(mask, bool)
        e, a, s = self.rel_rmse[m], self.alpha[m], self.scale[m]
        ec = self.rel_rmse_cbrt[m]
        return {"rel_rmse_median": float(np.median(e)), "rel_rmse_p90": float(np.percentile(e, 90)),
                "rel_rmse_mean": float(e.mean()), "rel_rmse_cbrt_median": float(np.median(ec)),
                "rel_rmse_cbrt_p90": float(np.percentile(ec, 90)), "alpha_median": float(np.median(a)),
                "alpha_range": [float(a.min()), float(a.max())], "scale_median": float(np.median(s)),
                "scale_range": [float(s.min()), float(s.max())], "texels": int(m.sum())}


def sample_directions(n_theta_i: int = 8, n_theta_o: int = 12, n_phi: int = 12,
                      theta_max_deg: float = 85.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local-frame direction pairs the fit uses, with their solid-angle weights.

    A product grid: light at ``theta_i`` (``n_theta_i`` cell midpoints of
    ``[0, theta_max]``, phi 0), viewer at ``theta_o`` (``n_theta_o``
    midpoints) and ``phi_o`` (``n_phi`` midpoints of ``[0, pi]``; the lobes
    are isotropic and symmetric about the plane of incidence). The weights
    ``sin theta_i sin theta_o`` make sums over the grid quadratures over
    both hemispheres, so every part of the (wi, wo) domain counts by its
    measure, as the pixels of an image of a curved surface do; the
    specular peak gets no extra weight.

    Returns
    -------
    wi, wo : (K, 3) float64 ndarrays, unit, normal +z
    measure : (K,) float64 ndarray, the pairs' solid-angle weights (sum 1)
    """
    tmax = np.radians(theta_max_deg)
    ti = (np.arange(n_theta_i) + 0.5) * tmax / n_theta_i
    to = (np.arange(n_theta_o) + 0.5) * tmax / n_theta_o
    po = (np.arange(n_phi) + 0.5) * np.pi / n_phi
    a, b, c = (x.ravel() for x in np.meshgrid(ti, to, po, indexing="ij"))
    wi = np.stack([np.sin(a), np.zeros_like(a), np.cos(a)], axis=1)
    wo = np.stack([np.sin(b) * np.cos(c), np.sin(b) * np.sin(c), np.cos(b)], axis=1)
    measure = np.sin(a) * np.sin(b)
    return wi, wo, measure / measure.sum()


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


def model_surface_samples(model: SkinModel, wi, wo, coeffs=None) -> np.ndarray:  # noqa: D401
    """The model's surface term ``Fr(eta, n.wi) fs`` at local-frame pairs for every texel: ``(H*W, K)`` float64.

    The basis is gathered once at the ``K`` pairs (trilinear) and combined
    with every texel's coefficients in the model's fit space.
    """
    wi, wo = np.asarray(wi, float), np.asarray(wo, float)
    c = (model.coeffs if coeffs is None else np.asarray(coeffs)).reshape(-1, model.basis.n_basis)
    b = model.basis.gather(wi, wo, interpolation="trilinear").astype(np.float64)  # (K, n_basis), fit space
    return _surface_values(model, c, b, wi)


def fit_specular(model: SkinModel, *, directions=None, alpha_grid=ALPHA_GRID, space: str = "cube-root",
                 weight_power: float = 2.0, view_power: float = 1.0) -> SpecularFit:
    """Fit a GGX lobe (alpha, scale) to every texel's surface term (module docstring).

    Parameters
    ----------
    model : SkinModel
    directions : (wi, wo, measure), keyword-only
        Local-frame sample pairs ((K, 3) each) and their weights (K,);
        default :func:`sample_directions`.
    alpha_grid : (A,) array_like, keyword-only
        Increasing roughness values searched (refined between neighbours).
    space : "cube-root" or "linear", keyword-only
        Where the squared error is measured (module docstring).
    weight_power : float, keyword-only
        Exponent ``p`` of the ``cos^p theta_i`` weight (2: radiance squared).
    view_power : float, keyword-only
        Exponent ``q`` of the ``cos^q theta_o`` weight (1: an image sees a
        surface element in proportion to its projected area).

    Returns
    -------
    SpecularFit
        Maps of the model's texture size.
    """
    wi, wo, measure = sample_directions() if directions is None else (np.asarray(d, float) for d in directions)
    grid = np.asarray(alpha_grid, float)
    if grid.ndim != 1 or grid.size < 3 or np.any(np.diff(grid) <= 0) or grid[0] <= 0:
        raise InputError("alpha_grid must be >= 3 increasing values > 0")
    h, w = model.coeffs.shape[:2]
    weight = measure * np.clip(wi[:, 2], 0.0, 1.0) ** weight_power * np.clip(wo[:, 2], 0.0, 1.0) ** view_power
    if space not in ("cube-root", "linear"):
        raise InputError(f"space must be 'cube-root' or 'linear', got {space!r}")
    root = np.cbrt if space == "cube-root" else (lambda a: a)
    g = root(ggx_lobe(wi, wo, grid, model.eta))                      # (A, K), in the fit space
    gg = (g * g) @ weight                                            # (A,)
    b = model.basis.gather(wi, wo, interpolation="trilinear").astype(np.float64)  # (K, n_basis), fit space
    coeffs = model.coeffs.reshape(-1, model.basis.n_basis)
    alpha, scale, rel, rel_cbrt = (np.empty(coeffs.shape[0]) for _ in range(4))
    for start in range(0, coeffs.shape[0], _CHUNK):
        sl = slice(start, start + _CHUNK)
        f = _surface_values(model, coeffs[sl], b, wi)                # (N, K)
        alpha[sl], scale[sl], rel[sl], rel_cbrt[sl] = _fit_block(f, g, gg, grid, weight, wi, wo, model.eta, space)
    return SpecularFit(alpha=alpha.reshape(h, w).astype(np.float32), scale=scale.reshape(h, w).astype(np.float32),
                       rel_rmse=rel.reshape(h, w).astype(np.float32),
                       rel_rmse_cbrt=rel_cbrt.reshape(h, w).astype(np.float32), eta=float(model.eta))


def _surface_values(model: SkinModel, coeffs, b, wi) -> np.ndarray:
    fs = np.maximum(coeffs.astype(np.float64) @ b.T, 0.0)
    if model.fit_space == "cube-root":
        fs = fs ** 3
    if model.surface_fresnel:
        fs = fs * fresnel_reflectance(np.clip(wi[:, 2], 0.0, 1.0), model.eta)[None, :]
    return fs


def _fit_block(f, g, gg, grid, weight, wi, wo, eta, space):
    """Grid search + parabolic refinement in log alpha for one block of texels, in the cube-root space.

    ``f`` (N, K) linear model values; ``g`` (A, K) cube roots of the unit
    lobes on the grid and ``gg`` their weighted squared norms. Returns alpha,
    s and the relative RMSE in the linear and in the cube-root space.
    """
    cube = space == "cube-root"
    fc = np.cbrt(f) if cube else f
    ff = (fc * fc) @ weight                                          # (N,)
    fg = (fc * weight) @ g.T                                         # (N, A)
    err = ff[:, None] - np.maximum(fg, 0.0) ** 2 / gg[None, :]
    best = np.clip(np.argmin(err, axis=1), 1, grid.size - 2)
    x = np.log(grid)
    rows = np.arange(err.shape[0])
    e0, e1, e2 = err[rows, best - 1], err[rows, best], err[rows, best + 1]
    denom = e0 - 2.0 * e1 + e2
    step = np.where(denom > 0, 0.5 * (e0 - e2) / np.where(denom > 0, denom, 1.0), 0.0)
    alpha = np.exp(x[best] + np.clip(step, -1.0, 1.0) * (x[best + 1] - x[best]))
    alpha = np.clip(alpha, grid[0], grid[-1])
    # scale and errors at the refined alpha, texel by texel (one lobe per texel)
    g_lin = ggx_lobe(wi, wo, alpha, eta)
    g_best = np.cbrt(g_lin) if cube else g_lin
    fgb = np.einsum("nk,nk->n", fc * weight[None], g_best)
    ggb = np.einsum("nk,nk->n", g_best * weight[None], g_best)
    t = np.maximum(fgb, 0.0) / np.maximum(ggb, 1e-300)               # s^(1/3) (cube-root) or s
    scale = t ** 3 if cube else t
    live = ff > 0
    resid_c = ((fc - t[:, None] * g_best) ** 2) @ weight
    rel_c = np.where(live, np.sqrt(resid_c / np.where(live, ff, 1.0)), 0.0)
    f2 = (f * f) @ weight
    resid = ((f - scale[:, None] * g_lin) ** 2) @ weight
    rel = np.where(live, np.sqrt(resid / np.where(live, f2, 1.0)), 0.0)
    return np.where(live, alpha, grid[-1]), np.where(live, scale, 0.0), rel, rel_c
