"""Ground-truth texture maps of a synthetic subject.

Given a uv-mapped face mesh, its landmarks and the subject's
:class:`~faceskin.synth.traits.Traits`, :func:`ground_truth_maps` bakes every
map of a :class:`~faceskin.model.skin.SkinModel` (PAPER.md §1):

* **albedo** ``Rd`` (RGB): the two-chromophore model of
  :mod:`faceskin.synth.chromophores` applied to melanin and haemoglobin maps
  that vary by region (redder cheeks, nose and lips; darker eyelids; less
  melanin in the lips) and by smooth 3D value noise, plus local features:
  pores (denser on the nose and cheeks), freckles (clustered on the cheeks
  and nose, more for light skin), moles, and for men beard follicles and the
  beard shadow; condition effects (hot: flushed; cold: pale and bluish;
  makeup / powder: an even, lighter cover with less detail).
* **translucency** ``1/sigma_tr`` (RGB, mm): per subject, ``sigma_tr`` at
  the cheek, the forehead and the neck (below the chin) are drawn from the
  statistics of PAPER.md Table 2 and interpolated over the face.
* **normal** (object space): the mesh's interpolated normal, bump-mapped
  (Blinn 1978) by a height field of pores, forehead lines, crow's feet and
  nasolabial folds scaled by age.
* **coefficients** over a :class:`~faceskin.model.brdf.BRDFBasis`: an oil
  layer of microfacet lobes (:func:`lobe_weights`) whose strength and
  roughness vary by region (forehead and nose oilier than the cheeks) and by
  condition, plus a little sheen (fine facial hair).

Every map is evaluated per texel at the texel's 3D position
(:func:`faceskin.geometry.surfels.surfels_from_texture`); region masks are
smooth functions of 3D distances to the landmarks (:func:`region_masks`);
texels outside the uv chart are filled by push-pull
(:func:`faceskin.geometry.pushpull.fill_holes`), so every map is finite
everywhere. Stochastic detail is drawn on the *surface* (area-weighted
triangles, 3D value noise), so a seed gives the same subject at every map
size: only the sampling of the maps changes.

References
----------
.. [1] J. F. Blinn, "Simulation of wrinkled surfaces", SIGGRAPH 1978.
.. [2] K. Perlin, "An image synthesizer", SIGGRAPH 1985 (lattice noise).
.. [3] T. Weyrich et al., "Analysis of human faces using a measurement-based
   skin reflectance model", SIGGRAPH 2006, Table 2 (PAPER.md §7).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numba
import numpy as np
from scipy.ndimage import gaussian_filter
from scipy.stats import truncnorm

from faceskin.errors import InputError
from faceskin.geometry.pushpull import fill_holes
from faceskin.geometry.surfels import surfels_from_texture
from faceskin.geometry.topology import check_mesh
from faceskin.model.brdf import BRDFBasis
from faceskin.model.color import srgb_decode
from faceskin.model.mesh import TriMesh
from faceskin.synth.chromophores import (
    HAEMOGLOBIN_MAX,
    MELANIN_MAX,
    ChromophoreParams,
    albedo_rgb,
    fit_chromophores,
)
from faceskin.synth.face import FaceLandmarks
from faceskin.synth.traits import AppearanceParams, Traits, appearance_parameters

__all__ = [
    "REGIONS",
    "SIGMA_TR_TABLE2",
    "GroundTruthMaps",
    "LobeInfo",
    "SurfaceParams",
    "ground_truth_maps",
    "lobe_weights",
    "parse_lobes",
    "region_masks",
    "sample_sigma_tr",
    "srgb_to_linear",
    "value_noise",
]

REGIONS = ("forehead", "nose", "cheeks", "lips", "chin", "eyes", "neck", "beard")
"""Names of the smooth region masks (:func:`region_masks`)."""

SIGMA_TR_TABLE2 = {
    "mean": {"cheek": (0.5572, 0.9751, 1.5494), "forehead": (0.5443, 0.9831, 1.5499),
             "neck": (0.6911, 1.2488, 1.9159)},
    "var": {"cheek": (0.1727, 0.2089, 0.1881), "forehead": (0.0756, 0.1696, 0.2607),
            "neck": (0.2351, 0.3686, 0.4230)},
    "min": (0.3558, 0.7932, 1.5173),
    "max": (0.9171, 1.5682, 1.6569),
}
"""``sigma_tr`` (mm^-1, RGB) over dataset B, Weyrich et al. 2006 Table 2 (PAPER.md §7)."""

_MICROFACET = ("ggx", "beckmann", "ward", "gtr1")
_SHEEN = ("charlie", "velvet")
_DIFFUSE = ("lambert", "lambert_ft")
_NAME_PATTERNS = (
    (re.compile(r"^(?P<family>ggx|beckmann|ward|gtr1)_a(?P<alpha>\d+(?:\.\d+)?)_eta(?P<eta>\d+(?:\.\d+)?)$"), "microfacet"),
    (re.compile(r"^(?P<family>charlie)_a(?P<alpha>\d+(?:\.\d+)?)$"), "sheen"),
    (re.compile(r"^(?P<family>velvet)_s(?P<alpha>\d+(?:\.\d+)?)(?:_eta(?P<eta>\d+(?:\.\d+)?))?$"), "sheen"),
    (re.compile(r"^(?P<family>lambert)$"), "diffuse"),
    (re.compile(r"^(?P<family>lambert_ft)(?:_eta(?P<eta>\d+(?:\.\d+)?))?$"), "diffuse"),
)


# ----------------------------------------------------------------------------
# results
# ----------------------------------------------------------------------------
@dataclass(eq=False)
class SurfaceParams:
    """Oil-layer parameters of the surface BRDF (per texel or per point).

    Attributes
    ----------
    roughness : (...) ndarray
        Microfacet roughness ``alpha`` (GGX convention).
    weight : (...) ndarray
        Specular weight: the lobe is ``weight x`` a microfacet BRDF with
        Fresnel reflectance ``f0`` at normal incidence, so its directional
        albedo at normal incidence is about ``weight f0``.
    sheen : (...) ndarray
        Weight of the sheen lobe (fine facial hair).
    f0 : float
        Normal-incidence Fresnel reflectance of the oil layer.
    """

    roughness: np.ndarray
    weight: np.ndarray
    sheen: np.ndarray
    f0: float


@dataclass(eq=False)
class GroundTruthMaps:
    """The ground-truth maps of one subject and the intermediate maps they came from.

    Attributes
    ----------
    albedo : (H, W, 3) float32, ``Rd`` in [1e-4, 0.95]
    translucency : (H, W, 3) float32, ``1/sigma_tr`` in mm
    normal : (H, W, 3) float32, unit object-space normals
    coeffs : (H, W, K) float32, non-negative, in the basis' space
    melanin, haemoglobin : (H, W) float32
        Chromophore volume fractions (after freckles and moles).
    height : (H, W) float32, mm
        Fine-detail height field the normal map was bumped with.
    follicle_density : (H, W) float32, mm^-2
        Expected beard-follicle density (0 for women).
    surface : SurfaceParams
        (H, W) roughness, specular weight and sheen maps.
    regions : dict of str -> (H, W) float32 in [0, 1]
        The region masks of :data:`REGIONS`.
    valid : (H, W) bool
        Texels covered by the uv chart (the others are filled by push-pull).
    sigma_tr_sites : dict of str -> (3,) float64, mm^-1
        The subject's ``sigma_tr`` at "cheek", "forehead" and "neck".
    features : dict of str -> int
        Numbers of pores, freckles, moles and follicles drawn.
    appearance : AppearanceParams
    """

    albedo: np.ndarray
    translucency: np.ndarray
    normal: np.ndarray
    coeffs: np.ndarray
    melanin: np.ndarray
    haemoglobin: np.ndarray
    height: np.ndarray
    follicle_density: np.ndarray
    surface: SurfaceParams
    regions: dict
    valid: np.ndarray
    sigma_tr_sites: dict
    features: dict
    appearance: AppearanceParams


@dataclass(frozen=True)
class LobeInfo:
    """What a basis BRDF is, parsed from its name or the basis metadata.

    Attributes
    ----------
    index : int
        Column in the basis.
    kind : {"microfacet", "sheen", "diffuse", "other"}
    family : str
    alpha : float
        Roughness parameter (NaN when the family has none).
    eta : float
        Index of refraction of its Fresnel term (NaN when none).
    """

    index: int
    kind: str
    family: str
    alpha: float
    eta: float

    @property
    def f0(self) -> float:
        """Normal-incidence Fresnel reflectance ``((eta - 1) / (eta + 1))^2`` (NaN without eta)."""
        return ((self.eta - 1.0) / (self.eta + 1.0)) ** 2


# ----------------------------------------------------------------------------
# basis lobes
# ----------------------------------------------------------------------------
def parse_lobes(basis: BRDFBasis) -> list[LobeInfo]:
    """Classify every BRDF of a basis from ``metadata["lobes"]`` or, failing that, its name.

    Understood: the default library's records (``family`` and ``params``)
    and names like ``ggx_a0.10_eta1.40`` (also ``beckmann``, ``ward``, ``gtr1``),
    ``charlie_a0.35``, ``velvet_s0.25_eta1.40``, ``lambert``,
    ``lambert_ft_eta1.40``. Anything else is ``kind="other"``.
    """
    if not isinstance(basis, BRDFBasis):
        raise InputError(f"basis must be a BRDFBasis, got {type(basis).__name__}")
    records = {}
    meta = basis.metadata.get("lobes") if isinstance(basis.metadata, dict) else None
    if isinstance(meta, list):
        for rec in meta:
            if isinstance(rec, dict) and "name" in rec:
                records[rec["name"]] = rec
    out = []
    for i, name in enumerate(basis.names):
        rec = records.get(name)
        info = _from_record(i, rec) if rec is not None else None
        out.append(info if info is not None else _from_name(i, name))
    return out


def _from_record(i: int, rec: dict) -> LobeInfo | None:
    family = str(rec.get("family", ""))
    params = [float(p) for p in rec.get("params", [])]
    nan = float("nan")
    if family in _MICROFACET and len(params) >= 2:
        return LobeInfo(i, "microfacet", family, params[0], params[1])
    if family == "charlie" and params:
        return LobeInfo(i, "sheen", family, params[0], nan)
    if family == "velvet" and params:
        return LobeInfo(i, "sheen", family, params[0], params[1] if len(params) > 1 else nan)
    if family in _DIFFUSE:
        return LobeInfo(i, "diffuse", family, nan, params[0] if params else nan)
    return None


def _from_name(i: int, name: str) -> LobeInfo:
    nan = float("nan")
    for pattern, kind in _NAME_PATTERNS:
        m = pattern.match(name)
        if m:
            g = m.groupdict()
            alpha = float(g["alpha"]) if g.get("alpha") else nan
            eta = float(g["eta"]) if g.get("eta") else nan
            return LobeInfo(i, kind, g["family"], alpha, eta)
    return LobeInfo(i, "other", "other", nan, nan)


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
    lobes: list[LobeInfo] | None = None,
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
    ``residual`` to a Lambertian lobe.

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
    family : {"ggx", "beckmann", "ward", "gtr1"}, optional
        Microfacet family to use; default: GGX when the basis has GGX lobes,
        else Beckmann.
    lobes : list of LobeInfo, optional
        :func:`parse_lobes` of the basis, to skip re-parsing in loops.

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
    lobes = parse_lobes(basis) if lobes is None else lobes
    a, f, w, sh, res = np.broadcast_arrays(
        _positive(roughness, "roughness"), _unit(f0, "f0"), _nonneg(weight, "weight"),
        _nonneg(sheen, "sheen"), _nonneg(residual, "residual"))
    micro = [lb for lb in lobes if lb.kind == "microfacet" and np.isfinite(lb.alpha) and lb.alpha > 0]
    if family is None:
        fams = {lb.family for lb in micro}
        family = "ggx" if "ggx" in fams else ("beckmann" if "beckmann" in fams else None)
    micro = [lb for lb in micro if lb.family == family]
    if not micro:
        raise InputError(
            f"basis ({basis.n_basis} BRDFs, e.g. {list(basis.names[:3])}) has no microfacet lobe"
            f"{'' if family is None else ' of family ' + repr(family)}: lobe_weights needs BRDFs named like "
            "'ggx_a0.10_eta1.40' or metadata['lobes'] records with family 'ggx'/'beckmann' and params "
            "(alpha, eta); use faceskin.model.library.default_basis() or add such lobes"
        )
    # one lobe per roughness: where several share an alpha, the one whose Fresnel is nearest the request
    f_req = float(np.mean(f)) if f.size else 0.0278
    by_alpha = {}
    for lb in sorted(micro, key=lambda lb: lb.index):
        fk = lb.f0 if np.isfinite(lb.f0) else 0.0278
        best = by_alpha.get(lb.alpha)
        if best is None or abs(fk - f_req) < abs((best.f0 if np.isfinite(best.f0) else 0.0278) - f_req):
            by_alpha[lb.alpha] = lb
    micro = [by_alpha[a_k] for a_k in sorted(by_alpha)]
    log_a = np.log(np.array([lb.alpha for lb in micro]))
    f0_k = np.array([lb.f0 if np.isfinite(lb.f0) else 0.0278 for lb in micro])
    cube = basis.space == "cube-root"
    out = np.zeros(a.shape + (basis.n_basis,))
    la = np.clip(np.log(a), log_a[0], log_a[-1])
    if len(micro) == 1:
        i0 = np.zeros(a.shape, dtype=np.int64)
        t = np.zeros(a.shape)
    else:
        i0 = np.clip(np.searchsorted(log_a, la, side="right") - 1, 0, len(micro) - 2)
        t = np.clip((la - log_a[i0]) / (log_a[i0 + 1] - log_a[i0]), 0.0, 1.0)
    cols = np.array([lb.index for lb in micro])
    flat = out.reshape(-1, basis.n_basis)
    idx = np.arange(flat.shape[0])
    for k_off, frac in ((0, 1.0 - t), (1, t)):
        k = np.minimum(i0 + k_off, len(micro) - 1).reshape(-1)
        amp = (w * f / f0_k[np.minimum(i0 + k_off, len(micro) - 1)]).reshape(-1)
        c = np.cbrt(amp) * frac.reshape(-1) if cube else amp * frac.reshape(-1)
        np.add.at(flat, (idx, cols[k]), c)
    for amount, kind, what in ((sh, "sheen", "sheen"), (res, "diffuse", "residual")):
        if not np.any(amount > 0):
            continue
        cand = [lb for lb in lobes if lb.kind == kind]
        if not cand:
            raise InputError(f"{what} > 0 was asked but the basis has no {kind} lobe "
                             f"({'charlie_a*/velvet_s*' if kind == 'sheen' else 'lambert'})")
        if kind == "sheen":
            best = min(cand, key=lambda lb: (abs(math.log(lb.alpha / sheen_roughness))
                                             if np.isfinite(lb.alpha) and lb.alpha > 0 else np.inf, lb.index))
        else:
            best = min(cand, key=lambda lb: (lb.family != "lambert", lb.index))
        flat[:, best.index] += (np.cbrt(amount) if cube else amount).reshape(-1)
    return out


# ----------------------------------------------------------------------------
# regions
# ----------------------------------------------------------------------------
def region_masks(points, landmarks: FaceLandmarks) -> dict[str, np.ndarray]:
    """Smooth region weights of face points from their 3D distances to the landmarks.

    Lengths scale with ``k = landmarks.face_height / 98 mm`` (the eye-to-chin
    height of the default procedural face); ``g(d, s) = exp(-(d/s)^2)``,
    ``S(t) = 1 / (1 + exp(-t))``:

    ========  ==================================================================
    forehead  ``S((y - y_eye - 14k) / 4k) exp(-(x - x_mid)^2 / (2 (45k)^2))``
    nose      ``g(d_seg, 11k)``, ``d_seg`` the 3D distance to the segment from the
              nose tip to the nasion estimate ``(x_mid, y_eye - 4k, z_tip - 22k)``
    cheeks    ``max_side g(|p - cheek|, 24k)``
    lips      ``exp(-q^2)``, ``q`` the ellipsoidal distance to the mouth centre with
              semi-axes (half mouth width + 4k, 10k, 15k)
    chin      ``g(|p - chin|, 16k)``
    eyes      ``max_side g(|p - eye|, 13k)``
    neck      ``S((y_menton - y) / 5k)``, ``y_menton = y_below_chin + 8k``
    beard     ``S((y_top(x) - y) / 4k) S((y - y_menton + 45k) / 4k) (1 - lips) (1 - nose)``
              with ``dx = |x - x_mid|``, ``y_top = y_tip - 14k - 20k clip((dx - 18k) / 14k, 0, 1)
              + 1.2 max(dx - 50k, 0)`` (moustache, down to the mouth on the cheeks, up
              the sideburns); the beard *geometry* -- the traits decide whether it grows
    ========  ==================================================================

    Parameters
    ----------
    points : (N, 3) array_like, mm
    landmarks : FaceLandmarks

    Returns
    -------
    dict of str -> (N,) float64 in [0, 1], keys :data:`REGIONS`
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not isinstance(landmarks, FaceLandmarks):
        raise InputError(f"landmarks must be a FaceLandmarks, got {type(landmarks).__name__}")
    lm = landmarks
    k = max(lm.face_height, 30.0) / 98.0
    x, y = p[:, 0], p[:, 1]
    eye_y = 0.5 * (lm.eye_left[1] + lm.eye_right[1])
    mid_x = 0.5 * (lm.eye_left[0] + lm.eye_right[0])

    def g(d, s):
        return np.exp(-((d / s) ** 2))

    def sig(t):
        return 0.5 * (1.0 + np.tanh(0.5 * t))  # logistic, overflow-free

    forehead = sig((y - eye_y - 14.0 * k) / (4.0 * k)) * np.exp(-((x - mid_x) ** 2) / (2.0 * (45.0 * k) ** 2))
    tip = lm.nose_tip
    nasion = np.array([mid_x, eye_y - 4.0 * k, tip[2] - 22.0 * k])
    nose = g(_segment_distance(p, tip, nasion), 11.0 * k)
    cheeks = np.maximum(g(np.linalg.norm(p - lm.cheek_left, axis=1), 24.0 * k),
                        g(np.linalg.norm(p - lm.cheek_right, axis=1), 24.0 * k))
    mc = 0.5 * (lm.mouth_left + lm.mouth_right)
    half = 0.5 * float(np.linalg.norm(lm.mouth_left - lm.mouth_right))
    q = (((p - mc) / np.array([half + 4.0 * k, 10.0 * k, 15.0 * k])) ** 2).sum(axis=1)
    lips = np.exp(-(q ** 2))
    chin = g(np.linalg.norm(p - lm.chin, axis=1), 16.0 * k)
    eyes = np.maximum(g(np.linalg.norm(p - lm.eye_left, axis=1), 13.0 * k),
                      g(np.linalg.norm(p - lm.eye_right, axis=1), 13.0 * k))
    y_menton = lm.below_chin[1] + 8.0 * k
    neck = sig((y_menton - y) / (5.0 * k))
    dx = np.abs(x - mid_x)
    y_top = (tip[1] - 14.0 * k - 20.0 * k * np.clip((dx - 18.0 * k) / (14.0 * k), 0.0, 1.0)
             + 1.2 * np.maximum(dx - 50.0 * k, 0.0))
    beard = sig((y_top - y) / (4.0 * k)) * sig((y - y_menton + 45.0 * k) / (4.0 * k)) * (1.0 - lips) * (1.0 - nose)
    return {"forehead": forehead, "nose": nose, "cheeks": cheeks, "lips": lips, "chin": chin,
            "eyes": eyes, "neck": neck, "beard": beard}


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / float(ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


# ----------------------------------------------------------------------------
# translucency
# ----------------------------------------------------------------------------
def sample_sigma_tr(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Draw one subject's ``sigma_tr`` (mm^-1, RGB) at the cheek, forehead and neck.

    Each site and channel is a normal distribution with the mean and variance
    ("var" column, taken as the variance) of PAPER.md Table 2, truncated to
    the table's overall [min, max] of that channel (rejection-free: the
    inverse-CDF of the truncated normal), so every value lies inside the
    reported range.

    Returns
    -------
    dict "cheek", "forehead", "neck" -> (3,) float64
    """
    lo = np.array(SIGMA_TR_TABLE2["min"])
    hi = np.array(SIGMA_TR_TABLE2["max"])
    out = {}
    for site in ("cheek", "forehead", "neck"):
        mean = np.array(SIGMA_TR_TABLE2["mean"][site])
        sd = np.sqrt(np.array(SIGMA_TR_TABLE2["var"][site]))
        a, b = (lo - mean) / sd, (hi - mean) / sd
        u = rng.uniform(size=3)
        out[site] = np.clip(truncnorm.ppf(u, a, b, loc=mean, scale=sd), lo, hi)
    return out


def _translucency(points: np.ndarray, landmarks: FaceLandmarks, sites: dict) -> np.ndarray:
    """``1/sigma_tr`` at points: Shepard interpolation (power 4) of the three sites' ``sigma_tr``.

    Weights ``w_i = 1 / (d_i^2 + (5 mm)^2)^2`` of the 3D distances to the
    cheek (nearer of the two), forehead and below-chin landmarks; a convex
    combination, so the result stays within the sites' range.
    """
    d_cheek = np.minimum(np.linalg.norm(points - landmarks.cheek_left, axis=1),
                         np.linalg.norm(points - landmarks.cheek_right, axis=1))
    d = np.stack([d_cheek, np.linalg.norm(points - landmarks.forehead, axis=1),
                  np.linalg.norm(points - landmarks.below_chin, axis=1)], axis=1)
    w = 1.0 / (d ** 2 + 25.0) ** 2
    w /= w.sum(axis=1, keepdims=True)
    s = np.stack([sites["cheek"], sites["forehead"], sites["neck"]])  # (3 sites, 3 channels)
    return 1.0 / (w @ s)


# ----------------------------------------------------------------------------
# noise and splats
# ----------------------------------------------------------------------------
@numba.njit(cache=True)
def _value_noise_kernel(p, freq, octaves, perm, vals, out):  # pragma: no cover - numba kernel
    """fBm of trilinear lattice value noise (Perlin 1985 lattice, smoothstep weights), octaves halve."""
    for n in range(p.shape[0]):
        total = 0.0
        amp = 1.0
        norm = 0.0
        f = freq
        for o in range(octaves):
            x = p[n, 0] * f + 17.31 * o
            y = p[n, 1] * f + 5.77 * o
            z = p[n, 2] * f + 11.13 * o
            ix = math.floor(x)
            iy = math.floor(y)
            iz = math.floor(z)
            fx = x - ix
            fy = y - iy
            fz = z - iz
            ux = fx * fx * (3.0 - 2.0 * fx)
            uy = fy * fy * (3.0 - 2.0 * fy)
            uz = fz * fz * (3.0 - 2.0 * fz)
            acc = 0.0
            for dx in range(2):
                wx = ux if dx else 1.0 - ux
                for dy in range(2):
                    wy = uy if dy else 1.0 - uy
                    for dz in range(2):
                        wz = uz if dz else 1.0 - uz
                        h = perm[(perm[(perm[(int(ix) + dx) & 255] + int(iy) + dy) & 255] + int(iz) + dz) & 255]
                        acc += wx * wy * wz * vals[h]
            total += amp * acc
            norm += amp
            amp *= 0.5
            f *= 2.0
        out[n] = total / norm


def value_noise(points, rng: np.random.Generator, *, scale_mm: float, octaves: int = 3) -> np.ndarray:
    """Smooth 3D fractal value noise at surface points, roughly in [-1, 1].

    Parameters
    ----------
    points : (N, 3) array_like, mm
    rng : numpy.random.Generator
        Draws the lattice (a permutation and 256 values): one call, one field.
    scale_mm : float
        Feature size of the first octave (lattice spacing, mm).
    octaves : int, optional
        Each octave halves the size and the amplitude.

    Returns
    -------
    (N,) float64 ndarray, zero-mean over the lattice values' distribution
    """
    p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if not (scale_mm > 0):
        raise InputError(f"scale_mm must be > 0, got {scale_mm!r}")
    perm = rng.permutation(256).astype(np.int64)
    vals = rng.uniform(-1.0, 1.0, size=256)
    out = np.empty(p.shape[0])
    _value_noise_kernel(p, 1.0 / float(scale_mm), int(octaves), perm, vals, out)
    return out


@numba.njit(cache=True)
def _splat_kernel(cx, cy, r_px, amp, cap, out):  # pragma: no cover - numba kernel
    """Add Gaussian spots ``exp(-(d/r)^2)`` of amplitude ``amp``, area-conserving.

    Each spot's profile over the texels is normalised to its analytic
    integral ``pi r^2`` (texel units), so spots smaller than a texel add
    their area fraction instead of vanishing or spiking (below 0.35 texel
    the area fraction is spread bilinearly over the four nearest texels);
    with ``cap`` the per-texel value of one spot is capped at ``amp`` (a coverage).
    """
    h, w = out.shape
    for s in range(cx.shape[0]):
        r = r_px[s]
        if r <= 0.0:
            continue
        if r < 0.35:  # much smaller than a texel: its area fraction, bilinearly onto the 4 nearest texels
            c0 = int(math.floor(cx[s]))
            r0 = int(math.floor(cy[s]))
            tx = cx[s] - c0
            ty = cy[s] - r0
            v = math.pi * r * r
            for di in range(2):
                for dj in range(2):
                    i = r0 + di
                    j = c0 + dj
                    if 0 <= i < h and 0 <= j < w:
                        wgt = (ty if di else 1.0 - ty) * (tx if dj else 1.0 - tx)
                        out[i, j] += amp[s] * v * wgt
            continue
        rad = int(math.ceil(3.0 * r)) + 1
        c0 = int(math.floor(cx[s]))
        r0 = int(math.floor(cy[s]))
        total = 0.0
        for i in range(r0 - rad, r0 + rad + 1):
            for j in range(c0 - rad, c0 + rad + 1):
                d2 = ((j - cx[s]) ** 2 + (i - cy[s]) ** 2) / (r * r)
                total += math.exp(-d2)
        if total <= 0.0:
            continue
        norm = math.pi * r * r / total
        for i in range(r0 - rad, r0 + rad + 1):
            if i < 0 or i >= h:
                continue
            for j in range(c0 - rad, c0 + rad + 1):
                if j < 0 or j >= w:
                    continue
                d2 = ((j - cx[s]) ** 2 + (i - cy[s]) ** 2) / (r * r)
                v = math.exp(-d2) * norm
                if cap and v > 1.0:
                    v = 1.0
                out[i, j] += amp[s] * v


def _sample_surface(mesh: TriMesh, tri_density: np.ndarray, rng: np.random.Generator, *,
                    expected: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poisson sample of points on the mesh with density ``tri_density`` (per mm^2, per triangle).

    Returns points (n, 3), uvs (n, 2) and the uv-to-surface scale
    ``sqrt(A_uv / A_3d)`` (uv units per mm) of their triangles.
    """
    area = mesh.face_areas()
    mass = area * tri_density
    total = float(mass.sum()) if expected is None else float(expected)
    n = int(rng.poisson(max(total, 0.0)))
    if n == 0 or mass.sum() <= 0:
        return np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0)
    cdf = np.cumsum(mass)
    f = np.minimum(np.searchsorted(cdf, rng.uniform(0.0, cdf[-1], size=n), side="right"), len(cdf) - 1)
    r1 = np.sqrt(rng.uniform(size=n))
    r2 = rng.uniform(size=n)
    b = np.stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2], axis=1)  # uniform on the triangle
    tri = mesh.faces[f]
    pts = np.einsum("nk,nkd->nd", b, mesh.vertices[tri])
    uvs = np.einsum("nk,nkd->nd", b, mesh.uvs[tri])
    t_uv = mesh.uvs[mesh.faces]
    a_uv = 0.5 * np.abs((t_uv[:, 1, 0] - t_uv[:, 0, 0]) * (t_uv[:, 2, 1] - t_uv[:, 0, 1])
                        - (t_uv[:, 2, 0] - t_uv[:, 0, 0]) * (t_uv[:, 1, 1] - t_uv[:, 0, 1]))
    scale = np.sqrt(a_uv[f] / np.maximum(area[f], 1e-12))
    return pts, uvs, scale


def _splat(size: int, uvs: np.ndarray, scale: np.ndarray, radius_mm: np.ndarray, amp: np.ndarray,
           *, cap: bool) -> np.ndarray:
    out = np.zeros((size, size))
    if uvs.shape[0]:
        cx = np.ascontiguousarray(uvs[:, 0] * size - 0.5)  # texel (row, col) centres at integers
        cy = np.ascontiguousarray(uvs[:, 1] * size - 0.5)
        r_px = np.ascontiguousarray(radius_mm * scale * size)
        _splat_kernel(cx, cy, r_px, np.ascontiguousarray(amp, dtype=np.float64), bool(cap), out)
    return out


# ----------------------------------------------------------------------------
# colour map
# ----------------------------------------------------------------------------
def srgb_to_linear(image) -> np.ndarray:
    """IEC 61966-2-1 sRGB decoding of values in [0, 1] (uint8 input is divided by 255)."""
    x = np.asarray(image)
    x = x.astype(np.float64) / 255.0 if x.dtype == np.uint8 else np.asarray(x, dtype=np.float64)
    if not np.isfinite(x).all():
        raise InputError("colour map has NaN or infinite values")
    return srgb_decode(x)


def _color_map_modulation(color_map, mesh: TriMesh, uv: np.ndarray, params: ChromophoreParams,
                          *, blur_mm: float = 6.0, grid: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Large-scale log-ratios of melanin and haemoglobin read from a colour texture of the mesh.

    The image (sRGB, in the mesh's uv space) is decoded to linear, low-passed
    with a Gaussian of ``blur_mm`` on the surface, block-averaged to
    ``grid x grid``, and each cell's chromophores are fitted
    (:func:`faceskin.synth.chromophores.fit_chromophores`). Returned: the
    logs of the fitted fractions relative to their medians over the cells
    the chart covers, sampled bilinearly at ``uv`` and clipped to [-1, 1].
    """
    img = srgb_to_linear(color_map)
    if img.ndim != 3 or img.shape[2] < 3 or img.shape[0] < 8 or img.shape[1] < 8:
        raise InputError(f"color_map must be an (H, W, 3) image of at least 8x8 texels, got {img.shape}")
    img = img[..., :3]
    h, w = img.shape[:2]
    a3 = float(mesh.face_areas().sum())
    t_uv = mesh.uvs[mesh.faces]
    auv = float(0.5 * np.abs((t_uv[:, 1, 0] - t_uv[:, 0, 0]) * (t_uv[:, 2, 1] - t_uv[:, 0, 1])
                             - (t_uv[:, 2, 0] - t_uv[:, 0, 0]) * (t_uv[:, 1, 1] - t_uv[:, 0, 1])).sum())
    px_per_mm = math.sqrt(auv / a3) * math.sqrt(h * w)
    blurred = np.stack([gaussian_filter(img[..., c], blur_mm * px_per_mm, mode="nearest") for c in range(3)], -1)
    ys = (np.arange(grid) + 0.5) / grid
    cells = _bilinear_uv(blurred, np.stack(np.meshgrid(ys, ys), -1).reshape(-1, 2))
    cm, ch = fit_chromophores(np.maximum(cells, 1e-4), params=params)
    cov, _ = surfels_from_texture(mesh, grid)
    rows = np.minimum((cov.uv[:, 1] * grid).astype(int), grid - 1)
    cols = np.minimum((cov.uv[:, 0] * grid).astype(int), grid - 1)
    inside = np.zeros((grid, grid), dtype=bool)
    inside[rows, cols] = True
    lm = np.log(np.maximum(cm.reshape(grid, grid), 1e-4))
    lh = np.log(np.maximum(ch.reshape(grid, grid), 1e-4))
    lm -= np.median(lm[inside])
    lh -= np.median(lh[inside])
    out = []
    for f in (lm, lh):
        out.append(np.clip(_bilinear_uv(f[..., None], uv)[:, 0], -1.0, 1.0))
    return out[0], out[1]


def _bilinear_uv(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Sample an (H, W, C) image at glTF uvs (texel centres at (i + 0.5) / size), clamped at the border."""
    h, w = image.shape[:2]
    x = np.clip(uv[:, 0] * w - 0.5, 0.0, w - 1.0)
    y = np.clip(uv[:, 1] * h - 0.5, 0.0, h - 1.0)
    x0 = np.minimum(x.astype(int), w - 2)
    y0 = np.minimum(y.astype(int), h - 2)
    tx = (x - x0)[:, None]
    ty = (y - y0)[:, None]
    return ((1 - tx) * (1 - ty) * image[y0, x0] + tx * (1 - ty) * image[y0, x0 + 1]
            + (1 - tx) * ty * image[y0 + 1, x0] + tx * ty * image[y0 + 1, x0 + 1])


# ----------------------------------------------------------------------------
# the maps
# ----------------------------------------------------------------------------
def ground_truth_maps(
    mesh: TriMesh,
    landmarks: FaceLandmarks,
    traits: Traits,
    *,
    seed: int | np.random.Generator = 0,
    size: int = 1024,
    basis: BRDFBasis,
    color_map=None,
    f0: float = 0.0278,
) -> GroundTruthMaps:
    """Bake the ground-truth maps of one subject (module docstring).

    Parameters
    ----------
    mesh : TriMesh
        The face, mm, world frame, with uvs (glTF convention).
    landmarks : FaceLandmarks
        Of ``mesh`` (:func:`faceskin.synth.face.find_landmarks`).
    traits : Traits
    seed : int or numpy.random.Generator, optional
        Same seed, same bytes; the subject's features do not depend on ``size``.
    size : int, optional
        Map resolution (texels per side).
    basis : BRDFBasis
        The basis of the coefficient maps (:func:`lobe_weights`).
    color_map : (H, W, 3) array_like, optional
        An sRGB colour texture of ``mesh`` (uint8 or floats in [0, 1]); its
        large-scale variation modulates the melanin and haemoglobin maps
        (:func:`_color_map_modulation`).
    f0 : float, optional
        Normal-incidence Fresnel reflectance of the oil layer (0.0278: eta 1.4).

    Returns
    -------
    GroundTruthMaps
    """
    check_mesh(mesh, need_uvs=True, what="ground_truth_maps")
    if not isinstance(traits, Traits):
        raise InputError(f"traits must be a Traits, got {type(traits).__name__}")
    if not isinstance(basis, BRDFBasis):
        raise InputError(f"basis must be a BRDFBasis, got {type(basis).__name__}")
    rng = np.random.default_rng(seed)
    app = appearance_parameters(traits, rng)
    surf, texels = surfels_from_texture(mesh, size)
    rows, cols = texels[:, 0], texels[:, 1]
    valid = np.zeros((size, size), dtype=bool)
    valid[rows, cols] = True
    pts = surf.position
    reg = region_masks(pts, landmarks)
    chrom = ChromophoreParams(eumelanin_ratio=app.eumelanin_ratio, oxygenation=app.oxygenation)

    # --- chromophores: region factors and smooth variation (3D value noise)
    n_low_m = value_noise(pts, rng, scale_mm=30.0)
    n_mid_m = value_noise(pts, rng, scale_mm=6.0)
    n_low_h = value_noise(pts, rng, scale_mm=25.0)
    n_mid_h = value_noise(pts, rng, scale_mm=5.0)
    log_m = np.log(app.melanin) + 0.45 * n_low_m + 0.2 * n_mid_m * app.detail
    log_m += np.log(1.0 - 0.35 * reg["lips"]) + np.log(1.0 + 0.2 * reg["eyes"])
    log_h = np.log(app.haemoglobin) + 0.5 * n_low_h + 0.25 * n_mid_h * app.detail
    log_h += np.log(1.0 + (0.9 + app.flush) * reg["cheeks"] + 0.6 * reg["nose"] + 2.5 * reg["lips"]
                    + 0.25 * reg["chin"] + 0.2 * reg["eyes"])
    if color_map is not None:
        dm, dh = _color_map_modulation(color_map, mesh, surf.uv, chrom)
        log_m += dm
        log_h += dh

    # --- local features, drawn on the surface (independent of the map size)
    cent = mesh.vertices[mesh.faces].mean(axis=1)
    reg_t = region_masks(cent, landmarks)
    features = {}
    # pores (per mm^2): denser on the nose and cheeks
    pore_density = 0.12 + 0.45 * reg_t["nose"] + 0.25 * reg_t["cheeks"] + 0.12 * reg_t["forehead"] \
        + 0.15 * reg_t["chin"]
    pore_density *= (1.0 - reg_t["lips"]) * (1.0 - 0.8 * reg_t["eyes"])
    p_pts, p_uv, p_sc = _sample_surface(mesh, pore_density, rng)
    p_r = app.pore_scale * rng.uniform(0.05, 0.11, size=p_uv.shape[0])
    features["pores"] = int(p_uv.shape[0])
    pore_cov = _splat(size, p_uv, p_sc, p_r, np.full(p_uv.shape[0], app.detail), cap=True)
    pore_dimple = _splat(size, p_uv, p_sc, 1.5 * p_r, rng.uniform(0.02, 0.05, size=p_uv.shape[0]) * app.pore_scale,
                         cap=False)
    # freckles: clustered on the cheeks and nose (and age spots above 50)
    freckle_density = reg_t["cheeks"] + 0.8 * reg_t["nose"] + 0.15 * reg_t["forehead"]
    freckle_density = freckle_density * (1.0 - reg_t["lips"]) * (1.0 - reg_t["eyes"])
    n_freckles = app.freckles * app.detail + max(traits.age - 50, 0) * 0.8
    f_pts, f_uv, f_sc = _sample_surface(mesh, freckle_density, rng, expected=n_freckles)
    f_r = rng.uniform(0.4, 1.3, size=f_uv.shape[0])
    features["freckles"] = int(f_uv.shape[0])
    freckle = _splat(size, f_uv, f_sc, f_r, rng.uniform(0.6, 1.6, size=f_uv.shape[0]), cap=True)
    # moles: anywhere but the lips and eyes
    mole_density = (1.0 - reg_t["lips"]) * (1.0 - reg_t["eyes"])
    m_pts, m_uv, m_sc = _sample_surface(mesh, mole_density, rng, expected=app.moles * min(1.0, 2.0 * app.detail))
    m_r = rng.uniform(0.7, 1.8, size=m_uv.shape[0])
    features["moles"] = int(m_uv.shape[0])
    mole = _splat(size, m_uv, m_sc, m_r, rng.uniform(1.8, 2.6, size=m_uv.shape[0]), cap=True)
    # beard follicles (men): dense small dark dots in the beard region
    fol_density_t = app.beard * app.beard_density_per_mm2 * reg_t["beard"]
    b_pts, b_uv, b_sc = _sample_surface(mesh, fol_density_t, rng)
    b_r = rng.uniform(0.05, 0.08, size=b_uv.shape[0])
    features["follicles"] = int(b_uv.shape[0])
    follicle_cov = _splat(size, b_uv, b_sc, b_r, np.ones(b_uv.shape[0]), cap=True)

    # --- chromophore maps (texels) -> albedo
    log_m = log_m + np.log1p(freckle[rows, cols]) + np.log1p(mole[rows, cols])
    melanin = np.clip(np.exp(log_m), 1e-4, MELANIN_MAX)
    haem = np.clip(np.exp(log_h), 1e-4, HAEMOGLOBIN_MAX)
    albedo = albedo_rgb(melanin, haem, params=chrom)
    # stubble shadow, follicles and pores darken the skin (bluish grey stubble, dark hair, shadowed pores)
    albedo *= 1.0 - (app.beard * 0.85) * reg["beard"][:, None] * np.array([0.28, 0.25, 0.20])
    hair = np.array([0.035, 0.028, 0.022])
    fc = np.clip(follicle_cov[rows, cols], 0.0, 1.0)[:, None] * 0.9
    albedo = (1.0 - fc) * albedo + fc * hair
    albedo *= 1.0 - 0.25 * np.clip(pore_cov[rows, cols], 0.0, 1.0)[:, None]
    if app.cover > 0:
        tone = np.median(albedo, axis=0) * (1.0 + app.lightening)
        cover = app.cover * (1.0 - reg["lips"]) * (1.0 - 0.5 * reg["eyes"])
        albedo = (1.0 - cover[:, None]) * albedo + cover[:, None] * tone
    albedo = np.clip(albedo, 1e-4, 0.95)

    # --- translucency
    sites = sample_sigma_tr(rng)
    transl = _translucency(pts, landmarks, sites)

    # --- height field and normals
    height = np.zeros((size, size))
    texel_mm = float(np.sqrt(np.median(surf.area)))
    height[rows, cols] = _wrinkles(pts, landmarks, app, texel_mm=texel_mm)
    height -= pore_dimple * app.detail
    micro = value_noise(pts, rng, scale_mm=0.6, octaves=2) * 0.008
    height[rows, cols] += micro
    height = fill_holes(height, valid)
    normal = _bump_normals(mesh, surf, rows, cols, height, size)

    # --- surface BRDF
    oily = np.clip(reg["forehead"] + reg["nose"], 0.0, 1.0)
    contrast = app.region_contrast
    roughness = 0.34 * app.specular_roughness * (1.0 - 0.32 * contrast * oily) * (1.0 - 0.15 * reg["lips"])
    roughness *= 1.0 + 0.25 * app.beard * reg["beard"]
    weight = app.specular_strength * (1.0 + 0.9 * contrast * oily + 0.3 * reg["lips"])
    weight *= 1.0 - 0.4 * app.beard * reg["beard"]
    sheen = 0.012 * (1.0 - reg["lips"]) * (1.0 - app.beard * reg["beard"])
    lobes = parse_lobes(basis)
    coeffs = lobe_weights(basis, roughness, f0, weight, sheen=sheen if any(lb.kind == "sheen" for lb in lobes) else 0.0,
                          lobes=lobes)

    # --- scatter into textures, fill outside the chart
    def tex(values):
        v = np.asarray(values, dtype=np.float64)
        img = np.zeros((size, size) + v.shape[1:])
        img[rows, cols] = v
        return fill_holes(img, valid)

    albedo_img = tex(albedo)
    transl_img = tex(transl)
    coeff_img = np.zeros((size, size, basis.n_basis), dtype=np.float32)
    used = np.flatnonzero(coeffs.max(axis=0) > 0)  # a texel uses <= 4 lobes: fill only those channels
    if used.size:
        coeff_img[..., used] = np.maximum(tex(coeffs[:, used]), 0.0)
    normal_img = tex(normal)
    normal_img /= np.linalg.norm(normal_img, axis=-1, keepdims=True)
    fol_density = tex(app.beard * app.beard_density_per_mm2 * reg["beard"])
    regions = {k: tex(v).astype(np.float32) for k, v in reg.items()}
    surface = SurfaceParams(roughness=tex(roughness).astype(np.float32), weight=tex(weight).astype(np.float32),
                            sheen=tex(sheen).astype(np.float32), f0=float(f0))
    return GroundTruthMaps(
        albedo=albedo_img.astype(np.float32),
        translucency=transl_img.astype(np.float32),
        normal=normal_img.astype(np.float32),
        coeffs=coeff_img.astype(np.float32),
        melanin=tex(melanin).astype(np.float32),
        haemoglobin=tex(haem).astype(np.float32),
        height=height.astype(np.float32),
        follicle_density=fol_density.astype(np.float32),
        surface=surface,
        regions=regions,
        valid=valid,
        sigma_tr_sites=sites,
        features=features,
        appearance=app,
    )


def _wrinkles(p: np.ndarray, lm: FaceLandmarks, app: AppearanceParams, *, texel_mm: float = 0.0) -> np.ndarray:
    """Height (mm, <= 0) of forehead lines, crow's feet and nasolabial folds at points ``p``.

    Each groove is a Gaussian profile ``depth exp(-(s / w)^2)`` across it,
    prefiltered for the map's sampling: convolved with a Gaussian footprint of
    standard deviation ``texel_mm / 2`` it stays Gaussian with
    ``w' = sqrt(w^2 + texel_mm^2 / 2)`` and depth ``depth w / w'`` (its
    cross-section area is kept), so a coarse map gets wide shallow grooves
    instead of aliased ones.

    * Forehead lines: four horizontal grooves ``exp(-((y' - y_k) / 0.7 mm)^2)``
      9 mm apart from 10 mm above the brow, bowed upwards at the sides
      (``y' = y - 0.004 (x - x_mid)^2``), within 45 mm of the midline.
    * Crow's feet: five grooves radiating from 10 mm beyond each outer eye
      corner, over 3-18 mm from it, at 0.7 of the depth.
    * Nasolabial folds: a groove 2.5 mm wide along the segment from beside the
      ala to below the mouth corner, 3 x the depth plus 0.1 mm at any age.
    """
    d = app.wrinkle_depth_mm
    k = max(lm.face_height, 30.0) / 98.0

    def groove(s, w, depth):
        w_eff = math.sqrt(w * w + 0.5 * texel_mm * texel_mm)
        return depth * (w / w_eff) * np.exp(-((s / w_eff) ** 2))

    x, y = p[:, 0], p[:, 1]
    mid_x = 0.5 * (lm.eye_left[0] + lm.eye_right[0])
    eye_y = 0.5 * (lm.eye_left[1] + lm.eye_right[1])
    h = np.zeros(p.shape[0])
    if d > 0:
        yb = y - 0.004 * (x - mid_x) ** 2
        env = np.exp(-(((x - mid_x) / (45.0 * k)) ** 4)) * (p[:, 2] > lm.forehead[2] - 40.0 * k)
        for j in range(4):
            yk = eye_y + (22.0 + 9.0 * j) * k
            h -= env * groove(yb - yk, 0.7, d)
        for eye, side in ((lm.eye_left, 1.0), (lm.eye_right, -1.0)):
            corner = eye + np.array([side * 18.0 * k, 0.0, -6.0 * k])
            r = np.hypot(x - corner[0], y - corner[1])
            theta = np.arctan2(y - corner[1], side * (x - corner[0]))
            env_r = np.clip((r - 3.0) / 3.0, 0.0, 1.0) * np.clip((18.0 * k - r) / 4.0, 0.0, 1.0)
            near = np.linalg.norm(p - corner, axis=1) < 25.0 * k
            for t in np.deg2rad([-36.0, -18.0, 0.0, 18.0, 36.0]):
                across = r * np.sin(theta - t)
                h -= env_r * near * (np.cos(theta - t) > 0) * groove(across, 0.6, 0.7 * d)
    depth_nl = 3.0 * d + 0.1
    mc = 0.5 * (lm.mouth_left + lm.mouth_right)
    for mouth, side in ((lm.mouth_left, 1.0), (lm.mouth_right, -1.0)):
        a = np.array([lm.nose_tip[0] + side * 17.0 * k, lm.nose_tip[1] - 6.0 * k])
        b = np.array([mouth[0] + side * 7.0 * k, mc[1] - 14.0 * k])
        ab = b - a
        q = p[:, :2] - a
        t = np.clip(q @ ab / float(ab @ ab), 0.0, 1.0)
        dist = np.linalg.norm(q - t[:, None] * ab, axis=1)
        front = p[:, 2] > mouth[2] - 25.0 * k
        taper = np.sin(np.pi * np.clip(t, 0.0, 1.0)) ** 0.5
        h -= front * taper * groove(dist, 2.5 * k, depth_nl)
    return h


def _bump_normals(mesh: TriMesh, surf, rows: np.ndarray, cols: np.ndarray, height: np.ndarray,
                  size: int) -> np.ndarray:
    """Normals of ``P + h N`` (Blinn 1978): ``n' ~ (T_u + h_u N) x (T_v + h_v N)``.

    ``T_u = dP/du``, ``T_v = dP/dv`` (mm per texel) are the constant
    Jacobian columns of each triangle's uv-to-surface map, ``h_u``, ``h_v``
    central differences of the (hole-filled) height image (mm per texel).
    """
    tri = mesh.vertices[mesh.faces]
    t_uv = mesh.uvs[mesh.faces]
    e = np.stack([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]], axis=2)  # (F, 3, 2)
    duv = np.stack([t_uv[:, 1] - t_uv[:, 0], t_uv[:, 2] - t_uv[:, 0]], axis=2)  # (F, 2, 2)
    det = duv[:, 0, 0] * duv[:, 1, 1] - duv[:, 0, 1] * duv[:, 1, 0]
    ok = np.abs(det) > 1e-18
    inv = np.zeros_like(duv)
    inv[ok, 0, 0] = duv[ok, 1, 1] / det[ok]
    inv[ok, 1, 1] = duv[ok, 0, 0] / det[ok]
    inv[ok, 0, 1] = -duv[ok, 0, 1] / det[ok]
    inv[ok, 1, 0] = -duv[ok, 1, 0] / det[ok]
    jac = np.einsum("fij,fjk->fik", e, inv) / size  # (F, 3, 2): mm per texel along u, v
    tu = jac[surf.face, :, 0]
    tv = jac[surf.face, :, 1]
    hp = np.pad(height, 1, mode="edge")
    h_u = 0.5 * (hp[rows + 1, cols + 2] - hp[rows + 1, cols])
    h_v = 0.5 * (hp[rows + 2, cols + 1] - hp[rows, cols + 1])
    n = surf.normal
    a = tu + h_u[:, None] * n
    b = tv + h_v[:, None] * n
    out = np.cross(a, b)
    flip = np.einsum("ij,ij->i", out, n) < 0
    out[flip] *= -1.0
    length = np.linalg.norm(out, axis=1, keepdims=True)
    bad = ~(length[:, 0] > 0) | ~ok[surf.face]
    out = out / np.where(length > 0, length, 1.0)
    out[bad] = n[bad]
    return out


# ----------------------------------------------------------------------------
# validation helpers
# ----------------------------------------------------------------------------
def _as_array(value, name: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number or an array of numbers, got {value!r}") from None
    if not np.isfinite(v).all():
        raise InputError(f"{name} has NaN or infinite values")
    return v


def _positive(value, name: str) -> np.ndarray:
    v = _as_array(value, name)
    if (v <= 0).any():
        raise InputError(f"{name} must be > 0")
    return v


def _nonneg(value, name: str) -> np.ndarray:
    v = _as_array(value, name)
    if (v < 0).any():
        raise InputError(f"{name} must be >= 0")
    return v


def _unit(value, name: str) -> np.ndarray:
    v = _as_array(value, name)
    if ((v <= 0) | (v >= 1)).any():
        raise InputError(f"{name} must lie in (0, 1)")
    return v
