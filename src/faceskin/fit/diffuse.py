"""Diffuse albedo ``Rd`` and the interface reflection left for the surface BRDF (PAPER.md §3, §4).

Diffuse albedo (Weyrich et al. 2006 §6)
---------------------------------------
With the dipole's BRDF approximation ``S_brdf = Rd / pi`` (PAPER.md §3) a
lumitexel sample is

    fr = fr_cos / cos_i = Fr(eta, cos_i) f_s + (Rd / pi) Ft(eta, cos_i) Ft(eta, cos_o)

(cosines against the fine-scale normal), so every sample bounds the albedo
from above, ``Rd <= pi fr / (Ft(eta, cos_i) Ft(eta, cos_o))``, with equality
where the surface term vanishes. The estimate is a *stable minimum* of that
ratio over the lumitexel, per RGB channel:

1. grazing penalty -- samples with ``cos_i <= min_cos`` or ``cos_o <= min_cos``
   are discarded (there ``1/cos_i`` and the Fresnel factors amplify noise and
   normal errors, and the subsurface term's spatial integration of a shadow
   boundary departs most from the local ``Rd / pi``);
2. the ``k`` smallest ratios are discarded (``discard``: an integer ``k``, or a
   fraction of the remaining samples), and the next one is ``Rd``.

What the observed radiance holds: the subsurface term of the capture is the
spatially integrated, shadowed irradiance (``Ft(wo) / pi  \\int Rd(r) Ft E dA``)
plus the surface specular; the minimum picks the least specular sample, and
discarding the smallest ones removes the downward outliers (sensor noise,
samples next to a cast-shadow boundary whose neighbourhood is darker than the
surfel).

The defaults ``discard=0.05`` (the lowest 5 % dropped) and ``min_cos=0.5``
keep the bias near 1 % with a 95th percentile under 9 % (the measurements:
``docs/experiments.md``, "The stable-minimum albedo's defaults").

Least-squares refinement (beyond the paper)
-------------------------------------------
The stable minimum is biased: the noise floor of a minimum is low, every
quantile above it carries the broad specular lobe. Once a surface BRDF has
been fitted, :func:`refine_albedo` re-estimates ``Rd`` per channel by least
squares on the same non-grazing samples with the fitted surface term
subtracted, ``Rd = sum D (fr_cos - s) / sum D^2`` with
``D = Ft(cos_i) Ft(cos_o) cos_i / pi`` and ``s = Fr fs cos_i`` the fitted
surface term (samples where ``s`` exceeds ``max_surface`` times the diffuse
term are left out: there a small error of the fitted lobe would dominate).
:func:`faceskin.fit.pipeline.fit_capture` does this between the full-basis
fit and the NMF refit (``FitOptions.refine_albedo``), with the normals
refined in the same pass (:func:`faceskin.fit.normals.refine_normals`,
``FitOptions.refine_normals``) as the albedo's normals (measured:
``docs/experiments.md``, "The fit").

Interface reflection (PAPER.md §4)
----------------------------------
The surface-BRDF fit (:mod:`faceskin.fit.specular`) receives, per sample,

    R_cos = fr_cos - (Rd / pi) Ft(eta, cos_i) Ft(eta, cos_o) cos_i       (per channel)

-- the observed interface reflection ``Fr(eta, cos_i) f_s cos_i`` in the
units of the lumitexels (normalised by ``I / d^2``, the cosine *not* divided
out, to be matched by ``cos(theta_l) M_j(wi, wo)``: call
:func:`faceskin.fit.specular.fit_lumitexels` with ``cosine_in_data=True``
and ``eta`` for the ``Fr`` factor; :meth:`InterfaceReflection.padded` gives
its ``(P, n)`` layout). The surface term is
white, so the specular fitter gets one monochrome value, by default the mean
over RGB (``reduce="mean"``; ``"min"`` and the single channels are
options), together with the directions in the local frame of the
fine-scale normal. Negative values (noise, the samples below the stable
minimum) are kept: clipping them would bias the NNLS fit upwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from faceskin._parallel import parallel_for
from faceskin.errors import InputError
from faceskin.io.lumitexel_store import LumitexelStore
from faceskin.model.checks import options_with
from faceskin.model import angular, bssrdf
from faceskin.model.fresnel import ETA_SKIN, fr_dielectric_scalar, fresnel_transmittance
from faceskin.model.lumitexel import LumitexelTile
from faceskin.model.skin import local_frame

__all__ = [
    "DISCARD",
    "MIN_COS",
    "AlbedoOptions",
    "AlbedoResult",
    "InterfaceReflection",
    "albedo_from_tile",
    "diffuse_factor",
    "estimate_albedo",
    "interface_reflection",
    "model_units",
    "paper_units",
    "refine_albedo",
]

DISCARD = 0.05
"""Default of ``discard``: the lowest 5 % of a lumitexel's ratios are dropped (module docstring)."""
MIN_COS = 0.5
"""Default grazing threshold on ``cos_i`` and ``cos_o``."""
_REDUCE = ("mean", "min", "red", "green", "blue")


@dataclass(eq=False)
class AlbedoResult:
    """Diffuse albedo of every surfel.

    Attributes
    ----------
    rd : (N, 3) float64
        Total diffuse reflectance per RGB channel; NaN where fewer than
        ``min_samples`` samples pass the grazing test.
    n_used : (N,) int64
        Samples that passed the grazing test.
    normal : (N, 3) float64
        The normals the cosines were taken against.
    discard, min_cos, eta : the options used
    """

    rd: np.ndarray
    n_used: np.ndarray
    normal: np.ndarray
    discard: float
    min_cos: float
    eta: float

    @property
    def valid(self) -> np.ndarray:
        """(N,) bool: an estimate exists."""
        return np.isfinite(self.rd).all(axis=1)


@dataclass(frozen=True)
class AlbedoOptions:
    """The options of the stable-minimum albedo estimate, checked on construction.

    Attributes
    ----------
    eta : float
        Relative index of refraction (``ETA_SKIN`` = 1.3).
    discard : int or float
        Integer ``k``: drop the ``k`` smallest ratios; float in [0, 1): drop
        that fraction of them (``floor(discard * n_used)``). Default
        ``DISCARD`` = 0.05 (module docstring).
    min_cos : float
        Grazing threshold on ``cos_i`` and ``cos_o`` (``MIN_COS`` = 0.5).
    min_samples : int
        Fewer usable samples than this: NaN (4).
    """

    eta: float = ETA_SKIN
    discard: float | int = DISCARD
    min_cos: float = MIN_COS
    min_samples: int = 4

    def __post_init__(self):
        discard = self.discard
        if isinstance(discard, bool) or not isinstance(discard, (int, float, np.integer, np.floating)):
            raise InputError(f"discard must be an integer k >= 0 or a fraction in [0, 1), got {discard!r}")
        if isinstance(discard, (int, np.integer)):
            if discard < 0:
                raise InputError(f"discard (the k smallest samples) must be >= 0, got {discard}")
            discard = int(discard)
        elif not 0.0 <= float(discard) < 1.0:
            raise InputError(f"a fractional discard must lie in [0, 1), got {float(discard)}")
        else:
            discard = float(discard)
        min_cos = float(self.min_cos)
        if not 0.0 <= min_cos < 1.0:
            raise InputError(f"min_cos must lie in [0, 1), got {min_cos}")
        m = self.min_samples
        if isinstance(m, bool) or int(m) != m or int(m) < 1:
            raise InputError(f"min_samples must be an integer >= 1, got {m!r}")
        eta = float(self.eta)
        if not (np.isfinite(eta) and eta > 0):
            raise InputError(f"eta must be finite and > 0, got {eta}")
        for name, value in (("discard", discard), ("min_cos", min_cos), ("min_samples", int(m)), ("eta", eta)):
            object.__setattr__(self, name, value)

    @property
    def discard_k_frac(self) -> tuple[int, float]:
        """The kernel's ``(k, frac)``: one of them is -1 (unused)."""
        if isinstance(self.discard, int):
            return self.discard, -1.0
        return -1, self.discard


def _normals_for(store_normals: np.ndarray, normals, n: int) -> np.ndarray:
    if normals is None:
        return np.ascontiguousarray(store_normals, dtype=np.float64)
    nn = getattr(normals, "normal", normals)  # a NormalResult or an array
    nn = np.asarray(nn, dtype=np.float64)
    if nn.shape != (n, 3) or not np.isfinite(nn).all():
        raise InputError(f"normals must be a finite ({n}, 3) array (or a NormalResult), got shape {nn.shape}")
    length = np.linalg.norm(nn, axis=1, keepdims=True)
    if not (length > 0).all():
        raise InputError("normals must be non-zero")
    return np.ascontiguousarray(nn / length)


def estimate_albedo(store: LumitexelStore, options: AlbedoOptions | None = None, /, *, normals=None,
                    **overrides) -> AlbedoResult:
    """Diffuse albedo ``Rd`` of every surfel: a stable minimum over its lumitexel (PAPER.md §3).

    Parameters
    ----------
    store : LumitexelStore
    options : AlbedoOptions, optional
        Default ``AlbedoOptions()``.
    normals : (N, 3) ndarray or NormalResult, optional, keyword-only
        Fine-scale normals (:func:`faceskin.fit.normals.estimate_normals`);
        default: the scan's smooth normals.
    **overrides
        Fields of :class:`AlbedoOptions` to change, e.g. ``discard=0``.

    Returns
    -------
    AlbedoResult
    """
    if not isinstance(store, LumitexelStore):
        raise InputError(f"estimate_albedo needs a LumitexelStore, got {type(store).__name__}")
    opts = options_with(AlbedoOptions, options, overrides)
    nrm = _normals_for(store.surfels.normal, normals, store.n_surfels)
    rd = np.full((store.n_surfels, 3), np.nan)
    n_used = np.zeros(store.n_surfels, np.int64)
    for tile in store.tiles():
        s = slice(tile.start, tile.stop)
        rd[s], n_used[s] = _albedo_tile(tile, nrm[s], opts)
    return AlbedoResult(rd=rd, n_used=n_used, normal=nrm, discard=opts.discard, min_cos=opts.min_cos, eta=opts.eta)


def albedo_from_tile(tile: LumitexelTile, options: AlbedoOptions | None = None, /, *, normals=None,
                     **overrides) -> AlbedoResult:
    """:func:`estimate_albedo` of one tile (``normals``: ``(n, 3)`` for the tile's surfels)."""
    if not isinstance(tile, LumitexelTile):
        raise InputError(f"albedo_from_tile needs a LumitexelTile, got {type(tile).__name__}")
    opts = options_with(AlbedoOptions, options, overrides)
    nrm = _normals_for(tile.normal, normals, tile.n_surfels)
    rd, n_used = _albedo_tile(tile, nrm, opts)
    return AlbedoResult(rd=rd, n_used=n_used, normal=nrm, discard=opts.discard, min_cos=opts.min_cos, eta=opts.eta)


def _albedo_tile(tile, nrm, opts: AlbedoOptions):
    k, frac = opts.discard_k_frac
    rd = np.full((tile.n_surfels, 3), np.nan)
    n_used = np.zeros(tile.n_surfels, np.int64)
    _stable_min_kernel(np.asarray(tile.offsets, np.int64), np.asarray(tile.fr_cos, np.float64),
                       np.ascontiguousarray(tile.wi), np.ascontiguousarray(tile.wo), nrm, opts.eta, opts.min_cos, k,
                       frac, opts.min_samples, rd, n_used)
    return rd, n_used


@numba.njit(cache=True)
def _stable_min_kernel(offsets, fr_cos, wi, wo, nrm, eta, min_cos, k, frac, min_samples, rd, n_used):  # pragma: no cover
    """Per surfel and channel: the (k+1)-th smallest of pi fr / (Ft_i Ft_o) over non-grazing samples (§6)."""
    for j in range(offsets.shape[0] - 1):
        lo, hi = offsets[j], offsets[j + 1]
        vals = np.empty((hi - lo, 3))
        m = 0
        for q in range(lo, hi):
            ci = wi[q, 0] * nrm[j, 0] + wi[q, 1] * nrm[j, 1] + wi[q, 2] * nrm[j, 2]
            co = wo[q, 0] * nrm[j, 0] + wo[q, 1] * nrm[j, 1] + wo[q, 2] * nrm[j, 2]
            if ci <= min_cos or co <= min_cos:
                continue
            # fr = fr_cos / cos_i; Rd <= pi fr / (Ft(eta, cos_i) Ft(eta, cos_o))  (PAPER.md §3)
            scale = np.pi / (ci * (1.0 - fr_dielectric_scalar(ci, eta)) * (1.0 - fr_dielectric_scalar(co, eta)))
            for c in range(3):
                vals[m, c] = fr_cos[q, c] * scale
            m += 1
        n_used[j] = m
        if m < min_samples or m == 0:
            continue
        kk = k if k >= 0 else int(np.floor(frac * m))
        kk = min(kk, m - 1)
        for c in range(3):
            col = np.sort(vals[:m, c])
            rd[j, c] = col[kk]


# ----------------------------------------------------------------------------
# interface reflection for the surface-BRDF fit
# ----------------------------------------------------------------------------
@dataclass(eq=False)
class InterfaceReflection:
    """Per-sample interface reflection of one tile, the data of the surface-BRDF fit (PAPER.md §4).

    Attributes
    ----------
    r_cos : (M,) float64
        Monochrome ``R_cos = fr_cos - (Rd / pi) Ft Ft cos_i``, reduced over RGB
        by ``reduce`` (module docstring); same units as the lumitexels.
    r_cos_rgb : (M, 3) float64
        The same per channel.
    wi_local, wo_local : (M, 3) float64
        Directions in the frame ``(t, s, n)`` of the fine-scale normal
        (:func:`faceskin.model.skin.local_frame`), ready for
        :func:`faceskin.model.halfdiff.merl_index`.
    cos_i : (M,) float64
        ``n . wi`` (the cosine the basis is multiplied by).
    valid : (M,) bool
        ``cos_i > 0``, ``cos_o > 0`` against the fine normal and the surfel has an albedo.
    sample_surfel : (M,) int64
        Local surfel index of each sample.
    offsets : (n + 1,) int64
        The tile's CSR offsets (samples of surfel ``j``: ``offsets[j]:offsets[j + 1]``).
    reduce : str
    """

    r_cos: np.ndarray
    r_cos_rgb: np.ndarray
    wi_local: np.ndarray
    wo_local: np.ndarray
    cos_i: np.ndarray
    valid: np.ndarray
    sample_surfel: np.ndarray
    offsets: np.ndarray
    reduce: str

    def padded(self, n_max: int | None = None) -> dict[str, np.ndarray]:
        """The samples as padded ``(P, n)`` arrays, the layout of :func:`faceskin.fit.specular.fit_lumitexels`.

        Parameters
        ----------
        n_max : int, optional
            Samples per lumitexel (default the largest lumitexel); longer ones are cut.

        Returns
        -------
        dict with ``wi_local``, ``wo_local`` (P, n, 3), ``reflectance`` (P, n)
        (``r_cos``: pass ``cosine_in_data=True``) and ``valid`` (P, n);
        padding has ``valid`` False, ``reflectance`` 0 and directions ``(0, 0, 1)``.
        """
        counts = np.diff(self.offsets)
        n = int(counts.max(initial=0)) if n_max is None else int(n_max)
        p = counts.size
        wi = np.zeros((p, n, 3))
        wo = np.zeros((p, n, 3))
        wi[..., 2] = wo[..., 2] = 1.0
        refl = np.zeros((p, n))
        valid = np.zeros((p, n), bool)
        rank = np.arange(self.r_cos.size) - self.offsets[self.sample_surfel]
        keep = rank < n
        j, k = self.sample_surfel[keep], rank[keep]
        wi[j, k], wo[j, k] = self.wi_local[keep], self.wo_local[keep]
        refl[j, k], valid[j, k] = self.r_cos[keep], self.valid[keep]
        return {"wi_local": wi, "wo_local": wo, "reflectance": refl, "valid": valid}


def interface_reflection(
    tile: LumitexelTile,
    albedo: AlbedoResult,
    *,
    reduce: str = "mean",
    diffuse_factor=None,
) -> InterfaceReflection:
    """The interface reflection ``R_i`` of every sample of a tile (PAPER.md §4).

    Parameters
    ----------
    tile : LumitexelTile
    albedo : AlbedoResult
        Of the whole store (:func:`estimate_albedo`) or of this tile
        (:func:`albedo_from_tile`); its normals define the local frames.
    reduce : {"mean", "min", "red", "green", "blue"}, keyword-only
        How the RGB residual becomes the monochrome value (default the mean:
        the surface term is white, the mean has the lowest noise).
    diffuse_factor : (M, 3) array_like, optional, keyword-only
        Per sample and channel, the model's directional weighting over the
        paper's ``Ft Ft / pi`` (:func:`diffuse_factor`); default 1.

    Returns
    -------
    InterfaceReflection
    """
    if not isinstance(tile, LumitexelTile):
        raise InputError(f"interface_reflection needs a LumitexelTile, got {type(tile).__name__}")
    if not isinstance(albedo, AlbedoResult):
        raise InputError(f"albedo must be an AlbedoResult, got {type(albedo).__name__}")
    if reduce not in _REDUCE:
        raise InputError(f"reduce must be one of {_REDUCE}, got {reduce!r}")
    n_all = albedo.rd.shape[0]
    if n_all == tile.n_surfels:
        sl = slice(0, n_all)
    elif tile.stop <= n_all:
        sl = slice(tile.start, tile.stop)
    else:
        raise InputError(f"albedo has {n_all} surfels; the tile covers {tile.start}:{tile.stop}")
    rd = np.ascontiguousarray(albedo.rd[sl], dtype=np.float64)
    t, s, n = (np.ascontiguousarray(v) for v in local_frame(albedo.normal[sl]))
    m = tile.n_total
    g = _check_factor(diffuse_factor, m)
    wi_l, wo_l, r_rgb = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3))
    r, valid = np.empty(m), np.empty(m, dtype=np.bool_)
    if m:
        parallel_for(_interface_kernel, tile.n_surfels,
                     (np.ascontiguousarray(tile.offsets, dtype=np.int64), np.ascontiguousarray(tile.wi),
                      np.ascontiguousarray(tile.wo), t, s, n, np.ascontiguousarray(tile.fr_cos), rd, g,
                      float(albedo.eta), _REDUCE.index(reduce), wi_l, wo_l, r_rgb, r, valid), None, min_items=256)
    ci = wi_l[:, 2]
    js = tile.sample_surfel
    return InterfaceReflection(r_cos=r, r_cos_rgb=r_rgb, wi_local=wi_l, wo_local=wo_l, cos_i=ci, valid=valid,
                               sample_surfel=js, offsets=np.asarray(tile.offsets, np.int64), reduce=reduce)


@numba.njit(cache=True, nogil=True)
def _interface_kernel(offsets, wi, wo, t, s, n, fr_cos, rd, g, eta, reduce, wi_l, wo_l, r_rgb, r, valid, start, stop):  # pragma: no cover
    """Local directions, ``R_cos = fr_cos - g (Rd / pi) Ft Ft cos_i`` and its reduction, surfels ``start:stop``.

    ``reduce``: index into ``_REDUCE`` ("mean", "min", "red", "green", "blue").
    """
    for j in range(start, stop):
        has_rd = np.isfinite(rd[j, 0]) and np.isfinite(rd[j, 1]) and np.isfinite(rd[j, 2])
        for q in range(offsets[j], offsets[j + 1]):
            for d, out in ((wi, wi_l), (wo, wo_l)):
                x, y, z = d[q, 0], d[q, 1], d[q, 2]
                out[q, 0] = x * t[j, 0] + y * t[j, 1] + z * t[j, 2]
                out[q, 1] = x * s[j, 0] + y * s[j, 1] + z * s[j, 2]
                out[q, 2] = x * n[j, 0] + y * n[j, 1] + z * n[j, 2]
            ci, co = wi_l[q, 2], wo_l[q, 2]
            ft = (1.0 - fr_dielectric_scalar(ci, eta)) * (1.0 - fr_dielectric_scalar(co, eta))
            w = ft * max(ci, 0.0)
            for k in range(3):
                r_rgb[q, k] = fr_cos[q, k] - rd[j, k] / np.pi * w * g[q, k]
            valid[q] = ci > 0.0 and co > 0.0 and has_rd
            if reduce == 0:
                r[q] = (r_rgb[q, 0] + r_rgb[q, 1] + r_rgb[q, 2]) / 3.0
            elif reduce == 1:
                r[q] = min(r_rgb[q, 0], min(r_rgb[q, 1], r_rgb[q, 2]))
            else:
                r[q] = r_rgb[q, reduce - 2]


def refine_albedo(
    tile: LumitexelTile,
    albedo: AlbedoResult,
    surface_cos,
    *,
    min_cos: float | None = None,
    max_surface: float = 0.5,
    min_samples: int = 4,
    diffuse_factor=None,
) -> np.ndarray:
    """Least-squares ``Rd`` of a tile's surfels with a fitted surface term removed (module docstring).

    Parameters
    ----------
    tile : LumitexelTile
    albedo : AlbedoResult
        The current estimate (of the whole store or of this tile); its
        normals define the cosines, its ``rd`` the starting point.
    surface_cos : (M,) array_like
        The fitted surface term ``Fr(eta, cos_i) fs(wi, wo) cos_i`` of every
        sample of the tile (the units of ``tile.fr_cos``).
    min_cos : float, optional, keyword-only
        Grazing threshold on both cosines (default: the albedo's own).
    max_surface : float, keyword-only
        Samples whose surface term exceeds this fraction of the current
        diffuse term are left out (0.5).
    min_samples : int, keyword-only
        Surfels with fewer usable samples keep their current ``rd`` (4).
    diffuse_factor : (M, 3) array_like, optional, keyword-only
        As in :func:`interface_reflection`: the ``Rd`` returned is then the
        model's under its own weighting.

    Returns
    -------
    (n, 3) float64 ndarray
        Refined ``Rd`` of the tile's surfels (NaN where the input was NaN).
    """
    if not isinstance(tile, LumitexelTile):
        raise InputError(f"refine_albedo needs a LumitexelTile, got {type(tile).__name__}")
    if not isinstance(albedo, AlbedoResult):
        raise InputError(f"albedo must be an AlbedoResult, got {type(albedo).__name__}")
    s_cos = np.asarray(surface_cos, dtype=np.float64)
    if s_cos.shape != (tile.fr_cos.shape[0],):
        raise InputError(f"surface_cos must have shape ({tile.fr_cos.shape[0]},), got {s_cos.shape}")
    if not np.isfinite(s_cos).all():
        raise InputError("surface_cos contains NaN or Inf")
    min_cos = albedo.min_cos if min_cos is None else float(min_cos)
    if not (0.0 <= min_cos < 1.0) or not (max_surface > 0):
        raise InputError(f"need 0 <= min_cos < 1 and max_surface > 0, got {min_cos}, {max_surface}")
    n_all = albedo.rd.shape[0]
    sl = slice(0, n_all) if n_all == tile.n_surfels else slice(tile.start, tile.stop)
    rd0, nrm = albedo.rd[sl], albedo.normal[sl]
    js = tile.sample_surfel
    ci = np.einsum("ij,ij->i", tile.wi, nrm[js])
    co = np.einsum("ij,ij->i", tile.wo, nrm[js])
    # D = Ft(cos_i) Ft(cos_o) cos_i / pi: the diffuse term per unit Rd (PAPER.md §3)
    d = fresnel_transmittance(np.clip(ci, 0, 1), albedo.eta) * fresnel_transmittance(np.clip(co, 0, 1), albedo.eta) \
        * np.clip(ci, 0, None) / np.pi
    g = _check_factor(diffuse_factor, tile.fr_cos.shape[0])
    diffuse_now = d * np.mean(rd0[js] * g, axis=1)
    use = (ci > min_cos) & (co > min_cos) & np.isfinite(diffuse_now) & (s_cos <= max_surface * diffuse_now)
    n = tile.n_surfels
    count = np.bincount(js, weights=use.astype(np.float64), minlength=n)
    fr = np.asarray(tile.fr_cos, dtype=np.float64)
    out = rd0.copy()
    good = (count >= min_samples) & np.isfinite(rd0).all(axis=1)
    for ch in range(3):
        dc = d * g[:, ch]
        w = np.where(use, dc, 0.0)
        den = np.bincount(js, weights=w * dc, minlength=n)
        num = np.bincount(js, weights=np.where(use, w * (fr[:, ch] - s_cos), 0.0), minlength=n)
        ok = good & (den > 0)
        out[ok, ch] = np.maximum(num[ok] / den[ok], 0.0)
    return out


def _check_factor(diffuse_factor, m: int) -> np.ndarray:
    if diffuse_factor is None:
        return np.ones((m, 3))
    g = np.ascontiguousarray(diffuse_factor, dtype=np.float64)
    if g.shape != (m, 3) or not (np.isfinite(g).all() and (g >= 0).all()):
        raise InputError(f"diffuse_factor must be finite, non-negative, of shape ({m}, 3), got {g.shape}")
    return g


def diffuse_factor(tile: LumitexelTile, albedo: AlbedoResult, subsurface: str, weighting: str) -> np.ndarray | None:
    """``W / W_paper`` of every sample of a tile (M, 3): the model's weighting over ``Ft Ft / pi``.

    ``albedo.rd`` in the model's units (its ``Rd``); None for the paper's
    weighting (a factor of 1). The ``"angular"`` weighting's incidence gain
    and exit shape are taken at each surfel's ``alpha'`` under ``subsurface``
    (:func:`faceskin.model.bssrdf.directional_weight`).
    """
    if weighting == "paper":
        return None
    eta = albedo.eta
    scale = bssrdf.weighting_scale(eta, weighting)
    m = tile.fr_cos.shape[0]
    if weighting != "angular":
        return np.full((m, 3), scale)
    n_all = albedo.rd.shape[0]
    sl = slice(0, n_all) if n_all == tile.n_surfels else slice(tile.start, tile.stop)
    rd, nrm = albedo.rd[sl], albedo.normal[sl]
    finite = np.isfinite(rd).all(axis=1)
    alpha = np.full(rd.shape, 0.9)
    alpha[finite] = bssrdf.get(subsurface).reduced_albedo_clipped(rd[finite], eta)
    js = tile.sample_surfel
    ci = np.einsum("ij,ij->i", tile.wi, nrm[js])
    co = np.einsum("ij,ij->i", tile.wo, nrm[js])
    return scale * angular.sample_factors(alpha, js, ci, co, eta)


def model_units(rd, subsurface: str, weighting: str, eta: float = ETA_SKIN) -> np.ndarray:
    """The ``Rd`` of a model with ``weighting`` from an estimate under the paper's (the albedo estimates' units).

    The estimates see ``W Rd`` with the paper's ``W = Ft Ft / pi``: under the
    normalised weighting the same light is ``(1 - F_dr,ext)`` times the
    ``Rd``; under the angular one also the incidence gain's hemispherical
    mean, to first order (:func:`faceskin.model.bssrdf.angular_albedo`).
    Non-finite rows stay so. The inverse of :func:`paper_units`.
    """
    out = np.array(rd, dtype=np.float64) / bssrdf.weighting_scale(eta, weighting)
    if weighting == "angular":
        finite = np.isfinite(out).all(axis=-1)
        out[finite] = bssrdf.angular_albedo(out[finite], subsurface, eta)
    return out


def paper_units(rd, subsurface: str, weighting: str, eta: float = ETA_SKIN) -> np.ndarray:
    """A model's ``Rd`` as the paper's weighting sees the same light (the inverse of :func:`model_units`)."""
    out = np.array(rd, dtype=np.float64) * bssrdf.weighting_scale(eta, weighting)
    if weighting == "angular":
        finite = np.isfinite(out).all(axis=-1)
        alpha = bssrdf.get(subsurface).reduced_albedo_clipped(np.asarray(rd, dtype=np.float64)[finite], eta)
        out[finite] *= angular.mean_incidence_gain(alpha, eta)
    return out
