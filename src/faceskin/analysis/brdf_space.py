"""The space of surface BRDFs of a database (Weyrich et al. 2006 §10.1, Figures 14 and 15).

Full-basis coefficient vectors
------------------------------
The paper fits the complete basis (59 BRDFs) at 5,000 (dataset A) or 2,000
(dataset B) random points per face and analyses those coefficient vectors.
A faceskin model bundle keeps the coefficients over *its own* basis:

* a ground-truth subject (:func:`faceskin.synth.subject.make_subject`): its
  coefficient maps are over the full basis already; they are used as they are;
* a fitted model: its coefficients ``w`` are over ``k`` NMF basis BRDFs whose
  tables are ``t'_j = sum_K H_jK t_K`` of the full basis, and the bundle
  records ``H`` (``basis.metadata["nmf_H"]``, over
  ``metadata["nmf_source_names"]``; :func:`faceskin.fit.basis.nmf_basis`).
  The fit's full-basis NNLS solutions at its NMF sample are not stored, so
  the full-basis vector of a texel is its NMF expansion ``x = w H``, which
  gives exactly the same BRDF (``sum_j w_j t'_j = sum_K x_K t_K``) but lies
  in the ``k``-dimensional span of ``H``: a fitted face's own curve reaches
  0 at its ``k`` by construction (:func:`full_basis_coefficients`).

Coefficients are in the model's fit space (linear or cube-root); faces are
compared only within one (basis names, space) key.

Average BRDFs (Figure 14)
-------------------------
The mean coefficient vector of a group of texels rendered on a sphere under
distant point lights, viewer at +z: per pixel with normal ``n``,
``L = Fr(eta, n.wi) fs(wi, wo) (n.wi)`` (:func:`faceskin.model.skin.surface_brdf`,
the model's one copy of the formula, without ``Fr`` when the model's
``surface_fresnel`` is False), ``fs`` from :meth:`BRDFBasis.evaluate`
(which cubes in the cube-root space).

NMF error curves (Figure 15)
----------------------------
``X (P, K) ~ W H`` by scikit-learn's NMF (coordinate descent, Frobenius loss,
``init="nndsvda"``, fixed ``random_state``), relative error
``e(k) = ||X - W H||_F / ||X||_F`` for ``k = 1..12``. The curve *levels off*
at the first ``k`` with

    e(k) <= e(k_max) + tol e(1),      tol = 0.02 (LEVEL_OFF_TOL),

i.e. the first ``k`` within 2 % of the one-basis error of the best error on
the curve (:func:`level_off_k`), applied to the curve's lower envelope
``min_{j <= k} e(j)`` (:func:`error_envelope`): each ``k`` is a separate
NMF from its own start, and a local optimum can lie above the one found
with fewer bases although the ``k``-basis optimum never does (a basis can
be left unused).
"""

from __future__ import annotations

import os
import warnings

import numpy as np

from faceskin.errors import InputError
from faceskin.io.atomic import atomic_file
from faceskin.model.brdf import BRDFBasis
from faceskin.model.skin import local_frame, surface_brdf, to_local

__all__ = ["KS", "LEVEL_OFF_TOL", "LIGHT_DIRS", "error_envelope", "full_basis_coefficients", "level_off_k", "nmf_relative_errors",
           "plot_brdf_spheres", "plot_nmf_curves", "render_brdf_spheres", "sample_texels"]

KS = tuple(range(1, 13))
"""Numbers of NMF bases of the error curves (Figure 15: 1..12)."""
LEVEL_OFF_TOL = 0.02
"""Tolerance of :func:`level_off_k`, a fraction of ``e(1)``."""
LIGHT_DIRS = ((0.90, 0.25, -0.35), (-0.55, -0.45, 0.70))
"""Figure 14's two lights (towards the light, viewer at +z): back lighting from a grazing angle, front from lower left."""


def full_basis_coefficients(coeffs, basis: BRDFBasis) -> tuple[np.ndarray, tuple[str, ...], str]:
    """Coefficients ``(..., k)`` over ``basis`` -> ``(coefficients over the full basis, its names, space)``.

    An NMF basis (``metadata["nmf_H"]``) is expanded, ``x = w H``; any other
    basis is the full basis itself (module docstring).
    """
    c = np.asarray(coeffs, dtype=np.float64)
    if c.shape[-1] != basis.n_basis:
        raise InputError(f"coefficients have {c.shape[-1]} channels for a basis of {basis.n_basis} BRDFs")
    H = basis.metadata.get("nmf_H") if isinstance(basis.metadata, dict) else None
    if H is None:
        return c, tuple(basis.names), basis.space
    H = np.asarray(H, dtype=np.float64)
    names = tuple(basis.metadata.get("nmf_source_names", ()))
    if H.shape != (basis.n_basis, len(names)):
        raise InputError(f"basis metadata nmf_H {H.shape} does not match {basis.n_basis} NMF BRDFs over "
                         f"{len(names)} source names")
    return c @ H, names, basis.space


def sample_texels(mask, n: int, rng: np.random.Generator) -> np.ndarray:
    """Flat indices of ``min(n, count)`` distinct random texels where ``mask`` is true (sorted)."""
    idx = np.flatnonzero(np.asarray(mask, dtype=bool))
    if idx.size == 0:
        raise InputError("no skin texels to sample")
    if int(n) >= idx.size:
        return idx
    return np.sort(rng.choice(idx, size=int(n), replace=False))


def nmf_relative_errors(X, ks=KS, *, seed: int = 0, max_iter: int = 400, tol: float = 1e-4) -> np.ndarray:
    """``e(k) = ||X - W H||_F / ||X||_F`` of scikit-learn's NMF for each ``k`` in ``ks`` (module docstring).

    A ``k`` larger than ``min(P, K)`` repeats the error at ``min(P, K)``
    (the factorisation is then exact in principle).
    """
    from sklearn.decomposition import NMF
    from sklearn.exceptions import ConvergenceWarning

    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.size == 0 or not np.isfinite(X).all() or (X < 0).any():
        raise InputError(f"NMF needs a finite non-negative (P, K) matrix, got shape {X.shape}")
    norm = float(np.linalg.norm(X))
    if norm == 0:
        return np.zeros(len(ks))
    cap = min(X.shape)
    out, cache = [], {}
    for k in ks:
        kk = min(int(k), cap)
        if kk not in cache:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                model = NMF(n_components=kk, init="nndsvda", solver="cd", beta_loss="frobenius",
                            max_iter=max_iter, tol=tol, random_state=seed)
                W = model.fit_transform(X)
            cache[kk] = float(np.linalg.norm(X - W @ model.components_)) / norm
        out.append(cache[kk])
    return np.array(out)


def error_envelope(errors) -> np.ndarray:
    """The lower envelope ``min_{j <= k} e(j)`` of an error curve (module docstring)."""
    return np.minimum.accumulate(np.asarray(errors, dtype=np.float64))


def level_off_k(ks, errors, *, tol: float = LEVEL_OFF_TOL) -> int:
    """First ``k`` with ``E(k) <= min E + tol E(1)``, ``E`` the envelope of ``errors`` (module docstring)."""
    ks = np.asarray(ks)
    e = error_envelope(errors)
    if ks.size == 0 or ks.size != e.size:
        raise InputError("an error curve needs as many errors as ks")
    return int(ks[np.flatnonzero(e <= e.min() + float(tol) * e[0])[0]])


def render_brdf_spheres(basis: BRDFBasis, coeffs, *, eta: float, surface_fresnel: bool,
                        light_dirs=LIGHT_DIRS, size: int = 96) -> np.ndarray:
    """Radiance of each coefficient vector's BRDF on a unit-irradiance-lit sphere (module docstring).

    Parameters
    ----------
    basis : BRDFBasis
    coeffs : (M, K) array_like, non-negative, over ``basis``
    eta, surface_fresnel : keyword-only, the model's
    light_dirs : (L, 3) array_like, keyword-only
    size : int, keyword-only

    Returns
    -------
    (M, L, size, size) float64; 0 outside the sphere and where the light is below the horizon
    """
    c = np.atleast_2d(np.asarray(coeffs, dtype=np.float64))
    if c.shape[1] != basis.n_basis:
        raise InputError(f"coefficients have {c.shape[1]} entries for {basis.n_basis} basis BRDFs")
    lights = np.asarray(light_dirs, dtype=np.float64)
    lights = lights / np.linalg.norm(lights, axis=1, keepdims=True)
    g = (np.arange(int(size)) + 0.5) / int(size) * 2.0 - 1.0
    x, y = np.meshgrid(g, -g)
    inside = x * x + y * y < 1.0
    n = np.stack([x[inside], y[inside], np.sqrt(1.0 - x[inside] ** 2 - y[inside] ** 2)], axis=1)
    t, s, n = local_frame(n)
    wo = to_local(np.broadcast_to([0.0, 0.0, 1.0], n.shape).copy(), t, s, n)
    out = np.zeros((c.shape[0], lights.shape[0], int(size), int(size)))
    for li, light in enumerate(lights):
        wi = to_local(np.broadcast_to(light, n.shape).copy(), t, s, n)
        lit = wi[:, 2] > 0.0
        for m in range(c.shape[0]):
            fs = basis.evaluate(c[m].astype(np.float32), wi[lit], wo[lit], interpolation="trilinear")
            vals = np.zeros(n.shape[0])
            vals[lit] = surface_brdf(fs, wi[lit, 2], eta, fresnel=bool(surface_fresnel)) * wi[lit, 2]
            out[m, li][inside] = vals
    return out


def plot_brdf_spheres(images, labels, out_png, *, title: str = "") -> None:
    """A PNG of Figure 14: one column per BRDF, one row per light; display ``(L / L_ref)^(1/3)``.

    ``L_ref`` is the 99.9th percentile of all images together (one scale, so
    that the BRDFs compare).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    images = np.asarray(images, dtype=np.float64)
    m, n_l = images.shape[:2]
    lit = images[images > 0]
    ref = float(np.percentile(lit, 99.9)) if lit.size else 1.0
    fig = Figure(figsize=(1.6 * m + 0.4, 1.7 * n_l + 0.5), dpi=100, facecolor="white")
    FigureCanvasAgg(fig)
    for j in range(m):
        for li in range(n_l):
            ax = fig.add_subplot(n_l, m, li * m + j + 1)
            ax.imshow(np.cbrt(np.clip(images[j, li] / ref, 0.0, 1.0)), cmap="gray", vmin=0, vmax=1)
            ax.set_axis_off()
            if li == 0:
                ax.set_title(str(labels[j]), fontsize=8)
    fig.suptitle(title or "average surface BRDF (cf. Weyrich et al. 2006, Fig. 14); top: grazing back light, "
                 "bottom: front light from lower left", fontsize=8)
    with atomic_file(out_png) as tmp:
        fig.savefig(os.fspath(tmp), format="png", facecolor="white")


def plot_nmf_curves(curves: dict, out_png) -> None:
    """A PNG of Figure 15: ``label -> (ks, errors, k_level)``, each curve normalised to its ``e(1)``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.0, 3.6), dpi=120, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for label, (ks, err, k_level) in curves.items():
        err = np.asarray(err, dtype=np.float64)
        e = err / err[0] if err[0] > 0 else err
        line, = ax.plot(ks, e, "o-", ms=3, label=f"{label} (levels off at k = {k_level})")
        ax.axvline(k_level, color=line.get_color(), ls=":", lw=1)
    ax.set_xlabel("number of NMF basis BRDFs k")
    ax.set_ylabel("relative error e(k) / e(1)")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("NMF reconstruction error (cf. Weyrich et al. 2006, Fig. 15)", fontsize=9)
    fig.tight_layout()
    with atomic_file(out_png) as tmp:
        fig.savefig(os.fspath(tmp), format="png", facecolor="white")
