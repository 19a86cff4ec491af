"""Surface BRDF fit: per-lumitexel non-negative least squares over a basis (PAPER.md §4).

Weyrich et al. 2006 (§7) express each surface point's interface reflection

    R_i = fr_i - Rd / pi                       (diffuse part removed by the caller)

as a non-negative combination of tabulated basis BRDFs ``b_k`` (already
convolved with the light's disk kernel, :func:`faceskin.model.brdf.disk_filter`):
with the cosine on the basis, ``M_ik = cos(theta_l,i) b_k(wi_i, wo_i)``, solve
``M x = R``, ``x >= 0`` -- in the paper's perceptual "cube-root" space after
taking the cube root of every element of ``M`` and ``R``.

The system this module builds (one per lumitexel, sample ``i``, basis ``k``)
--------------------------------------------------------------------------
With ``s_i = cos(theta_l,i) Fr(eta, cos(theta_l,i))`` (``Fr`` omitted when
``eta=None``), per-sample weights ``w_i`` and ``R_i`` in BRDF units (1/sr; the
cosine divided out, ``fr = L / E`` with ``E = I cos / d^2``):

* ``space="linear"``:    ``A_ik = sqrt(w_i) s_i b_k(wi_i, wo_i)``,
  ``y_i = sqrt(w_i) cos(theta_l,i) R_i``. The fit is ``R ≈ Fr sum_k x_k b_k``,
  i.e. ``fs = sum_k x_k b_k`` (ARCHITECTURE.md, linear space).
* ``space="cube-root"``: ``A_ik = sqrt(w_i) cbrt(s_i) t_k(wi_i, wo_i)`` with the
  cube-root tables ``t_k = b_k^(1/3)``, ``y_i = sqrt(w_i) cbrt(cos(theta_l,i) R_i)``
  (signed cube root: noise can make ``R_i < 0``). Because
  ``cbrt(s_i b_k) = cbrt(s_i) t_k`` the paper's "cube root of the elements"
  system is exactly ``cbrt(cos R_i) ≈ cbrt(s_i) sum_k x_k t_k``, i.e.
  ``R ≈ Fr (sum_k x_k t_k)^3``: the coefficients ``x`` are the
  :class:`~faceskin.model.skin.SkinModel`'s cube-root-space coefficients over
  tables that hold ``b^(1/3)`` (``fs = (sum_k c_k t_k)^3``), without any
  conversion. The residual is weighted by ``cbrt(s_i)``, the cube root of the
  paper's cosine weighting.

With ``cosine_in_data=True`` the caller's ``R_i`` already carries the cosine
(``L d^2 / I - cos Rd / pi``) and is not multiplied by it again. Samples with
``valid`` False, weight 0, or either direction at or below the horizon
(``z <= 0``) are left out. Trilinear gathers interpolate the stored tables of
the fit space, exactly as the model evaluates them
(:meth:`~faceskin.model.brdf.BRDFBasis.evaluate`).

The systems are solved by :func:`faceskin.fit.nnls.solve_rows` (the batched
NNLS of :mod:`faceskin.fit.nnls`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numba
import numpy as np

from faceskin._parallel import positive_int, resolve_workers
from faceskin.errors import InputError
from faceskin.fit.nnls import check_tolerance, gram, load_transposed, solve_rows
from faceskin.model.brdf import INTERPOLATIONS, SPACES, BRDFBasis
from faceskin.model.checks import as_real
from faceskin.model.fresnel import ETA_SKIN
from faceskin.model.skin import surface_brdf_scalar

__all__ = [
    "LumitexelFit",
    "fit_lumitexels",
    "LumitexelSystems",
    "fit_lumitexels_csr",
    "gram_systems",
    "lumitexel_systems",
    "iter_fit_lumitexels",
]

_FAST = {"reassoc", "contract"}  # numba fastmath flags of the sums (no NaN / Inf assumptions)


@numba.njit(cache=True, nogil=True, parallel=True)
def _sample_system(cos_i, refl, sqrt_w, eta, use_fresnel, cube, cosine_in_data, s, y):
    """Per-sample row scale ``s`` and right-hand side ``y`` of the fit system (module docstring)."""
    for q in numba.prange(cos_i.size):
        c = cos_i[q]
        sc = c * surface_brdf_scalar(1.0, c, eta, False, use_fresnel)  # the surface term per unit fs
        yq = refl[q] if cosine_in_data else c * refl[q]
        if cube:
            s[q] = sqrt_w[q] * np.cbrt(sc)
            y[q] = sqrt_w[q] * np.cbrt(yq)
        else:
            s[q] = sqrt_w[q] * sc
            y[q] = sqrt_w[q] * yq


@dataclass
class LumitexelFit:
    """Per-lumitexel fit of the surface BRDF over a basis (PAPER.md §4).

    Attributes
    ----------
    coeffs : (P, K) float64, >= 0
        Coefficients over the basis in ``space`` (the SkinModel's ``coeffs``
        for a basis stored in that space; module docstring).
    residual : (P,) float64
        ``||A x - y||`` of the fit system, in the fit space (cube-root space:
        units of (1/sr)^(1/3)); weighted by the sample weights.
    relative_residual : (P,) float64
        ``residual / ||y||`` (0 when ``y = 0``).
    condition : (P,) float64
        Condition estimate of the lumitexel's active columns (:class:`NNLSResult`).
    n_samples : (P,) int32
        Samples used.
    n_active : (P,) int32
        Positive coefficients.
    status : (P,) int8
        :data:`STATUS` codes.
    space : str
    names : tuple of str
        Basis BRDF names, one per column of ``coeffs``.
    """

    coeffs: np.ndarray
    residual: np.ndarray
    relative_residual: np.ndarray
    condition: np.ndarray
    n_samples: np.ndarray
    n_active: np.ndarray
    status: np.ndarray
    space: str
    names: tuple

    def badly_conditioned(self, *, max_condition: float = 1e6, min_samples: int = 20) -> np.ndarray:
        """(P,) bool: lumitexels to leave to the texture-space interpolation (PAPER.md §2).

        True where fewer than ``min_samples`` samples were used, the active
        columns' condition estimate exceeds ``max_condition``, or the solver
        did not converge (status 2, 3, 4).
        """
        return ((self.n_samples < int(min_samples)) | (self.condition > float(max_condition))
                | (self.status >= 2))

    @classmethod
    def concatenate(cls, parts) -> LumitexelFit:
        parts = list(parts)
        if not parts:
            raise InputError("no lumitexels were given")
        arrays = {name: np.concatenate([getattr(q, name) for q in parts])
                  for name in ("coeffs", "residual", "relative_residual", "condition", "n_samples", "n_active",
                               "status")}
        return cls(**arrays, space=parts[0].space, names=parts[0].names)


def _check_fit_options(basis, space, interpolation, eta):
    if not isinstance(basis, BRDFBasis):
        raise InputError(f"basis must be a BRDFBasis, got {type(basis).__name__}")
    if space not in SPACES:
        raise InputError(f"space must be one of {SPACES}, got {space!r}")
    if interpolation not in INTERPOLATIONS:
        raise InputError(f"interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}")
    if eta is not None:
        try:
            eta = float(eta)
        except (TypeError, ValueError):
            raise InputError(f"eta must be a number or None, got {eta!r}") from None
        if not (math.isfinite(eta) and eta > 0.0):
            raise InputError(f"eta must be finite and > 0, got {eta}")
    return basis.to_space(space), eta


def _check_samples(wi_v, wo_v, r_v, where: str) -> None:
    """The used samples' directions are finite unit vectors and their reflectance finite (InputError otherwise)."""
    flags = np.zeros(4)
    flags[0] = not (np.isfinite(wi_v).all() and np.isfinite(wo_v).all())
    flags[1] = not np.isfinite(r_v).all()
    for k, d in enumerate((wi_v, wo_v)):
        if d.shape[0] and not flags[0]:
            flags[2 + k] = np.abs(np.einsum("ij,ij->i", d, d) - 1.0).max()
    _raise_for_samples(flags, where)


@numba.njit(cache=True, nogil=True)
def _count_used_kernel(use, off, n_use):  # pragma: no cover - numba kernel
    """Samples to use of each CSR lumitexel."""
    for p in range(off.size - 1):
        c = 0
        for q in range(off[p], off[p + 1]):
            if use[q]:
                c += 1
        n_use[p] = c


@numba.njit(cache=True, nogil=True)
def _select_used_kernel(use, off, off_c, wi, wo, refl, rows, problem, wi_v, wo_v, r_v, flags):  # pragma: no cover
    """The used samples of CSR lumitexels, compacted in order, with the checks of :func:`_check_samples` in one pass.

    ``rows`` / ``problem``: each kept sample's index and lumitexel; ``flags``:
    [any non-finite direction, any non-finite reflectance, the largest
    ``| |d|^2 - 1 |`` of ``wi``, of ``wo``].
    """
    for p in range(off.size - 1):
        k = off_c[p]
        for q in range(off[p], off[p + 1]):
            if not use[q]:
                continue
            rows[k] = q
            problem[k] = p
            for d, src, dst in ((0, wi, wi_v), (1, wo, wo_v)):
                a0, a1, a2 = src[q, 0], src[q, 1], src[q, 2]
                dst[k, 0], dst[k, 1], dst[k, 2] = a0, a1, a2
                nrm = a0 * a0 + a1 * a1 + a2 * a2
                if not np.isfinite(nrm):
                    flags[0] = 1.0
                elif abs(nrm - 1.0) > flags[2 + d]:
                    flags[2 + d] = abs(nrm - 1.0)
            r = refl[q]
            r_v[k] = r
            if not np.isfinite(r):
                flags[1] = 1.0
            k += 1


def _raise_for_samples(flags, where: str) -> None:
    """The InputErrors of the used samples' checks, from ``flags`` (see :func:`_select_used_kernel`)."""
    if flags[0]:
        raise InputError(f"wi_local / wo_local{where} contain NaN or Inf in valid samples")
    if flags[1]:
        raise InputError(f"reflectance{where} contains NaN or Inf in valid samples")
    for k, name in enumerate(("wi_local", "wo_local")):
        if flags[2 + k] > 2e-3:
            raise InputError(f"{name}{where} must hold unit vectors (|d|^2 off by {flags[2 + k]:.3g})")


def _lumitexel_chunk(wi, wo, refl, valid, weights, where: str):
    """Validated chunk arrays and the flat list of the samples to use."""
    wi = as_real(wi, f"wi_local{where}")
    wo = as_real(wo, f"wo_local{where}")
    refl = as_real(refl, f"reflectance{where}")
    if refl.ndim != 2:
        raise InputError(f"reflectance{where} must have shape (P, n), got {refl.shape}")
    P, n = refl.shape
    if wi.shape != (P, n, 3) or wo.shape != (P, n, 3):
        raise InputError(f"wi_local and wo_local{where} must have shape {(P, n, 3)}, got {wi.shape}, {wo.shape}")
    use = np.ones((P, n), dtype=bool) if valid is None else np.asarray(valid)
    if use.shape != (P, n) or use.dtype != np.bool_:
        raise InputError(f"valid{where} must be a boolean array of shape {(P, n)}, got {use.dtype} {use.shape}")
    use = use & (wi[..., 2] > 0.0) & (wo[..., 2] > 0.0)
    sw = None
    if weights is not None:
        sw = as_real(weights, f"weights{where}")
        if sw.shape != (P, n):
            raise InputError(f"weights{where} must have shape {(P, n)}, got {sw.shape}")
        if not np.isfinite(sw[use]).all() or (sw[use] < 0).any():
            raise InputError(f"weights{where} must be finite and non-negative (in valid samples)")
        use &= sw > 0
    rows = np.flatnonzero(use.ravel())
    wi_v = wi.reshape(-1, 3)[rows]
    wo_v = wo.reshape(-1, 3)[rows]
    r_v = refl.ravel()[rows]
    _check_samples(wi_v, wo_v, r_v, where)
    sqrt_w = np.sqrt(sw.ravel()[rows]) if sw is not None else np.ones(rows.size)
    counts = use.sum(axis=1)
    off = np.zeros(P + 1, dtype=np.int64)
    np.cumsum(counts, out=off[1:])
    return wi_v, wo_v, r_v, sqrt_w, off


def _fit_chunk(basis, wi, wo, refl, valid, weights, *, space, interpolation, eta, cosine_in_data, tol, max_iter,
               workers, where="") -> LumitexelFit:
    wi_v, wo_v, r_v, sqrt_w, off = _lumitexel_chunk(wi, wo, refl, valid, weights, where)
    K = basis.n_basis
    T = basis.gather(wi_v, wo_v, interpolation=interpolation, workers=workers)  # (Nv, K) float32, fit space
    s = np.empty(r_v.size)
    y = np.empty(r_v.size)
    _sample_system(np.ascontiguousarray(wi_v[:, 2]), np.ascontiguousarray(r_v), sqrt_w,
                   1.0 if eta is None else eta, eta is not None, space == "cube-root", bool(cosine_in_data), s, y)
    res = solve_rows(T, np.empty(0, dtype=np.int64), s, y, off, K, tol, max_iter, workers, what=f"the gathered basis values{where}")
    counts = np.diff(off)
    y_norm = np.sqrt(np.bincount(np.repeat(np.arange(counts.size), counts), weights=y * y, minlength=counts.size))
    rel = np.divide(res.rnorm, y_norm, out=np.zeros_like(y_norm), where=y_norm > 0)
    return LumitexelFit(res.x, res.rnorm, rel, res.condition, res.n_samples, res.n_active, res.status, space,
                        basis.names)


def iter_fit_lumitexels(chunks, basis: BRDFBasis, *, space: str = "cube-root", interpolation: str = "trilinear",
                        eta: float | None = ETA_SKIN, cosine_in_data: bool = False, tol: float = 1e-10,
                        max_iter: int | None = None, workers=None) -> Iterator[LumitexelFit]:
    """Fit streamed batches of lumitexels; yields one :class:`LumitexelFit` per chunk.

    Parameters
    ----------
    chunks : iterable of tuples
        ``(wi_local, wo_local, reflectance, valid)`` or
        ``(wi_local, wo_local, reflectance, valid, weights)`` per chunk, with
        the shapes of :func:`fit_lumitexels` (``valid`` / ``weights`` may be
        None). Only one chunk and its gathers are in memory at a time.
    basis, space, interpolation, eta, cosine_in_data, tol, max_iter, workers
        As :func:`fit_lumitexels`.

    Yields
    ------
    LumitexelFit
    """
    workers = resolve_workers(workers)
    basis, eta = _check_fit_options(basis, space, interpolation, eta)
    tol, max_iter = check_tolerance(tol, max_iter, basis.n_basis)
    if not isinstance(chunks, Iterable):
        raise InputError(f"chunks must be an iterable of tuples, got {type(chunks).__name__}")
    for i, chunk in enumerate(chunks):
        if not isinstance(chunk, tuple) or len(chunk) not in (4, 5):
            raise InputError(f"chunk {i} must be a tuple (wi_local, wo_local, reflectance, valid[, weights])")
        wi, wo, refl, valid, weights = (*chunk, None)[:5]
        yield _fit_chunk(basis, wi, wo, refl, valid, weights, space=space, interpolation=interpolation, eta=eta,
                         cosine_in_data=cosine_in_data, tol=tol, max_iter=max_iter, workers=workers,
                         where=f" (chunk {i})")


def fit_lumitexels(wi_local, wo_local, reflectance, valid, basis: BRDFBasis, *, space: str = "cube-root",
                   interpolation: str = "trilinear", eta: float | None = ETA_SKIN, cosine_in_data: bool = False,
                   weights=None, chunk_size: int = 1024, tol: float = 1e-10, max_iter: int | None = None,
                   workers=None, progress=None) -> LumitexelFit:
    """Fit every lumitexel's interface reflection as a non-negative combination of basis BRDFs (PAPER.md §4).

    Builds each lumitexel's system from the basis gathers chunk by chunk (the
    ``(P, n, K)`` matrix never exists at once) and solves it with the batched
    NNLS of :func:`batched_nnls`.

    Parameters
    ----------
    wi_local, wo_local : (P, n, 3) array_like
        Unit directions to the light and to the camera in each surfel's local
        frame (normal +z), per sample. May be memory maps: only
        ``chunk_size`` lumitexels are read at a time.
    reflectance : (P, n) array_like, 1/sr
        Interface reflection ``R_i = fr_i - Rd / pi`` with ``fr = L / E``
        (BRDF units, cosine divided out; see ``cosine_in_data``).
    valid : (P, n) bool array_like or None
        Samples to use (None: all). Samples with ``wi_z <= 0`` or
        ``wo_z <= 0`` are always left out.
    basis : BRDFBasis
        The basis BRDFs, already convolved with the light's disk kernel
        (:func:`faceskin.model.brdf.disk_filter`); converted to ``space`` if
        stored in the other one.
    space : "cube-root" or "linear", keyword-only
        Fit space (module docstring): ``"cube-root"`` gives coefficients for
        ``fs = (sum_k c_k b_k^(1/3))^3``, ``"linear"`` for ``fs = sum_k c_k b_k``.
    interpolation : "trilinear" or "nearest", keyword-only
        Table lookup (:meth:`BRDFBasis.gather`).
    eta : float or None, keyword-only
        Relative index of refraction: the model columns carry
        ``Fr(eta, cos theta_l)`` (the SkinModel's ``f_skin = Fr fs``, PAPER.md
        §1). None: no Fresnel factor (the caller divided it out of ``R``, or
        the basis includes it).
    cosine_in_data : bool, keyword-only
        True when ``reflectance`` already carries ``cos(theta_l)``
        (``L d^2 / I - cos Rd / pi``, the paper's "not divided out" form).
    weights : (P, n) array_like, optional, keyword-only
        Non-negative per-sample weights of the squared residuals.
    chunk_size : int, keyword-only
        Lumitexels per chunk (memory ~ ``chunk_size * n * (K * 4 + 100)`` bytes).
    tol, max_iter, workers : keyword-only
        As :func:`batched_nnls`.
    progress : callable, optional, keyword-only
        Called as ``progress(done, total)`` after each chunk.

    Returns
    -------
    LumitexelFit
        ``coeffs`` (P, K), ``residual``, ``relative_residual``, ``condition``,
        ``n_samples``, ``n_active``, ``status``.

    Raises
    ------
    InputError
        Bad shapes, NaN / Inf in used samples, non-unit directions, bad options.
    """
    chunk_size = positive_int(chunk_size, "chunk_size")
    shape = np.shape(reflectance)
    if len(shape) != 2:
        raise InputError(f"reflectance must have shape (P, n), got {shape}")
    P = shape[0]
    if P == 0:
        raise InputError("no lumitexels were given (P = 0)")
    for name, arr in (("wi_local", wi_local), ("wo_local", wo_local)):
        if np.shape(arr) != (*shape, 3):
            raise InputError(f"{name} must have shape {(*shape, 3)}, got {np.shape(arr)}")

    def chunks():
        for p0 in range(0, P, chunk_size):
            p1 = min(P, p0 + chunk_size)
            yield (np.asarray(wi_local[p0:p1]), np.asarray(wo_local[p0:p1]), np.asarray(reflectance[p0:p1]),
                   None if valid is None else np.asarray(valid[p0:p1]),
                   None if weights is None else np.asarray(weights[p0:p1]))

    parts = []
    for part in iter_fit_lumitexels(chunks(), basis, space=space, interpolation=interpolation, eta=eta,
                                    cosine_in_data=cosine_in_data, tol=tol, max_iter=max_iter, workers=workers):
        parts.append(part)
        if progress is not None:
            progress(sum(q.coeffs.shape[0] for q in parts), P)
    return LumitexelFit.concatenate(parts)


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _gram_kernel(T, sc, y, off, G, b, yy):  # pragma: no cover - numba kernel
    """Per lumitexel p: ``G_p = A^T A``, ``b_p = A^T y`` and ``||y||^2``, ``A = sc[:, None] T`` on rows off[p]:off[p+1].

    The Gram matrix of ``[A, y]^T`` (``K + 1`` rows, padded to a multiple of
    4), loaded and formed by the NNLS's own kernels (:func:`load_transposed`,
    :func:`gram`: 4 x 4 register blocks, dot products over the samples);
    sequential sums, the same bits wherever it runs.
    """
    K = T.shape[1]
    kp = (K + 1 + 3) // 4 * 4
    n_max = 0
    for p in range(off.size - 1):
        n_max = max(n_max, off[p + 1] - off[p])
    At = np.zeros((kp, n_max))
    S = np.empty((kp, kp))
    every_row = np.empty(0, dtype=np.int64)  # sample q is row q of T
    for p in range(off.size - 1):
        n = off[p + 1] - off[p]
        load_transposed(T, every_row, sc, y, off[p], n, K, At[:, :n])
        gram(At[:, :n], S)
        for j in range(K):
            for m in range(j, K):
                G[p, j, m] = S[j, m]
                G[p, m, j] = S[j, m]
            b[p, j] = S[j, K]
        yy[p] = S[K, K]


def gram_systems(T, s, y, offsets) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``G_p = A_p^T A_p``, ``b_p = A_p^T y_p``, ``||y_p||^2`` of systems ``A_p = diag(s) T`` on CSR rows.

    The normal equations of the lumitexel systems that
    :func:`fit_lumitexels_csr` solves (``gram=True`` returns them), the data
    of the data-space NMF refit (:func:`faceskin.fit.basis.refit_basis_in_data_space`).
    ``T`` (M, K) float32 or float64 gathered basis rows, ``s``, ``y`` (M,),
    ``offsets`` (P + 1,). Returns ``G`` (P, K, K), ``b`` (P, K), ``yy`` (P,).
    """
    T = np.ascontiguousarray(T)
    off = np.ascontiguousarray(offsets, dtype=np.int64)
    P, K = off.size - 1, T.shape[1]
    G = np.zeros((P, K, K))
    b = np.zeros((P, K))
    yy = np.zeros(P)
    if P:
        _gram_kernel(T, np.ascontiguousarray(s, dtype=np.float64), np.ascontiguousarray(y, dtype=np.float64), off,
                     G, b, yy)
    return G, b, yy


def _check_csr(wi, wo, refl, offsets, valid):
    """Validated CSR sample arrays of :func:`fit_lumitexels_csr`."""
    wi = as_real(wi, "wi_local")
    wo = as_real(wo, "wo_local")
    refl = as_real(refl, "reflectance")
    off = np.asarray(offsets)
    if off.ndim != 1 or off.size < 2 or not np.issubdtype(off.dtype, np.integer):
        raise InputError(f"offsets must be a 1-D integer array of P + 1 >= 2 entries, got {off.dtype} {off.shape}")
    off = off.astype(np.int64)
    M = int(off[-1])
    if off[0] != 0 or (np.diff(off) < 0).any():
        raise InputError("offsets must start at 0 and never decrease")
    if refl.shape != (M,) or wi.shape != (M, 3) or wo.shape != (M, 3):
        raise InputError(f"reflectance, wi_local, wo_local must have shapes {(M,)}, {(M, 3)}, {(M, 3)} "
                         f"(offsets[-1] = {M}), got {refl.shape}, {wi.shape}, {wo.shape}")
    use = np.ones(M, dtype=bool) if valid is None else np.asarray(valid)
    if use.shape != (M,) or use.dtype != np.bool_:
        raise InputError(f"valid must be a boolean array of shape {(M,)}, got {use.dtype} {use.shape}")
    return wi, wo, refl, off, use & (wi[:, 2] > 0.0) & (wo[:, 2] > 0.0)


@dataclass
class LumitexelSystems:
    """The fit systems of a batch of lumitexels, gathered once: solve them for any subset of the basis columns.

    Row ``q`` of lumitexel ``p`` (``offsets[p] <= q < offsets[p + 1]``) is
    ``A_q = s_q T_q`` with right-hand side ``y_q`` (module docstring); it is
    sample ``rows[q]`` of the caller's arrays. Gathering (the half/difference
    coordinates and the eight table rows of a trilinear lookup) is the costly
    part of building a system, so several bases are gathered as the columns of
    one table and solved column group by column group
    (:func:`faceskin.fit.pipeline.fit_capture` fits every k of Figure 7 this way).

    Attributes
    ----------
    T : (M, K) float32 gathered basis values (fit space)
    s, y : (M,) float64 row scales and right-hand sides
    offsets : (P + 1,) int64
    rows : (M,) int64 sample index in the caller's arrays
    problem : (M,) int64 lumitexel of each row
    space : str
    names : tuple of str, the basis's names (one per column of ``T``)
    """

    T: np.ndarray
    s: np.ndarray
    y: np.ndarray
    offsets: np.ndarray
    rows: np.ndarray
    problem: np.ndarray
    space: str
    names: tuple

    @property
    def n_problems(self) -> int:
        return int(self.offsets.size - 1)

    def _columns(self, columns):
        if columns is None:
            return self.T, self.names
        c0, c1 = columns
        return np.ascontiguousarray(self.T[:, c0:c1]), self.names[c0:c1]

    def solve(self, columns: tuple[int, int] | None = None, *, tol: float = 1e-10, max_iter: int | None = None,
              workers=None) -> LumitexelFit:
        """Batched NNLS of every system over columns ``c0:c1`` of ``T`` (None: all)."""
        T, names = self._columns(columns)
        K = T.shape[1]
        tol, max_iter = check_tolerance(tol, max_iter, K)
        res = solve_rows(T, np.empty(0, dtype=np.int64), self.s, self.y, self.offsets, K, tol, max_iter,
                          resolve_workers(workers), what="the gathered basis values")
        y_norm = np.sqrt(np.bincount(self.problem, weights=self.y * self.y, minlength=self.n_problems))
        rel = np.divide(res.rnorm, y_norm, out=np.zeros_like(y_norm), where=y_norm > 0)
        return LumitexelFit(res.x, res.rnorm, rel, res.condition, res.n_samples, res.n_active, res.status,
                            self.space, names)

    def gram(self, columns: tuple[int, int] | None = None):
        """The systems' normal equations over columns ``c0:c1`` (:func:`gram_systems`)."""
        return gram_systems(self._columns(columns)[0], self.s, self.y, self.offsets)

    def surface(self, coeffs, columns: tuple[int, int] | None = None) -> np.ndarray:
        """(M,) ``fs`` of each row's lumitexel: ``sum_k c_k t_k`` (linear) or its cube (cube-root), 1/sr.

        ``coeffs`` (P, k) over the columns ``c0:c1``; NaN counts as 0. The
        same BRDF as :meth:`faceskin.model.brdf.BRDFBasis.evaluate` from the
        gathered (float32) values.
        """
        T, _ = self._columns(columns)
        c = np.nan_to_num(np.asarray(coeffs, dtype=np.float64), nan=0.0)
        if c.shape != (self.n_problems, T.shape[1]):
            raise InputError(f"coeffs must have shape {(self.n_problems, T.shape[1])}, got {c.shape}")
        v = np.einsum("ij,ij->i", T, c[self.problem].astype(np.float32), dtype=np.float64)
        return v * v * v if self.space == "cube-root" else v


def lumitexel_systems(wi_local, wo_local, reflectance, offsets, basis: BRDFBasis, *, valid=None,
                      space: str = "cube-root", interpolation: str = "trilinear", eta: float | None = ETA_SKIN,
                      cosine_in_data: bool = False, workers=None, where: str = "") -> LumitexelSystems:
    """The fit systems of lumitexels whose samples are in CSR order (lumitexel ``p``: ``offsets[p]:offsets[p+1]``).

    The layout of a lumitexel tile (:class:`faceskin.model.lumitexel.LumitexelTile`,
    :class:`faceskin.fit.diffuse.InterfaceReflection`), without padding.
    Arguments as :func:`fit_lumitexels` (``wi_local``, ``wo_local`` (M, 3),
    ``reflectance`` (M,), ``valid`` (M,) bool). Samples with ``valid``
    False or a direction at or below the horizon are left out.
    """
    workers = resolve_workers(workers)
    basis, eta = _check_fit_options(basis, space, interpolation, eta)
    wi, wo, refl, off, use = _check_csr(wi_local, wo_local, reflectance, offsets, valid)
    n_use = np.zeros(off.size - 1, dtype=np.int64)
    _count_used_kernel(use, off, n_use)
    off_c = np.zeros(off.size, dtype=np.int64)
    np.cumsum(n_use, out=off_c[1:])
    m = int(off_c[-1])
    rows, problem = np.empty(m, dtype=np.int64), np.empty(m, dtype=np.int64)
    wi_v, wo_v, r_v = np.empty((m, 3)), np.empty((m, 3)), np.empty(m)
    flags = np.zeros(4)  # non-finite direction, non-finite reflectance, largest | |d|^2 - 1 | of wi, of wo
    _select_used_kernel(use, off, off_c, wi, wo, refl, rows, problem, wi_v, wo_v, r_v, flags)
    _raise_for_samples(flags, where)
    T = basis.gather(wi_v, wo_v, interpolation=interpolation, workers=workers)
    s = np.empty(rows.size)
    y = np.empty(rows.size)
    _sample_system(np.ascontiguousarray(wi_v[:, 2]), np.ascontiguousarray(r_v), np.ones(rows.size),
                   1.0 if eta is None else eta, eta is not None, space == "cube-root", bool(cosine_in_data), s, y)
    return LumitexelSystems(T=T, s=s, y=y, offsets=off_c, rows=rows, problem=problem, space=space, names=basis.names)


def fit_lumitexels_csr(wi_local, wo_local, reflectance, offsets, basis: BRDFBasis, *, valid=None,
                       space: str = "cube-root", interpolation: str = "trilinear", eta: float | None = ETA_SKIN,
                       cosine_in_data: bool = False, chunk_size: int = 2048, tol: float = 1e-10,
                       max_iter: int | None = None, workers=None, gram: bool = False):
    """:func:`fit_lumitexels` on samples in CSR order (:func:`lumitexel_systems`), ``chunk_size`` lumitexels at a time.

    Memory is ``~ M (K * 4 + 100)`` bytes for the ``M`` samples of one chunk.
    Same systems, same solver, same results bit for bit as
    :func:`fit_lumitexels` on the padded layout. ``gram=True`` also returns
    the systems' normal equations ``(G, b, yy)`` (:func:`gram_systems`).
    """
    chunk_size = positive_int(chunk_size, "chunk_size")
    check_tolerance(tol, max_iter, getattr(basis, "n_basis", 1))
    off = np.asarray(offsets)
    if off.ndim != 1 or off.size < 2:
        raise InputError(f"offsets must be a 1-D integer array of P + 1 >= 2 entries, got shape {off.shape}")
    P = off.size - 1
    parts, grams = [], []
    for p0 in range(0, P, chunk_size):
        p1 = min(P, p0 + chunk_size)
        lo, hi = int(off[p0]), int(off[p1])
        sys_ = lumitexel_systems(np.asarray(wi_local)[lo:hi], np.asarray(wo_local)[lo:hi],
                                 np.asarray(reflectance)[lo:hi], np.asarray(off[p0:p1 + 1]) - lo, basis,
                                 valid=None if valid is None else np.asarray(valid)[lo:hi], space=space,
                                 interpolation=interpolation, eta=eta, cosine_in_data=cosine_in_data,
                                 workers=workers, where=f" (lumitexels {p0}:{p1})")
        parts.append(sys_.solve(tol=tol, max_iter=max_iter, workers=workers))
        if gram:
            grams.append(sys_.gram())
    fit = LumitexelFit.concatenate(parts)
    if not gram:
        return fit
    return fit, tuple(np.concatenate([g[i] for g in grams]) for i in range(3))
