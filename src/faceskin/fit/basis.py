"""A small per-face BRDF basis by NMF of the fitted coefficients (PAPER.md §4, Weyrich et al. 2006 §7).

Every surface point's coefficient vector ``x_p`` over the ``K`` = 59 basis
BRDFs (:func:`faceskin.fit.specular.fit_lumitexels`) is factored as

    X ≈ W H,   X (P, K) >= 0,   W (P, k) >= 0,   H (k, K) >= 0,

with non-negative matrix factorisation (scikit-learn's coordinate-descent
NMF, Frobenius loss, ``init="nndsvda"``, a fixed ``random_state``). The rows
of ``H`` define ``k`` new basis BRDFs (the paper: typically 4 per face), and
every point is refitted by NNLS against them.

The NMF basis tables, and why the space is preserved
----------------------------------------------------
The fit space's model is linear in its stored tables ``t_K``: ``fs = sum_K
x_K b_K`` (linear, ``t = b``) or ``fs = (sum_K x_K t_K)^3`` with ``t_K =
b_K^(1/3)`` (cube-root; ARCHITECTURE.md "The model"). Substituting
``x ≈ W H``:

    sum_K x_K t_K ≈ sum_j W_j (sum_K H_jK t_K) = sum_j W_j t'_j,   t'_j = sum_K H_jK t_K,

so the new tables are the same linear combination of the stored tables in
either space: ``b'_j = sum_K H_jK b_K`` (linear) and ``t'_j = sum_K H_jK
b_K^(1/3)`` (cube-root; the NMF basis BRDF itself is ``t'^3``). The model
keeps its form and its space; nothing is cubed or cube-rooted. In the fit
system the columns are ``cbrt(s_i) t_K`` (or ``s_i b_K``), also linear in the
tables, so the refit matrix is exactly ``A H^T`` (up to float32 rounding of
the combined tables and trilinear interpolation, which is linear in the table
values): the refit optimum lies between the full fit's objective and the
objective at ``x = W_p H`` (the bound the tests check). Each row of ``H`` is
scaled to unit sum (``W`` scaled inversely), so every new table is a
weighted average of the originals and keeps their magnitude.

Build the tables from the *disk-filtered* basis for the refit (the same
columns as the first fit) and from the unfiltered basis for the SkinModel
that is rendered (:func:`nmf_basis` takes either; in the linear space the
disk filter commutes with the combination).

Choosing ``k``
--------------
:func:`nmf_error_curve` gives the relative reconstruction error
``||X - W H||_F / ||X||_F`` against ``k`` (the paper's Figure 15);
:func:`choose_k` picks the smallest ``k`` whose error is within ``tol`` of the
best on the curve (``rule="within-tol"``), or the elbow (``rule="elbow"``:
largest distance below the chord from the first to the last point, both axes
normalised to [0, 1]).
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass

import numpy as np

from faceskin.errors import InputError
from faceskin.fit.specular import LumitexelFit, fit_lumitexels
from faceskin.model.brdf import N_SAMPLES, SPACES, BRDFBasis

__all__ = [
    "NMFCurve",
    "NMFFactors",
    "choose_k",
    "nmf",
    "nmf_basis",
    "nmf_error_curve",
    "plot_error_curve",
    "refit",
]

_TABLE_ROWS = 1 << 17  # rows per block when combining tables (keeps temporaries ~ 30 MB)


@dataclass
class NMFFactors:
    """One NMF ``X ≈ W H``.

    Attributes
    ----------
    W : (P, k) float64, >= 0
        Weights of the points the NMF was fitted on.
    H : (k, K) float64, >= 0
        NMF basis over the original basis BRDFs; rows sum to 1 (a zero row
        only for a component NMF left empty). Rows are ordered by decreasing
        total weight ``sum_p W_pj``.
    relative_error : float
        ``||X - W H||_F / ||X||_F`` on those points.
    n_iter : int
    converged : bool
        False when the iteration limit was reached before ``tol``.
    rows : (P,) int64
        Which rows of the input ``X`` were used (all, or a random subset).
    """

    W: np.ndarray
    H: np.ndarray
    relative_error: float
    n_iter: int
    converged: bool
    rows: np.ndarray

    @property
    def k(self) -> int:
        return int(self.H.shape[0])


@dataclass
class NMFCurve:
    """Reconstruction error against the number of NMF bases (Weyrich et al. 2006, Figure 15).

    Attributes
    ----------
    ks : (m,) int64, increasing
    relative_error : (m,) float64
    factors : tuple of NMFFactors, one per ``k``
    """

    ks: np.ndarray
    relative_error: np.ndarray
    factors: tuple


# ---------------------------------------------------------------- checks ---

def _as_coefficients(X) -> np.ndarray:
    try:
        X = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"X must be a real array: {exc}") from None
    if X.ndim != 2 or X.shape[0] < 1 or X.shape[1] < 1:
        raise InputError(f"X must have shape (P, K) with P, K >= 1, got {X.shape}")
    if not np.isfinite(X).all():
        raise InputError("X contains NaN or Inf")
    if (X < 0).any():
        raise InputError("X must be non-negative (NNLS coefficients)")
    if not (X > 0).any():
        raise InputError("X is all zeros: nothing to factor")
    return X


def _subsample(n_rows: int, max_points, seed) -> np.ndarray:
    if max_points is None or int(max_points) >= n_rows:
        return np.arange(n_rows, dtype=np.int64)
    m = int(max_points)
    if m < 1:
        raise InputError(f"max_points must be >= 1, got {max_points}")
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n_rows, m, replace=False)).astype(np.int64)


def _check_k(k, X: np.ndarray) -> int:
    try:
        k = int(k)
    except (TypeError, ValueError):
        raise InputError(f"k must be a positive integer, got {k!r}") from None
    if not 1 <= k <= min(X.shape):
        raise InputError(f"k must be in [1, min(P, K)] = [1, {min(X.shape)}], got {k}")
    return k


# ------------------------------------------------------------------- NMF ---

def _nmf_kernel(X: np.ndarray, k: int, seed: int, max_iter: int, tol: float):
    from sklearn.decomposition import NMF
    from sklearn.exceptions import ConvergenceWarning

    model = NMF(n_components=k, init="nndsvda", solver="cd", beta_loss="frobenius", tol=tol, max_iter=max_iter,
                random_state=seed)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        W = model.fit_transform(X)
    converged = not any(issubclass(w.category, ConvergenceWarning) for w in caught)
    H = model.components_.astype(np.float64)
    W = W.astype(np.float64)
    # scale: rows of H sum to 1 (W absorbs the scale); order by total weight
    scale = H.sum(axis=1)
    live = scale > 0
    H[live] /= scale[live, None]
    W[:, live] *= scale[live]
    W[:, ~live] = 0.0
    order = np.argsort(-W.sum(axis=0), kind="stable")
    return W[:, order], H[order], int(model.n_iter_), converged


def nmf(X, k: int, *, seed: int = 0, max_points: int | None = None, max_iter: int = 1000,
        tol: float = 1e-6) -> NMFFactors:
    """Non-negative factorisation ``X ≈ W H`` of per-point BRDF coefficients (PAPER.md §4).

    Parameters
    ----------
    X : (P, K) array_like, >= 0
        Coefficient vectors (rows: surface points; :attr:`LumitexelFit.coeffs`).
    k : int
        Number of NMF bases, ``1 <= k <= min(P, K)``.
    seed : int, keyword-only
        ``random_state`` of the NMF and of the subsampling: same seed, same bytes.
    max_points : int, optional, keyword-only
        Fit on this many random rows (the paper: 5,000 / 2,000 points per
        face); the others get their weights from :func:`refit`.
    max_iter, tol : keyword-only
        scikit-learn's coordinate-descent limits (relative change of the
        error between iterations).

    Returns
    -------
    NMFFactors

    Notes
    -----
    ``min_{W, H >= 0} ||X - W H||_F^2`` by cyclic coordinate descent (Cichocki
    & Phan 2009; scikit-learn's ``solver="cd"``), initialised by NNDSVDa
    (Boutsidis & Gallopoulos 2008). Coordinate descent reaches ~1e-5 relative
    error on exactly rank-k data where multiplicative updates stall near
    ~1e-3 in the same iteration budget.
    """
    X = _as_coefficients(X)
    rows = _subsample(X.shape[0], max_points, seed)
    Xs = X[rows]
    k = _check_k(k, Xs)
    max_iter = int(max_iter)
    if max_iter < 1:
        raise InputError(f"max_iter must be >= 1, got {max_iter}")
    tol = float(tol)
    if not tol > 0:
        raise InputError(f"tol must be > 0, got {tol}")
    W, H, n_iter, converged = _nmf_kernel(Xs, k, int(seed), max_iter, tol)
    err = float(np.linalg.norm(Xs - W @ H) / np.linalg.norm(Xs))
    return NMFFactors(W, H, err, n_iter, converged, rows)


def nmf_error_curve(X, ks, *, seed: int = 0, max_points: int | None = 5000, max_iter: int = 1000,
                    tol: float = 1e-6) -> NMFCurve:
    """Relative NMF reconstruction error for each number of bases in ``ks`` (Figure 15).

    Parameters
    ----------
    X : (P, K) array_like, >= 0
    ks : iterable of int
        Numbers of bases (sorted, duplicates removed).
    seed, max_points, max_iter, tol : keyword-only
        As :func:`nmf`; every ``k`` uses the same points (default: 5,000
        random points, as the paper's dataset A).

    Returns
    -------
    NMFCurve
    """
    X = _as_coefficients(X)
    try:
        ks = sorted({int(k) for k in ks})
    except (TypeError, ValueError):
        raise InputError(f"ks must be integers, got {ks!r}") from None
    if not ks:
        raise InputError("ks is empty")
    rows = _subsample(X.shape[0], max_points, seed)
    Xs = X[rows]
    factors = []
    for k in ks:
        f = nmf(Xs, k, seed=seed, max_iter=max_iter, tol=tol)
        f.rows = rows
        factors.append(f)
    return NMFCurve(np.array(ks, dtype=np.int64), np.array([f.relative_error for f in factors]), tuple(factors))


def choose_k(curve: NMFCurve, *, tol: float = 0.01, rule: str = "within-tol") -> int:
    """Number of NMF bases from an error curve.

    Parameters
    ----------
    curve : NMFCurve
    tol : float, keyword-only
        ``rule="within-tol"``: the smallest ``k`` with
        ``error(k) <= min_k error + tol`` (absolute, in units of relative
        error: 0.01 = one percent of ``||X||_F``).
    rule : "within-tol" or "elbow", keyword-only
        ``"elbow"``: the ``k`` farthest below the chord joining the curve's
        first and last points, both axes scaled to [0, 1] (the "knee"); ties
        go to the smaller ``k``. Needs at least three points.

    Returns
    -------
    int
    """
    ks = np.asarray(curve.ks)
    err = np.asarray(curve.relative_error, dtype=np.float64)
    if ks.size == 0 or ks.size != err.size:
        raise InputError("curve has no points or mismatched ks / errors")
    if rule == "within-tol":
        tol = float(tol)
        if not (tol >= 0 and math.isfinite(tol)):
            raise InputError(f"tol must be finite and >= 0, got {tol}")
        return int(ks[np.flatnonzero(err <= err.min() + tol)[0]])
    if rule == "elbow":
        if ks.size < 3:
            raise InputError("the elbow rule needs at least three points on the curve")
        x = (ks - ks[0]) / (ks[-1] - ks[0])
        span = err[0] - err[-1]
        y = (err - err[-1]) / span if span > 0 else np.zeros_like(err)
        # chord from (0, 1) to (1, 0): y = 1 - x; distance below it
        below = (1.0 - x) - y
        return int(ks[int(np.argmax(below))])
    raise InputError(f"rule must be 'within-tol' or 'elbow', got {rule!r}")


def plot_error_curve(curve: NMFCurve, out_png, *, chosen_k: int | None = None, title: str | None = None,
                     label: str = "coefficients") -> None:
    """Write a PNG of relative reconstruction error against the number of NMF bases (Figure 15).

    Parameters
    ----------
    curve : NMFCurve
    out_png : str or os.PathLike
        Output file, written atomically.
    chosen_k : int, optional, keyword-only
        Marked with a vertical line.
    title : str, optional, keyword-only
    label : str, keyword-only
        Legend entry of the curve.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from faceskin.io._atomic import atomic_file

    fig = Figure(figsize=(5.0, 3.6), dpi=120, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(curve.ks, curve.relative_error, "o-", color="tab:blue", label=label)
    if chosen_k is not None:
        ax.axvline(int(chosen_k), color="tab:red", ls="--", lw=1, label=f"chosen k = {int(chosen_k)}")
    ax.set_xlabel("number of NMF basis BRDFs k")
    ax.set_ylabel(r"relative error $\|X - WH\|_F / \|X\|_F$")
    ax.set_ylim(bottom=0.0)
    ax.set_xticks(curve.ks if len(curve.ks) <= 16 else curve.ks[:: max(1, len(curve.ks) // 12)])
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or "NMF reconstruction error (cf. Weyrich et al. 2006, Fig. 15)", fontsize=9)
    fig.tight_layout()
    with atomic_file(out_png) as tmp:
        fig.savefig(os.fspath(tmp), format="png", facecolor="white")


# ------------------------------------------------------------ new tables ---

def nmf_basis(H, basis: BRDFBasis, *, prefix: str = "nmf") -> BRDFBasis:
    """Tables of the NMF basis BRDFs: ``t'_j = sum_K H_jK t_K`` in the basis's own space (module docstring).

    Parameters
    ----------
    H : (k, K) array_like, >= 0
        NMF basis (:attr:`NMFFactors.H`), over the BRDFs of ``basis``.
    basis : BRDFBasis
        The original tables, stored in the fit space that produced the
        coefficients (disk-filtered for a refit, unfiltered for the model).
    prefix : str, keyword-only
        Names ``prefix0``, ``prefix1``, ...

    Returns
    -------
    BRDFBasis
        ``(1458000, k)`` float32 tables in ``basis.space``; ``metadata``
        records ``H`` and the source names.
    """
    if not isinstance(basis, BRDFBasis):
        raise InputError(f"basis must be a BRDFBasis, got {type(basis).__name__}")
    try:
        H = np.asarray(H, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"H must be a real array: {exc}") from None
    if H.ndim != 2 or H.shape[1] != basis.n_basis or H.shape[0] < 1:
        raise InputError(f"H must have shape (k, {basis.n_basis}) to match the basis, got {H.shape}")
    if not np.isfinite(H).all() or (H < 0).any():
        raise InputError("H must be finite and non-negative")
    out = np.empty((N_SAMPLES, H.shape[0]), dtype=np.float32)
    Ht = np.ascontiguousarray(H.T.astype(np.float32))
    for r0 in range(0, N_SAMPLES, _TABLE_ROWS):
        r1 = min(N_SAMPLES, r0 + _TABLE_ROWS)
        np.matmul(basis.tables[r0:r1], Ht, out=out[r0:r1])
    np.maximum(out, 0.0, out=out)  # float32 rounding of sums of non-negative terms stays >= 0; -0.0 -> 0
    meta = {"nmf_H": H.tolist(), "nmf_source_names": list(basis.names),
            "nmf_source_metadata_keys": sorted(basis.metadata)}
    if "disk_filter_sr" in basis.metadata:
        meta["disk_filter_sr"] = list(basis.metadata["disk_filter_sr"])
    return BRDFBasis(out, tuple(f"{prefix}{j}" for j in range(H.shape[0])), basis.space, meta)


def refit(wi_local, wo_local, reflectance, valid, basis: BRDFBasis, H, *, space: str = "cube-root",
          **fit_options) -> tuple[BRDFBasis, LumitexelFit]:
    """Refit every lumitexel by NNLS against the ``k`` NMF basis BRDFs (PAPER.md §4).

    Parameters
    ----------
    wi_local, wo_local, reflectance, valid
        The lumitexels, as :func:`faceskin.fit.specular.fit_lumitexels`.
    basis : BRDFBasis
        The (disk-filtered) basis the coefficients were fitted over;
        converted to ``space`` first if stored in the other one.
    H : (k, K) array_like
        NMF basis over ``basis`` (:attr:`NMFFactors.H`).
    space : "cube-root" or "linear", keyword-only
        The fit space of the coefficients that were factored.
    **fit_options
        Keyword options of :func:`~faceskin.fit.specular.fit_lumitexels`
        (``interpolation``, ``eta``, ``cosine_in_data``, ``weights``,
        ``chunk_size``, ``tol``, ``max_iter``, ``workers``, ``progress``).

    Returns
    -------
    nmf_fit_basis : BRDFBasis
        The ``k`` combined tables used (names ``nmf0..``).
    fit : LumitexelFit
        ``coeffs`` (P, k): the per-point weights over them.
    """
    if not isinstance(basis, BRDFBasis):
        raise InputError(f"basis must be a BRDFBasis, got {type(basis).__name__}")
    if space not in SPACES:
        raise InputError(f"space must be one of {SPACES}, got {space!r}")
    small = nmf_basis(H, basis.to_space(space))
    fit = fit_lumitexels(wi_local, wo_local, reflectance, valid, small, space=space, **fit_options)
    return small, fit
