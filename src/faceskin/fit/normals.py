"""Fine-scale surface normals from the lumitexels (PAPER.md §3; Weyrich et al. 2006 §6).

Two estimators, both *per camera first, then combined across cameras*:

``method="paper"`` (Weyrich et al. 2006 §6)
    For one camera, the samples of a lumitexel differ only in the light
    direction. The direction of maximum reflectance is interpolated from the
    ``n_brightest`` (4) brightest samples -- the brightness-weighted mean of
    their light directions, normalised -- and the camera's normal is the
    half-way vector between it and the view vector, ``h = (d + wo) / |d + wo|``
    (the normal of a mirror that would send the highlight to the camera).

``method="photometric"`` (default; Woodham 1980 photometric stereo on the diffuse term)
    For one camera, the diffuse part of a lumitexel is the dipole's BRDF
    approximation ``(Rd / pi) Ft(eta, n.wi) Ft(eta, n.wo) (n . wi)``
    (PAPER.md §3). The surface term is white (monochrome ``f_s``, white
    lights after the division by ``I``), so under the dichromatic model
    ``fr_cos_c = D rho_c + S`` the centred colour of a sample,
    ``fr_cos - mean_c(fr_cos)``, is ``D (rho - mean(rho))``: projected on the
    lumitexel's own centred colour direction (from the channel-wise median of
    its samples) it gives a signal proportional to the diffuse shading ``D``
    with the specular removed exactly (``channel="chromatic"``, the default).
    With ``wo`` fixed, ``y / Ft(eta, n.wi) = b . wi`` with ``b`` parallel
    to ``n``: linear least squares over the lights gives ``b``, its direction
    the normal. The Fresnel factor depends on ``n``, so the solve is repeated
    ``iterations`` times from the scan's normal; samples with ``n . wi <=
    min_cos`` (grazing light, where the subsurface term's spatial blur and the
    shadow boundaries break the model) are left out. The per-camera solve is
    skipped when its 3x3 normal matrix is ill-conditioned
    (``det / (trace / 3)^3 < 1e-3``: the lights span too narrow a cone).

Combination across cameras: the robust centre is the normalised
component-wise median of the per-camera normals; estimates more than
``outlier_deg`` (default ``OUTLIER_DEG`` = 15 deg) from it are dropped (a
camera whose view is corrupted by an unmodelled highlight, a calibration
error or a shadow boundary); the result is the normalised mean of the
inliers. Where fewer than ``min_cameras`` (2) cameras give an estimate the
scan's smooth normal is kept and flagged (``fallback``).

The chromatic photometric estimate is the default: on the test capture it
beats the paper's estimator and the RGB mean by 4-5x in median angular error
(``docs/experiments.md``, "The normal estimators").

Refinement against the fitted surface term (beyond the paper)
-------------------------------------------------------------
Once a surface BRDF has been fitted, :func:`refine_normals` solves the
photometric-stereo system again on the mean over RGB with the fitted surface
term subtracted, ``mean_c(fr_cos) - s = (mean Rd / pi) Ft(n.wi) Ft(n.wo) (n . wi)``,
over all cameras jointly (the mean has several times the signal of the
chromatic projection; the subtraction removes the lobe that bent the RGB-mean
fit). Weighted least squares in ``fr_cos`` units for ``b = (mean Rd / pi) n``
with the Fresnel factors at the current normal, repeated; samples where
either cosine is at or below ``min_cos`` or where the fitted surface term
exceeds ``max_surface`` times the diffuse term are left out. A lumitexel
keeps its normal when its 3 x 3 system is ill-conditioned or the new normal
turns by more than ``max_turn_deg`` (measured: ``docs/experiments.md``, "The fit").

The paper's estimator needs a sharp, densely sampled highlight: with a broad
lobe and lights ~30 deg apart its four brightest samples include the diffuse
cosine lobe, whose maximum lies along ``n`` itself, so each camera's
half-way vector leans towards that camera. The photometric estimate is
limited by the images' resolution (a pixel covers ~2 mm here, more than a
texel) and the subsurface blur, not by the number of lights (120 lights:
1.28 deg median).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from faceskin._parallel import parallel_for
from faceskin.errors import InputError
from faceskin.io.lumitexel_store import LumitexelStore
from faceskin.model.checks import options_with
from faceskin.model.fresnel import ETA_SKIN, fr_dielectric_scalar
from faceskin.model.lumitexel import LumitexelTile

__all__ = ["METHODS", "OUTLIER_DEG", "NormalOptions", "NormalResult", "estimate_normals", "normals_from_tile", "angular_error_deg",
           "refine_normals"]

METHODS = ("photometric", "paper")
OUTLIER_DEG = 15.0
"""Per-camera normals farther than this from the robust median direction are outliers (deg)."""
_CHANNELS = {"chromatic": -2, "mean": -1, "red": 0, "green": 1, "blue": 2}
MIN_CHROMA = 0.05
"""``"chromatic"`` needs a lumitexel colour at least this far from grey (relative); else the RGB mean is used."""
_MIN_RCOND = 1e-3


@dataclass(eq=False)
class NormalResult:
    """Fine-scale normals of every surfel.

    Attributes
    ----------
    normal : (N, 3) float64
        Unit object-space (world) normals.
    n_cameras : (N,) int64
        Cameras whose estimate was kept (inliers).
    n_estimates : (N,) int64
        Cameras that gave an estimate at all.
    fallback : (N,) bool
        Fewer than ``min_cameras`` estimates: ``normal`` is the scan's smooth normal.
    spread_deg : (N,) float64
        RMS angle of the inlier estimates about the result (0 for one; NaN on fallback).
    method : str
    outlier_deg : float
    """

    normal: np.ndarray
    n_cameras: np.ndarray
    n_estimates: np.ndarray
    fallback: np.ndarray
    spread_deg: np.ndarray
    method: str
    outlier_deg: float


def angular_error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) angle in degrees between rows of two (N, 3) direction arrays (normalised here)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)))


def _count(value, name: str) -> int:
    if isinstance(value, bool) or int(value) != value or int(value) < 1:
        raise InputError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class NormalOptions:
    """The options of the normal estimators, checked on construction.

    Attributes
    ----------
    method : {"photometric", "paper"}
        See the module docstring (default ``"photometric"``).
    outlier_deg : float
        Outlier threshold across cameras, degrees (``OUTLIER_DEG`` = 15).
    min_cameras : int
        Cameras needed; fewer: the scan's normal, flagged (2).
    n_brightest : int
        ``"paper"``: samples interpolated per camera (4).
    min_cos : float
        ``"photometric"``: samples with ``n . wi`` at or below this are not used (0.2).
    iterations : int
        ``"photometric"``: Fresnel re-weighting passes (3).
    channel : {"chromatic", "mean", "red", "green", "blue"} or None
        The per-sample signal: ``"chromatic"`` (the default of
        ``"photometric"``) the specular-free diffuse shading of the dichromatic
        model (module docstring); ``"mean"`` (the default of ``"paper"``, whose
        brightest samples must include the highlight) the mean of ``fr_cos``
        over RGB; or one channel. None: the method's default.
    eta : float
        Relative index of refraction of the skin (``ETA_SKIN`` = 1.3).
    """

    method: str = "photometric"
    outlier_deg: float = OUTLIER_DEG
    min_cameras: int = 2
    n_brightest: int = 4
    min_cos: float = 0.2
    iterations: int = 3
    channel: str | None = None
    eta: float = ETA_SKIN

    def __post_init__(self):
        if self.method not in METHODS:
            raise InputError(f"method must be one of {METHODS}, got {self.method!r}")
        outlier_deg = float(self.outlier_deg)
        if not 0.0 < outlier_deg <= 180.0:
            raise InputError(f"outlier_deg must lie in (0, 180], got {outlier_deg}")
        min_cos = float(self.min_cos)
        if not -1.0 <= min_cos < 1.0:
            raise InputError(f"min_cos must lie in [-1, 1), got {min_cos}")
        if self.channel is not None and self.channel not in _CHANNELS:
            raise InputError(f"channel must be one of {tuple(_CHANNELS)}, got {self.channel!r}")
        eta = float(self.eta)
        if not (np.isfinite(eta) and eta > 0):
            raise InputError(f"eta must be finite and > 0, got {eta}")
        for name, value in (("outlier_deg", outlier_deg), ("min_cos", min_cos), ("eta", eta),
                            ("min_cameras", _count(self.min_cameras, "min_cameras")),
                            ("n_brightest", _count(self.n_brightest, "n_brightest")),
                            ("iterations", _count(self.iterations, "iterations"))):
            object.__setattr__(self, name, value)

    @property
    def channel_index(self) -> int:
        """The kernel's code of the signal: -2 chromatic, -1 the RGB mean, 0-2 one channel."""
        channel = self.channel or ("chromatic" if self.method == "photometric" else "mean")
        return _CHANNELS[channel]


def estimate_normals(store: LumitexelStore, options: NormalOptions | None = None, /, **overrides) -> NormalResult:
    """Object-space normals of every surfel of a lumitexel store (PAPER.md §3).

    Parameters
    ----------
    store : LumitexelStore
    options : NormalOptions, optional
        Default ``NormalOptions()``.
    **overrides
        Fields of :class:`NormalOptions` to change, e.g. ``method="paper"``.

    Returns
    -------
    NormalResult
    """
    if not isinstance(store, LumitexelStore):
        raise InputError(f"estimate_normals needs a LumitexelStore, got {type(store).__name__}")
    opts = options_with(NormalOptions, options, overrides)
    n = store.n_surfels
    out = NormalResult(normal=store.surfels.normal.copy(), n_cameras=np.zeros(n, np.int64),
                       n_estimates=np.zeros(n, np.int64), fallback=np.ones(n, bool),
                       spread_deg=np.full(n, np.nan), method=opts.method, outlier_deg=opts.outlier_deg)
    for tile in store.tiles():
        r = normals_from_tile(tile, opts)
        s = slice(tile.start, tile.stop)
        out.normal[s], out.n_cameras[s], out.n_estimates[s] = r.normal, r.n_cameras, r.n_estimates
        out.fallback[s], out.spread_deg[s] = r.fallback, r.spread_deg
    return out


def normals_from_tile(tile: LumitexelTile, options: NormalOptions | None = None, /, **overrides) -> NormalResult:
    """The normals of one tile's surfels (the options of :func:`estimate_normals`)."""
    if not isinstance(tile, LumitexelTile):
        raise InputError(f"normals_from_tile needs a LumitexelTile, got {type(tile).__name__}")
    opts = options_with(NormalOptions, options, overrides)
    ch = opts.channel_index
    fr = np.asarray(tile.fr_cos, dtype=np.float64)
    if ch == -2:
        y = _specular_free(np.asarray(tile.offsets, np.int64), fr)
    elif ch == -1:
        y = fr.mean(axis=1)
    else:
        y = fr[:, ch].copy()
    n = tile.n_surfels
    normal = np.ascontiguousarray(tile.normal, dtype=np.float64).copy()
    n_cam = np.zeros(n, np.int64)
    n_est = np.zeros(n, np.int64)
    fallback = np.ones(n, np.bool_)
    spread = np.full(n, np.nan)
    _normals_kernel(np.asarray(tile.offsets, np.int64), np.asarray(tile.camera, np.int64), y,
                    np.ascontiguousarray(tile.wi), np.ascontiguousarray(tile.wo),
                    np.ascontiguousarray(tile.normal, dtype=np.float64), opts.method == "paper", opts.n_brightest,
                    opts.min_cos, opts.iterations, opts.eta, np.cos(np.radians(opts.outlier_deg)), opts.min_cameras,
                    normal, n_cam, n_est, fallback, spread)
    return NormalResult(normal=normal, n_cameras=n_cam, n_estimates=n_est, fallback=fallback, spread_deg=spread,
                        method=opts.method, outlier_deg=opts.outlier_deg)


@numba.njit(cache=True)
def _specular_free(offsets, fr):  # pragma: no cover - numba kernel
    """Per sample, the diffuse shading free of the white surface term (dichromatic model, module docstring).

    ``fr_c = D rho_c + S``: the projection of the sample's centred colour
    ``fr - mean_c(fr)`` on the lumitexel's centred colour direction ``u``
    (from the channel-wise median of its samples) removes ``S`` exactly and
    is proportional to ``D``. A grey lumitexel (chroma below ``MIN_CHROMA``)
    keeps the RGB mean.
    """
    y = np.empty(fr.shape[0])
    for j in range(offsets.shape[0] - 1):
        lo, hi = offsets[j], offsets[j + 1]
        if hi == lo:
            continue
        med = np.empty(3)
        for c in range(3):
            med[c] = np.median(fr[lo:hi, c])
        mbar = (med[0] + med[1] + med[2]) / 3.0
        u0, u1, u2 = med[0] - mbar, med[1] - mbar, med[2] - mbar
        length = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        grey = not (mbar > 0.0 and length >= MIN_CHROMA * mbar)
        if not grey:
            u0, u1, u2 = u0 / length, u1 / length, u2 / length
        for q in range(lo, hi):
            fbar = (fr[q, 0] + fr[q, 1] + fr[q, 2]) / 3.0
            if grey:
                y[q] = fbar
            else:
                y[q] = (fr[q, 0] - fbar) * u0 + (fr[q, 1] - fbar) * u1 + (fr[q, 2] - fbar) * u2
    return y


@numba.njit(cache=True)
def _paper_camera(y, wi, wo, lo, hi, k, n0, out):  # pragma: no cover - numba kernel
    """§6: half-way vector between the view and the brightness-weighted mean of the k brightest light directions."""
    m = hi - lo
    if m < k:
        return False
    order = np.argsort(-y[lo:hi])
    dx = dy = dz = 0.0
    for j in range(k):
        q = lo + order[j]
        w = max(y[q], 0.0)
        dx += w * wi[q, 0]
        dy += w * wi[q, 1]
        dz += w * wi[q, 2]
    d = np.sqrt(dx * dx + dy * dy + dz * dz)
    if d == 0.0:
        return False
    hx, hy, hz = dx / d + wo[lo, 0], dy / d + wo[lo, 1], dz / d + wo[lo, 2]
    h = np.sqrt(hx * hx + hy * hy + hz * hz)
    if h == 0.0:
        return False
    out[0], out[1], out[2] = hx / h, hy / h, hz / h
    return out[0] * n0[0] + out[1] * n0[1] + out[2] * n0[2] > 0.0


@numba.njit(cache=True)
def _photometric_camera(y, wi, lo, hi, min_cos, iterations, eta, n0, out):  # pragma: no cover - numba kernel
    """Fresnel-corrected Lambertian photometric stereo over one camera's samples (module docstring)."""
    nx, ny, nz = n0[0], n0[1], n0[2]
    for _ in range(iterations):
        a = np.zeros((3, 3))
        b = np.zeros(3)
        used = 0
        for q in range(lo, hi):
            c = wi[q, 0] * nx + wi[q, 1] * ny + wi[q, 2] * nz
            if c <= min_cos:
                continue
            t = y[q] / (1.0 - fr_dielectric_scalar(c, eta))
            for r in range(3):
                b[r] += wi[q, r] * t
                for s in range(3):
                    a[r, s] += wi[q, r] * wi[q, s]
            used += 1
        if used < 4:
            return False
        det = (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]) - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
               + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))
        tr = (a[0, 0] + a[1, 1] + a[2, 2]) / 3.0
        if not (tr > 0.0 and det / (tr * tr * tr) >= _MIN_RCOND):
            return False
        # Cramer's rule for the 3x3 normal equations a x = b
        x0 = (b[0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]) - a[0, 1] * (b[1] * a[2, 2] - a[1, 2] * b[2])
              + a[0, 2] * (b[1] * a[2, 1] - a[1, 1] * b[2])) / det
        x1 = (a[0, 0] * (b[1] * a[2, 2] - a[1, 2] * b[2]) - b[0] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
              + a[0, 2] * (a[1, 0] * b[2] - b[1] * a[2, 0])) / det
        x2 = (a[0, 0] * (a[1, 1] * b[2] - b[1] * a[2, 1]) - a[0, 1] * (a[1, 0] * b[2] - b[1] * a[2, 0])
              + b[0] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0])) / det
        length = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        if not (length > 0.0) or x0 * n0[0] + x1 * n0[1] + x2 * n0[2] <= 0.0:
            return False
        nx, ny, nz = x0 / length, x1 / length, x2 / length
    out[0], out[1], out[2] = nx, ny, nz
    return True


@numba.njit(cache=True)
def _normals_kernel(offsets, camera, y, wi, wo, n0, paper, k, min_cos, iterations, eta, cos_outlier, min_cameras,
                    normal, n_cam, n_est, fallback, spread):  # pragma: no cover - numba kernel
    """Per surfel: one normal per camera group (samples are sorted by camera), then the robust combination."""
    max_groups = 64
    est = np.empty((max_groups, 3))
    one = np.empty(3)
    for j in range(offsets.shape[0] - 1):
        lo, hi = offsets[j], offsets[j + 1]
        g = 0
        start = lo
        while start < hi:
            stop = start
            while stop < hi and camera[stop] == camera[start]:
                stop += 1
            if paper:
                ok = _paper_camera(y, wi, wo, start, stop, k, n0[j], one)
            else:
                ok = _photometric_camera(y, wi, start, stop, min_cos, iterations, eta, n0[j], one)
            if ok:
                if g == max_groups:
                    est = np.concatenate((est, np.empty((max_groups, 3))))
                    max_groups *= 2
                est[g] = one
                g += 1
            start = stop
        n_est[j] = g
        if g < min_cameras or g == 0:
            continue
        # robust centre: component-wise median, normalised
        med = np.empty(3)
        for c in range(3):
            med[c] = np.median(est[:g, c])
        length = np.sqrt(med[0] ** 2 + med[1] ** 2 + med[2] ** 2)
        if length == 0.0:
            continue
        med /= length
        sx = sy = sz = 0.0
        kept = 0
        for i in range(g):
            if est[i, 0] * med[0] + est[i, 1] * med[1] + est[i, 2] * med[2] >= cos_outlier:
                sx += est[i, 0]
                sy += est[i, 1]
                sz += est[i, 2]
                kept += 1
        if kept == 0:
            continue
        length = np.sqrt(sx * sx + sy * sy + sz * sz)
        if length == 0.0:
            continue
        nx, ny, nz = sx / length, sy / length, sz / length
        normal[j, 0], normal[j, 1], normal[j, 2] = nx, ny, nz
        n_cam[j] = kept
        fallback[j] = False
        acc = 0.0
        for i in range(g):
            c = est[i, 0] * med[0] + est[i, 1] * med[1] + est[i, 2] * med[2]
            if c >= cos_outlier:
                d = min(max(est[i, 0] * nx + est[i, 1] * ny + est[i, 2] * nz, -1.0), 1.0)
                acc += np.arccos(d) ** 2
        spread[j] = np.degrees(np.sqrt(acc / kept))


def refine_normals(tile: LumitexelTile, normal, surface_cos, *, eta: float = ETA_SKIN, min_cos: float = 0.2,
                   max_surface: float = 0.5, max_turn_deg: float = 10.0, iterations: int = 2) -> np.ndarray:
    """Normals of a tile's surfels re-estimated with a fitted surface term removed (module docstring).

    Parameters
    ----------
    tile : LumitexelTile
    normal : (n, 3) array_like
        The current unit normals of the tile's surfels (the frames ``surface_cos`` was evaluated in).
    surface_cos : (M,) array_like
        The fitted surface term ``Fr(eta, cos_i) fs(wi, wo) cos_i`` of every
        sample (units of ``tile.fr_cos``; 0 where not evaluated).
    eta : float, keyword-only
    min_cos : float, keyword-only
        Samples with ``n . wi`` or ``n . wo`` at or below this are left out (0.2).
    max_surface : float, keyword-only
        Samples whose surface term exceeds this fraction of the diffuse term are left out (0.5).
    max_turn_deg : float, keyword-only
        A new normal farther than this from ``normal`` is not trusted (10 deg).
    iterations : int, keyword-only
        Fresnel re-weighting passes (2).

    Returns
    -------
    (n, 3) float64 ndarray
        Unit normals (the input where no refinement was trusted).
    """
    if not isinstance(tile, LumitexelTile):
        raise InputError(f"refine_normals needs a LumitexelTile, got {type(tile).__name__}")
    nrm = np.asarray(normal, dtype=np.float64)
    if nrm.shape != (tile.n_surfels, 3) or not np.isfinite(nrm).all():
        raise InputError(f"normal must be a finite ({tile.n_surfels}, 3) array, got {nrm.shape}")
    s_cos = np.asarray(surface_cos, dtype=np.float64)
    if s_cos.shape != (tile.fr_cos.shape[0],) or not np.isfinite(s_cos).all():
        raise InputError(f"surface_cos must be a finite array of shape ({tile.fr_cos.shape[0]},)")
    min_cos, max_surface, max_turn_deg = float(min_cos), float(max_surface), float(max_turn_deg)
    if not (-1.0 <= min_cos < 1.0 and max_surface > 0 and 0 < max_turn_deg <= 180):
        raise InputError(f"need -1 <= min_cos < 1, max_surface > 0, 0 < max_turn_deg <= 180, got "
                         f"{min_cos}, {max_surface}, {max_turn_deg}")
    if isinstance(iterations, bool) or int(iterations) != iterations or int(iterations) < 1:
        raise InputError(f"iterations must be an integer >= 1, got {iterations!r}")
    return _refine_normals_kernel(tile, nrm / np.linalg.norm(nrm, axis=1, keepdims=True), s_cos, float(eta),
                                  min_cos, max_surface, max_turn_deg, int(iterations))


def _refine_normals_kernel(tile, nrm0, s_cos, eta, min_cos, max_surface, max_turn_deg, iterations):
    out = np.empty_like(nrm0)
    if tile.n_surfels:
        d = np.asarray(tile.fr_cos, dtype=np.float64).mean(axis=1) - s_cos  # the diffuse part, fr_cos units
        parallel_for(_refine_normals_range, tile.n_surfels,
                     (np.ascontiguousarray(tile.offsets, dtype=np.int64), np.ascontiguousarray(tile.wi),
                      np.ascontiguousarray(tile.wo), np.ascontiguousarray(nrm0), s_cos, d, eta, min_cos, max_surface,
                      np.cos(np.radians(max_turn_deg)), iterations, out), None, min_items=256)
    return out


@numba.njit(cache=True, nogil=True)
def _refine_normals_range(offsets, wi, wo, nrm0, s_cos, d, eta, min_cos, max_surface, cos_turn, iterations, out,
                          start, stop):  # pragma: no cover - numba kernel
    """Per surfel: photometric stereo on ``d = mean(fr_cos) - s_cos``, Fresnel re-weighted (module docstring).

    The samples are chosen once, at the current normal (where the surface
    term was evaluated): both cosines above ``min_cos``, ``d > 0`` and the
    surface term at most ``max_surface d``. With ``d_q = Ft_q (b . wi_q)``,
    ``b = (mean Rd / pi) n``, rows ``a_q = Ft_q wi_q`` (PAPER.md §3): ``b``
    solves the 3 x 3 normal equations; it is trusted when they are well
    conditioned (``det > 1e-3 (tr / 3)^3``) and it turns less than the limit.
    """
    for j in range(start, stop):
        lo, hi = offsets[j], offsets[j + 1]
        n0x, n0y, n0z = nrm0[j, 0], nrm0[j, 1], nrm0[j, 2]
        cx, cy, cz = n0x, n0y, n0z
        for _ in range(iterations):
            m00 = m01 = m02 = m11 = m12 = m22 = 0.0
            r0 = r1 = r2 = 0.0
            for q in range(lo, hi):
                ci0 = wi[q, 0] * n0x + wi[q, 1] * n0y + wi[q, 2] * n0z
                co0 = wo[q, 0] * n0x + wo[q, 1] * n0y + wo[q, 2] * n0z
                dq = d[q]
                if not (ci0 > min_cos and co0 > min_cos and dq > 0.0 and s_cos[q] <= max_surface * dq):
                    continue
                ci = wi[q, 0] * cx + wi[q, 1] * cy + wi[q, 2] * cz
                co = wo[q, 0] * cx + wo[q, 1] * cy + wo[q, 2] * cz
                ft = (1.0 - fr_dielectric_scalar(ci, eta)) * (1.0 - fr_dielectric_scalar(co, eta))
                a0, a1, a2 = ft * wi[q, 0], ft * wi[q, 1], ft * wi[q, 2]
                m00 += a0 * a0
                m01 += a0 * a1
                m02 += a0 * a2
                m11 += a1 * a1
                m12 += a1 * a2
                m22 += a2 * a2
                r0 += a0 * dq
                r1 += a1 * dq
                r2 += a2 * dq
            tr = m00 + m11 + m22
            c00 = m11 * m22 - m12 * m12
            c01 = m02 * m12 - m01 * m22
            c02 = m01 * m12 - m02 * m11
            det = m00 * c00 + m01 * c01 + m02 * c02
            ok = False
            if tr > 0.0 and det > 1e-3 * (tr / 3.0) ** 3:
                c11 = m00 * m22 - m02 * m02
                c12 = m01 * m02 - m00 * m12
                c22 = m00 * m11 - m01 * m01
                bx = (c00 * r0 + c01 * r1 + c02 * r2) / det  # the adjugate (symmetric M) over the determinant
                by = (c01 * r0 + c11 * r1 + c12 * r2) / det
                bz = (c02 * r0 + c12 * r1 + c22 * r2) / det
                length = np.sqrt(bx * bx + by * by + bz * bz)
                if length > 0.0:
                    bx, by, bz = bx / length, by / length, bz / length
                    ok = bx * n0x + by * n0y + bz * n0z >= cos_turn
            if ok:
                cx, cy, cz = bx, by, bz
            else:
                cx, cy, cz = n0x, n0y, n0z
        out[j, 0], out[j, 1], out[j, 2] = cx, cy, cz
