"""An oil-layer surface BRDF as coefficients over a basis of library lobes.

The ground-truth coefficient maps (:mod:`faceskin.synth.maps`) describe the
skin's surface reflection as a microfacet lobe of some roughness and Fresnel
reflectance, a little sheen and an optional diffuse residual;
:func:`lobe_weights` expresses that BRDF in a
:class:`~faceskin.model.brdf.BRDFBasis` whose columns are lobes of the model
library, told apart by :attr:`faceskin.model.library.LobeSpec.kind` (read
with :func:`faceskin.model.library.lobe_specs_of`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from faceskin.errors import InputError
from faceskin.model.brdf import BRDFBasis
from faceskin.model.checks import nonnegative, open_unit, positive
from faceskin.model.library import LobeSpec, lobe_specs_of

__all__ = ["lobe_weights"]

_F0_DEFAULT = 0.0278
"""Fresnel reflectance assumed for a microfacet lobe without eta (eta 1.4)."""
_LAMBERTIAN = ("lambert", "lambert_ft")
"""Families that can take the diffuse residual, the plain Lambertian first."""


def lobe_weights(
    basis: BRDFBasis,
    roughness,
    f0,
    weight,
    *,
    sheen=0.0,
    sheen_roughness: float = 0.35,
    residual=0.0,
    family: str | None = None,
    lobes: Sequence[LobeSpec | None] | None = None,
) -> np.ndarray:
    """Basis coefficients of an oil-layer BRDF: a microfacet lobe, sheen and a diffuse residual.

    The microfacet part stands for ``weight x`` a microfacet BRDF of
    roughness ``roughness`` and normal-incidence Fresnel reflectance ``f0``:
    it is spread over the two basis lobes of ``family`` whose roughness
    brackets the request, linearly in ``log(alpha)`` (of lobes sharing a
    roughness, the one whose Fresnel is nearest ``f0`` is used), each scaled by
    ``f0 / f0_k`` to correct for its own Fresnel term (requests outside the
    basis' range go to the end lobe). ``sheen`` goes to the sheen lobe
    (``charlie`` / ``velvet``) nearest to ``sheen_roughness`` and
    ``residual`` to a Lambertian lobe (``lambert``, else ``lambert_ft``).

    Parameters
    ----------
    basis : BRDFBasis
    roughness : float or (...) array_like
        Microfacet ``alpha`` (> 0).
    f0 : float or (...) array_like
        Fresnel reflectance at normal incidence, in (0, 1).
    weight : float or (...) array_like
        Non-negative specular weight (directional albedo at normal incidence
        is about ``weight f0``; skin: 0.02-0.08).
    sheen, residual : float or (...) array_like, optional
        Non-negative weights of the sheen and diffuse lobes (default 0).
    sheen_roughness : float, optional
    family : {"ggx", "beckmann", "ward", "vcavity", "gtr1"}, optional
        Microfacet family to use; default: GGX when the basis has GGX lobes,
        else Beckmann.
    lobes : sequence of LobeSpec or None, optional
        :func:`faceskin.model.library.lobe_specs_of` of the basis (one entry
        per column), to skip reading it again in loops.

    Returns
    -------
    (..., K) float64 ndarray
        Non-negative coefficients in the basis' space. In the ``"linear"``
        space ``fs = sum_k c_k b_k`` is exactly the weighted sum above. In the
        ``"cube-root"`` space each part's weights are cube-rooted and the
        microfacet pair is interpolated in cube-root space, so a single lobe
        is reproduced exactly and mixtures are the fit space's blends (its
        sum ``(sum_k c_k b_k^(1/3))^3`` is not additive).

    Raises
    ------
    InputError
        The basis has no microfacet lobe (of ``family``), or a non-zero sheen
        / residual is asked of a basis without such lobes; bad values.
    """
    lobes = lobe_specs_of(basis) if lobes is None else tuple(lobes)
    if len(lobes) != basis.n_basis:
        raise InputError(f"lobes has {len(lobes)} entries for a basis of {basis.n_basis} BRDFs")
    known = [(i, s) for i, s in enumerate(lobes) if s is not None]
    a, f, w, sh, res = np.broadcast_arrays(
        positive(roughness, "roughness"), open_unit(f0, "f0"), nonnegative(weight, "weight"),
        nonnegative(sheen, "sheen"), nonnegative(residual, "residual"))
    micro = [(i, s) for i, s in known if s.kind == "microfacet" and np.isfinite(s.roughness) and s.roughness > 0]
    if family is None:
        fams = {s.family for _, s in micro}
        family = "ggx" if "ggx" in fams else ("beckmann" if "beckmann" in fams else None)
    micro = [(i, s) for i, s in micro if s.family == family]
    if not micro:
        raise InputError(
            f"basis ({basis.n_basis} BRDFs, e.g. {list(basis.names[:3])}) has no microfacet lobe"
            f"{'' if family is None else ' of family ' + repr(family)}: lobe_weights needs lobes of the model "
            "library (metadata['lobes'] records or library names, faceskin.model.library.lobe_specs_of); "
            "use faceskin.model.library.default_basis() or tabulate_lobes()"
        )

    def f0_of(spec: LobeSpec) -> float:
        return spec.f0 if np.isfinite(spec.f0) else _F0_DEFAULT

    # one lobe per roughness: where several share an alpha, the one whose Fresnel is nearest the request
    f_req = float(np.mean(f)) if f.size else _F0_DEFAULT
    by_alpha = {}
    for i, s in micro:
        best = by_alpha.get(s.roughness)
        if best is None or abs(f0_of(s) - f_req) < abs(f0_of(best[1]) - f_req):
            by_alpha[s.roughness] = (i, s)
    micro = [by_alpha[a_k] for a_k in sorted(by_alpha)]
    log_a = np.log(np.array([s.roughness for _, s in micro]))
    f0_k = np.array([f0_of(s) for _, s in micro])
    cube = basis.space == "cube-root"
    out = np.zeros(a.shape + (basis.n_basis,))
    la = np.clip(np.log(a), log_a[0], log_a[-1])
    if len(micro) == 1:
        i0 = np.zeros(a.shape, dtype=np.int64)
        t = np.zeros(a.shape)
    else:
        i0 = np.clip(np.searchsorted(log_a, la, side="right") - 1, 0, len(micro) - 2)
        t = np.clip((la - log_a[i0]) / (log_a[i0 + 1] - log_a[i0]), 0.0, 1.0)
    cols = np.array([i for i, _ in micro])
    flat = out.reshape(-1, basis.n_basis)
    idx = np.arange(flat.shape[0])
    for k_off, frac in ((0, 1.0 - t), (1, t)):
        k = np.minimum(i0 + k_off, len(micro) - 1).reshape(-1)
        amp = (w * f / f0_k[np.minimum(i0 + k_off, len(micro) - 1)]).reshape(-1)
        c = np.cbrt(amp) * frac.reshape(-1) if cube else amp * frac.reshape(-1)
        flat[idx, cols[k]] += c  # one column a row per pass: no repeated (row, column) pair
    for amount, what in ((sh, "sheen"), (res, "residual")):
        if not np.any(amount > 0):
            continue
        if what == "sheen":
            cand = [(i, s) for i, s in known if s.kind == "sheen"]
            key = (lambda c: (abs(math.log(c[1].roughness / sheen_roughness))
                              if np.isfinite(c[1].roughness) and c[1].roughness > 0 else np.inf, c[0]))
        else:
            cand = [(i, s) for i, s in known if s.family in _LAMBERTIAN]
            key = (lambda c: (c[1].family != "lambert", c[0]))
        if not cand:
            raise InputError(f"{what} > 0 was asked but the basis has no "
                             f"{'sheen lobe (charlie / velvet)' if what == 'sheen' else 'Lambertian lobe (lambert)'}")
        best = min(cand, key=key)[0]
        flat[:, best] += (np.cbrt(amount) if cube else amount).reshape(-1)
    return out
