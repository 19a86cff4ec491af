"""Two-chromophore skin albedo: melanin in the epidermis, haemoglobin in the dermis.

A compact spectral layered model in the spirit of Donner & Jensen 2006 and
Jimenez et al. 2010, reduced to what a ground-truth albedo map needs:

1. Absorption spectra (mm^-1, wavelength ``lam`` in nm):

   * eumelanin ``6.6e10 lam^-3.33`` and pheomelanin ``2.9e14 lam^-4.75``
     (Donner & Jensen 2006 Eqs. 3-4, after Jacques);
   * baseline skin ``0.0244 + 8.53 exp(-(lam - 154) / 66.2)`` (ibid. Eq. 5);
   * oxy- and deoxy-haemoglobin: ``ln(10) eps(lam) c_Hb / M_Hb`` of whole
     blood (150 g/L, 64,500 g/mol) from the molar extinction ``eps``
     compiled by Prahl 1999, sampled here at 10 nm (plus the peaks) and
     interpolated log-linearly.

   Epidermis: ``sigma_a_epi = C_m (beta sigma_a_eu + (1 - beta) sigma_a_pheo) + (1 - C_m) sigma_a_base``;
   dermis: ``sigma_a_derm = C_h (gamma sigma_a_oxy + (1 - gamma) sigma_a_deoxy) + (1 - C_h) sigma_a_base``
   (Donner & Jensen 2006 Eqs. 1-2), with ``C_m`` the melanin volume fraction
   of the epidermis, ``beta`` its eumelanin share, ``C_h`` the blood volume
   fraction of the dermis and ``gamma`` the blood oxygen saturation.
2. Reduced scattering of skin ``sigma_s' = 4.60 mm^-1 [0.409 (lam/500)^-4 +
   0.591 (lam/500)^-0.562]`` (Rayleigh + Mie power law, Jacques 2013 Eq. 2
   and Table 2, "skin"), in both layers.
3. Dermis, a semi-infinite dipole medium: ``Rd_derm = Rd(alpha')`` with
   ``alpha' = sigma_s' / (sigma_s' + sigma_a_derm)`` and the closed form of
   :func:`faceskin.model.dipole.total_diffuse_reflectance` (Jensen et al.
   2001 Eq. 5; PAPER.md §3; the eta = 1.3 boundary).
4. Epidermis, a thin (0.1 mm) scattering and absorbing slab in the
   Kubelka-Munk two-flux model: ``K = 2 sigma_a_epi``, ``S = (3/4) sigma_s'``
   (the small-absorption limit of van Gemert & Star 1987),
   ``a = 1 + K/S``, ``b = sqrt(a^2 - 1)``,
   ``R_e = sinh(bSd) / (a sinh(bSd) + b cosh(bSd))``,
   ``T_e = b / (a sinh(bSd) + b cosh(bSd))`` (Kubelka 1948), added on top of
   the dermis with the adding equation ``R = R_e + T_e^2 Rd_derm / (1 - R_e Rd_derm)``
   (the total-reflectance form of the layer adding of Donner & Jensen 2005).
5. Spectrum to colour: CIE 1931 XYZ with the analytic multi-lobe colour
   matching functions of Wyman, Sloan & Shirley 2013 (§2.1), under CIE D65
   (tabulated at 10 nm, CIE 15:2004) or the equal-energy illuminant E;
   XYZ -> linear sRGB (IEC 61966-2-1). Each channel is normalised by that of a
   perfect white reflector under the same illuminant, so a reflectance of 1
   at every wavelength gives RGB (1, 1, 1): the numbers are *albedos per
   channel* as the renderer uses them. Out-of-gamut negatives (very dark,
   saturated skin) are clipped to ``1e-4``.

The result is a diffuse reflectance ``Rd`` (RGB), which is what the albedo map
of a :class:`~faceskin.model.skin.SkinModel` holds. With the defaults, light
skin (C_m ~ 0.01-0.02, C_h ~ 0.005) gives about (0.55, 0.42, 0.33); type VI
skin (C_m ~ 0.4) about (0.06, 0.04, 0.03). Every channel falls as melanin
grows; more blood lowers green relative to red for light and medium skin
(C_m <= 0.05, C_h up to the physiological 5 %), while in dark skin the
epidermis dominates the ratio.

For speed, :func:`albedo_rgb` interpolates a 2D table over
``(sqrt(C_m), sqrt(C_h))`` (:class:`AlbedoLUT`, built once per parameter set
and cached); :func:`albedo_rgb_exact` evaluates the spectral model.

References
----------
.. [1] C. Donner, H. W. Jensen, "A spectral BSSRDF for shading human skin",
   EGSR 2006.
.. [2] J. Jimenez et al., "A practical appearance model for dynamic facial
   color", SIGGRAPH Asia 2010.
.. [3] S. Prahl, "Optical absorption of hemoglobin", Oregon Medical Laser
   Center, 1999, https://omlc.org/spectra/hemoglobin/ (compiled from W. B.
   Gratzer and N. Kollias).
.. [4] S. L. Jacques, "Optical properties of biological tissues: a review",
   Phys. Med. Biol. 58 (2013) R37-R61.
.. [5] P. Kubelka, "New contributions to the optics of intensely
   light-scattering materials. Part I", JOSA 38 (1948) 448-457.
.. [6] M. J. C. van Gemert, W. M. Star, "Relations between the Kubelka-Munk
   and the transport equation models for anisotropic scattering", Lasers
   Life Sci. 1 (1987) 287-298.
.. [7] C. Wyman, P.-P. Sloan, P. Shirley, "Simple analytic approximations to
   the CIE XYZ color matching functions", JCGT 2(2), 2013.
.. [8] CIE 15:2004 "Colorimetry", Table T.1 (D65); IEC 61966-2-1 (sRGB).
.. [9] H. W. Jensen et al., "A practical model for subsurface light
   transport", SIGGRAPH 2001.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from faceskin.errors import InputError
from faceskin.model.dipole import total_diffuse_reflectance
from faceskin.model.fresnel import ETA_SKIN

__all__ = [
    "HAEMOGLOBIN_MAX",
    "MELANIN_MAX",
    "WAVELENGTHS_NM",
    "AlbedoLUT",
    "ChromophoreParams",
    "absorption_dermis",
    "absorption_epidermis",
    "albedo_lut",
    "albedo_rgb",
    "albedo_rgb_exact",
    "cie_xyz_cmf",
    "fit_chromophores",
    "illuminant_spd",
    "reduced_scattering_skin",
    "spectral_reflectance",
    "spectrum_to_rgb",
]

MELANIN_MAX = 0.5
"""Largest epidermal melanin volume fraction accepted (Donner & Jensen 2006: up to ~0.5)."""
HAEMOGLOBIN_MAX = 0.3
"""Largest dermal blood volume fraction accepted."""

WAVELENGTHS_NM = np.arange(380.0, 781.0, 5.0)
"""Spectral samples (nm) of the model: 380-780 nm every 5 nm."""

# Molar extinction of haemoglobin (cm^-1 / M), Prahl 1999, rounded; 380-390 nm approximate
# (the colour matching functions there are < 2 % of their peaks).
_HB_NM = np.array([
    380, 390, 400, 410, 414, 420, 430, 440, 450, 460, 470, 480, 490, 500, 510, 520, 530, 540, 550,
    560, 570, 576, 580, 590, 600, 610, 620, 630, 640, 650, 660, 670, 680, 690, 700, 720, 740, 760, 780,
], dtype=np.float64)
_HB_OXY = np.array([
    210000, 230000, 266232, 466816, 524280, 480360, 214120, 104000, 62816, 44480, 33209, 26629, 23684,
    20932, 20035, 24202, 39956, 53236, 43016, 32613, 44496, 55540, 50104, 14400, 3200, 1506, 942, 610,
    442, 368, 320, 294, 278, 276, 290, 348, 446, 586, 710,
], dtype=np.float64)
_HB_DEOXY = np.array([
    180000, 205000, 223296, 303956, 355000, 407560, 528600, 413280, 103292, 23389, 16156, 14550, 16684,
    20862, 25774, 31590, 39036, 46592, 53412, 53788, 45072, 40000, 37020, 28324, 14677, 9444, 6510, 5149,
    4345, 3750, 3227, 2795, 2408, 2052, 1794, 1326, 1116, 1549, 1075,
], dtype=np.float64)
_HB_G_PER_L = 150.0  # haemoglobin in whole blood
_HB_G_PER_MOL = 64500.0

# CIE D65 relative spectral power, 380-780 nm every 10 nm (CIE 15:2004 Table T.1)
_D65_NM = np.arange(380.0, 781.0, 10.0)
_D65 = np.array([
    49.98, 54.65, 82.75, 91.49, 93.43, 86.68, 104.86, 117.01, 117.81, 114.86, 115.92, 108.81, 109.35,
    107.80, 104.79, 107.69, 104.41, 104.05, 100.00, 96.33, 95.79, 88.69, 90.01, 89.60, 87.70, 83.29,
    83.70, 80.03, 80.21, 82.28, 78.28, 69.72, 71.61, 74.35, 61.60, 69.89, 75.09, 63.59, 46.42, 66.81,
    63.38,
])
# XYZ -> linear sRGB (IEC 61966-2-1)
_XYZ_TO_SRGB = np.array([
    [3.2406, -1.5372, -0.4986],
    [-0.9689, 1.8758, 0.0415],
    [0.0557, -0.2040, 1.0570],
])
_RGB_FLOOR = 1e-4
ILLUMINANTS = ("D65", "E")


@dataclass(frozen=True)
class ChromophoreParams:
    """Fixed parameters of the layered skin model (Donner & Jensen 2006 §3-4).

    Attributes
    ----------
    eumelanin_ratio : float
        ``beta``, eumelanin share of the melanin, in [0, 1] (0.7).
    oxygenation : float
        ``gamma``, blood oxygen saturation, in [0, 1] (0.75; lower looks bluer).
    epidermis_mm : float
        Epidermis thickness (0.1 mm).
    eta : float
        Relative index of refraction at the skin surface (1.3, PAPER.md §1).
    illuminant : {"D65", "E"}
        Illuminant of the spectrum-to-RGB integration.
    """

    eumelanin_ratio: float = 0.7
    oxygenation: float = 0.75
    epidermis_mm: float = 0.10
    eta: float = ETA_SKIN
    illuminant: str = "D65"

    def __post_init__(self):
        for name, lo, hi in (("eumelanin_ratio", 0.0, 1.0), ("oxygenation", 0.0, 1.0),
                             ("epidermis_mm", 1e-3, 1.0), ("eta", 1.0, 2.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and lo <= float(v) <= hi):
                raise InputError(f"ChromophoreParams.{name} must lie in [{lo}, {hi}], got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.illuminant not in ILLUMINANTS:
            raise InputError(f"illuminant must be one of {ILLUMINANTS}, got {self.illuminant!r}")


# ----------------------------------------------------------------------------
# spectra
# ----------------------------------------------------------------------------
def _hb_absorption(eps: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Whole-blood absorption (mm^-1) from a molar extinction table: ln(10) eps c / M (Prahl 1999)."""
    e = np.exp(np.interp(lam, _HB_NM, np.log(eps)))
    return np.log(10.0) * e * (_HB_G_PER_L / _HB_G_PER_MOL) / 10.0  # cm^-1 -> mm^-1


def _baseline(lam: np.ndarray) -> np.ndarray:
    """Baseline skin absorption (mm^-1), Donner & Jensen 2006 Eq. 5."""
    return 0.0244 + 8.53 * np.exp(-(lam - 154.0) / 66.2)


def absorption_epidermis(melanin_fraction, *, eumelanin_ratio: float = 0.7,
                         wavelengths_nm: np.ndarray = WAVELENGTHS_NM) -> np.ndarray:
    """Epidermal absorption ``sigma_a_epi(lam)`` (mm^-1), Donner & Jensen 2006 Eqs. 1, 3-5.

    Parameters
    ----------
    melanin_fraction : float or (...) array_like
        ``C_m``, melanin volume fraction in [0, MELANIN_MAX].
    eumelanin_ratio : float, optional
        ``beta``.
    wavelengths_nm : (L,) ndarray, optional

    Returns
    -------
    (..., L) float64 ndarray, mm^-1
    """
    cm = _check_fraction(melanin_fraction, "melanin_fraction", MELANIN_MAX)[..., None]
    lam = np.asarray(wavelengths_nm, dtype=np.float64)
    eu = 6.6e10 * lam ** -3.33
    pheo = 2.9e14 * lam ** -4.75
    return cm * (eumelanin_ratio * eu + (1.0 - eumelanin_ratio) * pheo) + (1.0 - cm) * _baseline(lam)


def absorption_dermis(haemoglobin_fraction, *, oxygenation: float = 0.75,
                      wavelengths_nm: np.ndarray = WAVELENGTHS_NM) -> np.ndarray:
    """Dermal absorption ``sigma_a_derm(lam)`` (mm^-1), Donner & Jensen 2006 Eq. 2, Prahl 1999.

    Parameters
    ----------
    haemoglobin_fraction : float or (...) array_like
        ``C_h``, blood volume fraction in [0, HAEMOGLOBIN_MAX].
    oxygenation : float, optional
        ``gamma``.
    wavelengths_nm : (L,) ndarray, optional

    Returns
    -------
    (..., L) float64 ndarray, mm^-1
    """
    ch = _check_fraction(haemoglobin_fraction, "haemoglobin_fraction", HAEMOGLOBIN_MAX)[..., None]
    lam = np.asarray(wavelengths_nm, dtype=np.float64)
    hb = oxygenation * _hb_absorption(_HB_OXY, lam) + (1.0 - oxygenation) * _hb_absorption(_HB_DEOXY, lam)
    return ch * hb + (1.0 - ch) * _baseline(lam)


def reduced_scattering_skin(wavelengths_nm: np.ndarray = WAVELENGTHS_NM) -> np.ndarray:
    """Reduced scattering of skin ``sigma_s'(lam)`` (mm^-1): Jacques 2013 Eq. 2, Table 2 ("skin").

    ``4.60 [0.409 (lam / 500)^-4 + 0.591 (lam / 500)^-0.562]``.
    """
    x = np.asarray(wavelengths_nm, dtype=np.float64) / 500.0
    return 4.60 * (0.409 * x ** -4.0 + 0.591 * x ** -0.562)


def spectral_reflectance(melanin_fraction, haemoglobin_fraction, *,
                         params: ChromophoreParams = ChromophoreParams(),
                         wavelengths_nm: np.ndarray = WAVELENGTHS_NM) -> np.ndarray:
    """Total diffuse reflectance ``R(lam)`` of the two-layer skin (steps 1-4 of the module notes).

    Parameters
    ----------
    melanin_fraction, haemoglobin_fraction : float or array_like, broadcast
        ``C_m`` in [0, 0.5], ``C_h`` in [0, 0.3].
    params : ChromophoreParams, optional
    wavelengths_nm : (L,) ndarray, optional

    Returns
    -------
    (..., L) float64 ndarray, in [0, 1)
    """
    cm, ch = np.broadcast_arrays(
        _check_fraction(melanin_fraction, "melanin_fraction", MELANIN_MAX),
        _check_fraction(haemoglobin_fraction, "haemoglobin_fraction", HAEMOGLOBIN_MAX),
    )
    lam = np.asarray(wavelengths_nm, dtype=np.float64)
    s_prime = reduced_scattering_skin(lam)
    # dermis: dipole Rd of the reduced albedo (Jensen et al. 2001 Eq. 5)
    sa_d = absorption_dermis(ch, oxygenation=params.oxygenation, wavelengths_nm=lam)
    rd_derm = total_diffuse_reflectance(s_prime / (s_prime + sa_d), params.eta)
    # epidermis: Kubelka-Munk slab (Kubelka 1948; K = 2 sigma_a, S = 3/4 sigma_s')
    sa_e = absorption_epidermis(cm, eumelanin_ratio=params.eumelanin_ratio, wavelengths_nm=lam)
    k_km = 2.0 * sa_e
    s_km = 0.75 * s_prime
    a = 1.0 + k_km / s_km
    b = np.sqrt(a * a - 1.0)
    x = b * s_km * params.epidermis_mm
    den = a * np.sinh(x) + b * np.cosh(x)
    r_e = np.sinh(x) / den
    t_e = b / den
    # adding equation for total reflectances (Donner & Jensen 2005)
    return r_e + t_e * t_e * rd_derm / (1.0 - r_e * rd_derm)


# ----------------------------------------------------------------------------
# colour
# ----------------------------------------------------------------------------
def _lobe(lam: np.ndarray, mu: float, s1: float, s2: float) -> np.ndarray:
    s = np.where(lam < mu, s1, s2)
    return np.exp(-0.5 * ((lam - mu) / s) ** 2)


def cie_xyz_cmf(wavelengths_nm: np.ndarray = WAVELENGTHS_NM) -> np.ndarray:
    """CIE 1931 2-degree colour matching functions, Wyman et al. 2013 multi-lobe fit (Eq. 2).

    Returns
    -------
    (L, 3) float64 ndarray: xbar, ybar, zbar
    """
    lam = np.asarray(wavelengths_nm, dtype=np.float64)
    x = 1.056 * _lobe(lam, 599.8, 37.9, 31.0) + 0.362 * _lobe(lam, 442.0, 16.0, 26.7) \
        - 0.065 * _lobe(lam, 501.1, 20.4, 26.2)
    y = 0.821 * _lobe(lam, 568.8, 46.9, 40.5) + 0.286 * _lobe(lam, 530.9, 16.3, 31.1)
    z = 1.217 * _lobe(lam, 437.0, 11.8, 36.0) + 0.681 * _lobe(lam, 459.0, 26.0, 13.8)
    return np.stack([x, y, z], axis=1)


def illuminant_spd(name: str = "D65", wavelengths_nm: np.ndarray = WAVELENGTHS_NM) -> np.ndarray:
    """Relative spectral power of CIE D65 (CIE 15:2004, linear between the 10 nm samples) or E (flat).

    Returns
    -------
    (L,) float64 ndarray (D65: 100 at 560 nm)
    """
    lam = np.asarray(wavelengths_nm, dtype=np.float64)
    if name == "D65":
        return np.interp(lam, _D65_NM, _D65)
    if name == "E":
        return np.full(lam.shape, 100.0)
    raise InputError(f"illuminant must be one of {ILLUMINANTS}, got {name!r}")


def spectrum_to_rgb(reflectance: np.ndarray, *, illuminant: str = "D65",
                    wavelengths_nm: np.ndarray = WAVELENGTHS_NM) -> np.ndarray:
    """Linear sRGB albedo of a spectral reflectance, white-normalised (step 5 of the module notes).

    Parameters
    ----------
    reflectance : (..., L) array_like
        Reflectance at ``wavelengths_nm``.
    illuminant : {"D65", "E"}, optional
    wavelengths_nm : (L,) ndarray, optional

    Returns
    -------
    (..., 3) float64 ndarray
        ``RGB = M_sRGB (sum_lam R S cmf) / M_sRGB (sum_lam S cmf)`` per channel;
        not clipped (a reflectance of 1 everywhere gives exactly (1, 1, 1)).
    """
    r = np.asarray(reflectance, dtype=np.float64)
    lam = np.asarray(wavelengths_nm, dtype=np.float64)
    if r.shape[-1] != lam.shape[0]:
        raise InputError(f"reflectance has {r.shape[-1]} spectral samples, expected {lam.shape[0]}")
    w = illuminant_spd(illuminant, lam)[:, None] * cie_xyz_cmf(lam)  # (L, 3)
    rgb = (r @ w) @ _XYZ_TO_SRGB.T
    white = w.sum(axis=0) @ _XYZ_TO_SRGB.T
    return rgb / white


def albedo_rgb_exact(melanin_fraction, haemoglobin_fraction, *,
                     params: ChromophoreParams = ChromophoreParams()) -> np.ndarray:
    """Diffuse albedo (linear sRGB) of skin from its chromophores, by the full spectral model.

    Parameters
    ----------
    melanin_fraction : float or array_like
        ``C_m``, epidermal melanin volume fraction in [0, 0.5].
    haemoglobin_fraction : float or array_like, broadcast with ``melanin_fraction``
        ``C_h``, dermal blood volume fraction in [0, 0.3].
    params : ChromophoreParams, optional

    Returns
    -------
    (..., 3) float64 ndarray
        ``Rd`` per channel, in [1e-4, 1).
    """
    spec = spectral_reflectance(melanin_fraction, haemoglobin_fraction, params=params)
    return np.clip(spectrum_to_rgb(spec, illuminant=params.illuminant), _RGB_FLOOR, None)


# ----------------------------------------------------------------------------
# lookup table
# ----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class AlbedoLUT:
    """Albedo on a grid over ``(sqrt(C_m), sqrt(C_h))``, bilinear in between.

    Attributes
    ----------
    params : ChromophoreParams
    sqrt_melanin : (M,) float64 ndarray, uniform on [0, sqrt(MELANIN_MAX)]
    sqrt_haemoglobin : (N,) float64 ndarray, uniform on [0, sqrt(HAEMOGLOBIN_MAX)]
    rgb : (M, N, 3) float64 ndarray
    """

    params: ChromophoreParams
    sqrt_melanin: np.ndarray
    sqrt_haemoglobin: np.ndarray
    rgb: np.ndarray

    def __call__(self, melanin_fraction, haemoglobin_fraction) -> np.ndarray:
        cm, ch = np.broadcast_arrays(
            _check_fraction(melanin_fraction, "melanin_fraction", MELANIN_MAX),
            _check_fraction(haemoglobin_fraction, "haemoglobin_fraction", HAEMOGLOBIN_MAX),
        )
        return _bilinear(self.rgb, np.sqrt(cm) / self.sqrt_melanin[-1] * (self.sqrt_melanin.size - 1),
                         np.sqrt(ch) / self.sqrt_haemoglobin[-1] * (self.sqrt_haemoglobin.size - 1))


def albedo_lut(params: ChromophoreParams = ChromophoreParams(), *, n: int = 96) -> AlbedoLUT:
    """The (cached) lookup table of :func:`albedo_rgb_exact` on an ``n x n`` grid.

    Grid uniform in ``sqrt`` of the fractions so that light skin (small
    ``C_m``, ``C_h``) is finely sampled. With ``n = 96`` the bilinear error is
    below 1e-3 in every channel over the whole domain.
    """
    if not isinstance(params, ChromophoreParams):
        raise InputError(f"params must be a ChromophoreParams, got {type(params).__name__}")
    if int(n) != n or n < 4:
        raise InputError(f"n must be an integer >= 4, got {n!r}")
    return _albedo_lut_cached(params, int(n))


@functools.lru_cache(maxsize=16)
def _albedo_lut_cached(params: ChromophoreParams, n: int) -> AlbedoLUT:
    sm = np.linspace(0.0, np.sqrt(MELANIN_MAX), n)
    sh = np.linspace(0.0, np.sqrt(HAEMOGLOBIN_MAX), n)
    cm = np.minimum(sm ** 2, MELANIN_MAX)  # squaring sqrt(max) may round up by an ulp
    ch = np.minimum(sh ** 2, HAEMOGLOBIN_MAX)
    rgb = albedo_rgb_exact(cm[:, None], ch[None, :], params=params)
    for a in (sm, sh, rgb):
        a.setflags(write=False)
    return AlbedoLUT(params=params, sqrt_melanin=sm, sqrt_haemoglobin=sh, rgb=rgb)


def albedo_rgb(melanin_fraction, haemoglobin_fraction, *,
               params: ChromophoreParams = ChromophoreParams()) -> np.ndarray:
    """Diffuse albedo (linear sRGB) of skin from its chromophores, via the cached lookup table.

    Same parameters and result as :func:`albedo_rgb_exact` (to < 1e-3), vectorised
    and fast: one bilinear lookup per value.

    Examples
    --------
    >>> light = albedo_rgb(0.015, 0.005)
    >>> bool(light[0] > light[1] > light[2])
    True
    """
    return albedo_lut(params)(melanin_fraction, haemoglobin_fraction)


def fit_chromophores(rgb, *, params: ChromophoreParams = ChromophoreParams()) -> tuple[np.ndarray, np.ndarray]:
    """Chromophore fractions whose albedo is closest to ``rgb`` (least squares in log RGB on the LUT grid).

    Parameters
    ----------
    rgb : (..., 3) array_like
        Linear RGB albedo, positive.
    params : ChromophoreParams, optional

    Returns
    -------
    melanin_fraction, haemoglobin_fraction : (...) float64 ndarrays
        Grid values of the table (resolution of :func:`albedo_lut`).
    """
    x = np.asarray(rgb, dtype=np.float64)
    if x.shape[-1:] != (3,):
        raise InputError(f"rgb must have shape (..., 3), got {x.shape}")
    if not np.isfinite(x).all():
        raise InputError("rgb has NaN or infinite values")
    lut = albedo_lut(params)
    table = np.log(lut.rgb.reshape(-1, 3))  # (G, 3)
    q = np.log(np.clip(x.reshape(-1, 3), _RGB_FLOOR, None))
    best = np.empty(q.shape[0], dtype=np.int64)
    for s in range(0, q.shape[0], 4096):  # bounded memory: 4096 x G distances at a time
        d = ((q[s:s + 4096, None, :] - table[None, :, :]) ** 2).sum(axis=2)
        best[s:s + 4096] = np.argmin(d, axis=1)
    i, j = np.unravel_index(best, lut.rgb.shape[:2])
    shape = x.shape[:-1]
    cm = np.minimum(lut.sqrt_melanin[i] ** 2, MELANIN_MAX)
    ch = np.minimum(lut.sqrt_haemoglobin[j] ** 2, HAEMOGLOBIN_MAX)
    return cm.reshape(shape), ch.reshape(shape)


# ----------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------
def _check_fraction(value, name: str, upper: float) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number or an array of numbers, got {value!r}") from None
    if not np.isfinite(v).all():
        raise InputError(f"{name} has NaN or infinite values")
    if v.size and (v.min() < 0.0 or v.max() > upper):
        raise InputError(f"{name} must lie in [0, {upper}], got values in [{v.min():.4g}, {v.max():.4g}]")
    return v


def _bilinear(table: np.ndarray, fi: np.ndarray, fj: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of ``table[(M, N, C)]`` at continuous indices ``fi``, ``fj``."""
    m, n = table.shape[:2]
    fi = np.clip(fi, 0.0, m - 1.0)
    fj = np.clip(fj, 0.0, n - 1.0)
    i0 = np.minimum(fi.astype(np.int64), m - 2)
    j0 = np.minimum(fj.astype(np.int64), n - 2)
    ti = (fi - i0)[..., None]
    tj = (fj - j0)[..., None]
    return ((1 - ti) * (1 - tj) * table[i0, j0] + ti * (1 - tj) * table[i0 + 1, j0]
            + (1 - ti) * tj * table[i0, j0 + 1] + ti * tj * table[i0 + 1, j0 + 1])
