"""``fit_capture``: a CaptureBundle to a SkinModel, the chain of PAPER.md §2-5.

Stages: lumitexels (texture surfels at the bake resolution) -> fine normals
-> stable-minimum albedo -> interface reflection -> batched NNLS over the
disk-filtered basis (cube-root space by default) -> NMF of the coefficients
(k given, or chosen from the error curve) -> its basis refitted against the
data -> refit against the NMF basis -> albedo and normals refined against the
fitted surface term -> refit again -> translucency from the contact sensor ->
bake into uv maps. ``fit`` never
reads ``ground_truth/``.

Held-out lights and cameras (for relighting tests) are removed from the
capture before the fit (:func:`subset_capture`).

Beside the paper (options, measured)
------------------------------------
After the coefficient NMF its basis ``H`` is refitted against the data
itself (``nmf_data_iters``, ``nmf_data_points``): the Gram matrices of the
cube-root-space systems of 4,000 random well-conditioned lumitexels are
gathered in one tile pass (:func:`_gram_tile`, through ``map_tiles``), then
``H`` and the weights are alternated 50 times
(:func:`faceskin.fit.basis.refit_basis_in_data_space`). After the NMF refit
the albedo is re-estimated by least squares with the fitted surface term
removed (``refine_albedo``, :func:`faceskin.fit.diffuse.refine_albedo`), the
normals are re-estimated by photometric stereo on the RGB mean with that
surface term removed (``refine_normals``,
:func:`faceskin.fit.normals.refine_normals`, in the same tile pass; the
albedo is refined against the new normals), and the NMF coefficients are
refitted against both; lumitexels whose surface term breaks the energy
bound (``max_albedo``) are flagged and filled. The full-basis model keeps
the stable-minimum albedo and the photometric normals its coefficients were
fitted against. Measured on the demo capture (16 cameras x 150 lights at
256^2, default basis, 10 lights and one camera held out, relative RMSE on
skin pixels of held-out lights / held-out camera; the ground truth itself
1.6 / 1.6 %; full basis 4.35 / 4.98 % throughout):

    measured on an earlier state of the code (this table before 2026-12-15):
    paper's chain (stable minimum)         NMF-4 7.0 % / 4.1 %
    + least-squares albedo refinement      NMF-4 6.4 % / 3.8 %
    NMF weighted by the BRDFs' RMS         NMF-4 6.7 % / 3.8 %   (no gain: not kept)
    NMF on all 60k lumitexels, not 5,000   NMF-4 6.43 % vs 6.36 % (no gain: not kept)
    linear fit space instead of cube-root  NMF-4 27 % / 104 %    (sharp lobes extrapolate)
    measured now (2026-12-15):
    stable minimum + albedo refinement     NMF-4 5.30 % / 5.82 %  (NMF / full residual 1.031)
    + H refitted in data space, 5,000 pts, 8 alternations        NMF-4 4.90 % / 5.22 %  (residual 1.013)
      20,000 points, 25 alternations                             NMF-4 4.70 % / 4.98 %
      4,000 points, 50 alternations, extrapolated (kept)          NMF-4 4.53 % / 4.98 %  (residual 1.011)
      10,000 points, 50 alternations                             NMF-4 4.52 % / 4.97 %  (+25 s: not kept)
      refitted again after the albedo refinement                 NMF-4 4.42 % / 5.07 %  (not kept)
      max_albedo 2.0 instead of 1.5                              NMF-4 4.51 % / 4.98 %  (no gain: not kept)
    + normals refined against the fitted surface term (kept)     NMF-4 3.87 % / 4.08 %
      (normal error median / p95: 0.72 / 5.0 deg -> 0.58 / 3.5 deg; albedo median
      0.56 / 0.68 / 0.83 %; 82 lumitexels flagged by the energy bound, 38 before)
    + untrusted lumitexels keep the scan's normal (normal_fill="scan", kept;
      the paper's push-pull fill from the neighbours is "interpolate")
                                                                 NMF-4 3.84 % / 4.08 %  (full 4.32 / 4.99 %)
      on the demo's real head scan capture (16 x 150 at 128^2):  NMF-4 12.83 % / 9.21 % -> 8.25 % / 9.13 %
                                                                 (full 13.02 / 10.37 -> 8.93 / 10.28 %)
      The fit's renders of those 20 held-out views differ from the ground
      truth's own renders by 11.7 % before, 8.1 % after; with the ground
      truth's normal map swapped into the fit, by 6.0 %: the back of the head
      and the ears had taken normals push-pulled from across the curvature.
      The normal figures on texels seen by >= 3 cameras measured the same to
      the printed digits (almost all of them are trusted).

Cost on the demo capture (2 cores): the Gram pass ~3-5 s, the alternations
~3 s, the normal refinement ~10-15 s inside the albedo refinement's tile
pass; on the quick demo's capture (8 x 40, 128^2) about 1 s in all.

On held-out data points (4,000-point fits scored on 10,000 other
lumitexels' systems) the data-space objective per point is 1.830 for the
coefficient NMF's basis, 1.762 after 8 plain alternations, 1.749 after 50
extrapolated ones (converged; 150 give 1.749) and 1.708 for the full
basis: the refit closes two thirds of the gap to the full basis; the number
of points beyond ~2,000 does not matter. Its cost on the demo capture is
~5 s for the Gram pass and ~3 s for the alternations.

Swapping maps between the fit and the ground truth (same capture, before
the normal refinement) attributed the rest to the normals: the ground truth
with the fitted normal map relit at 4.7 / 5.1 %, with the fitted albedo at
3.6 / 4.1 %, with the fitted surface term at 3.0 / 3.4 %; the fit with the
true normals and albedo at 3.0 / 3.4 %, with the true albedo alone at 5.1 /
5.5 % (the fitted albedo partly compensates the normal errors). The held-out
lights' pooled error is dominated by one camera under rim lights (surface
term 60-75 % of the signal, 20-26 % error there, grazing highlights at the
nose and lips).

Scale-out: the per-tile NNLS fits (full basis, NMF refits) are independent
tile by tile and run where ``fit_capture(..., scheduler=...)`` says
(:mod:`faceskin.fit.distributed`): in this process (None, the default), on
local worker processes (``"processes"``), or on a Dask cluster (its
scheduler's address, ``"tcp://host:8786"``; every worker runs the same
environment). The basis goes to each worker once; tiles are streamed, a few
per worker in flight. Each lumitexel's problem is solved on its own, so the
fit is bit-identical wherever its tiles run (tests/fit/test_distributed.py).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.fit.specular import _gram, _load_transposed
from faceskin.io.capture_bundle import CaptureBundle
from faceskin.model.brdf import BRDFBasis, disk_filter
from faceskin.model.skin import SkinModel


NORMAL_FILLS = ("scan", "interpolate")
"""Values of :attr:`FitOptions.normal_fill`."""


@dataclass
class FitOptions:
    """Settings of :func:`fit_capture`.

    Attributes
    ----------
    size : map resolution (texture surfels at this resolution are the lumitexels)
    space : "cube-root" (the paper) or "linear"
    n_nmf : number of NMF bases; None chooses from the error curve (``nmf_ks``)
    nmf_ks : the k of the error curve (Figure 15)
    nmf_points : rows the NMF is fitted on (paper: 5,000 per face)
    interpolation : BRDF table lookups
    normal_method : "photometric" (default, measured better) or "paper"
    disk_filter : convolve the basis with the LEDs' disk (PAPER.md §4)
    max_condition, min_samples : a lumitexel whose NNLS system has a larger
        condition estimate or fewer usable samples is badly conditioned: left
        out of the NMF and filled by the interpolation when baking
    refine_albedo : after the full-basis fit, re-estimate the albedo by least
        squares with the fitted surface term removed
        (:func:`faceskin.fit.diffuse.refine_albedo`; beyond the paper, whose
        stable minimum is kept when False); the NMF refit then uses it
    refine_normals : in the albedo refinement's tile pass, re-estimate the
        normals with the fitted surface term removed
        (:func:`faceskin.fit.normals.refine_normals`; beyond the paper); the
        final NMF refit, the refined albedo and the model's normal map use
        them (only with ``refine_albedo``)
    max_albedo : lumitexels whose fitted surface term has a larger directional
        albedo (``∫ Fr fs cos`` at 0, 60, 80°, :func:`faceskin.fit.bake.surface_albedo`)
        are extrapolating: flagged, filled by the interpolation. Energy
        conservation says 1; the default 1.5 leaves room for the model's
        own grazing excess (``Fr fs`` over lobes that carry their own Fresnel:
        the synthetic subjects reach 1.41 at 80°). Measured on the test
        capture (held-out lights, relative RMSE): 1.0 -> 37 %, 1.5 -> 28 %,
        1.0 at angles up to 60° only -> 214 %
    extra_ks : further numbers of NMF bases to fit models for (the paper's
        Figure 7: 1, 2, 4 and 24 bases), in ``FitResult.models_by_k``; their
        bases are refitted in the data space like the main model's (on the
        same gathered systems) when ``nmf_data_iters > 0``
    nmf_data_iters : after the NMF of the coefficients, refit its basis
        ``H`` against the fit's data (the lumitexels' cube-root-space
        systems) by this many alternations of ``H`` and the weights
        (:func:`faceskin.fit.basis.refit_basis_in_data_space`; beyond the
        paper; 0: the paper's NMF basis); measured in the module docstring
    nmf_data_points : lumitexels (random, of the well-conditioned ones) whose
        systems that refit uses (None: all; each holds a K x K Gram matrix,
        28 kB for the default 59 BRDFs)
    normal_fill : the normal map's texels whose lumitexel the bake does not
        trust (flagged, or no albedo): ``"scan"`` (default; beyond the paper)
        keeps the scan's smooth normal there, ``"interpolate"`` (the paper's
        fill) push-pulls the trusted neighbours' photometric normals into
        them -- across the curvature of ears, eyelids and the back of the
        head; measured in the module docstring
    """

    size: int = 1024
    space: str = "cube-root"
    n_nmf: int | None = 4
    nmf_ks: tuple = (1, 2, 3, 4, 6, 8, 12, 16, 24)
    nmf_points: int = 5000
    interpolation: str = "trilinear"
    normal_method: str = "photometric"
    disk_filter: bool = True
    seed: int = 0
    chunk_size: int = 2048
    max_condition: float = 1e4
    min_samples: int = 20
    refine_albedo: bool = True
    extra_ks: tuple = ()
    max_albedo: float = 1.5
    nmf_data_iters: int = 50
    nmf_data_points: int | None = 4000
    refine_normals: bool = True
    normal_fill: str = "scan"


@dataclass
class FitResult:
    model: SkinModel
    full_model: SkinModel      # the same maps with the full-basis coefficients
    curve: object | None
    counts: dict
    timings: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    residual_full: float = float("nan")
    residual_nmf: float = float("nan")
    texels: np.ndarray | None = None       # (N, 2) int64 texel (row, col) of every lumitexel (texture surfels)
    n_cameras: np.ndarray | None = None    # (N,) cameras whose normal estimate was kept
    good: np.ndarray | None = None         # (N,) lumitexels trusted by the bake
    sites: list = field(default_factory=list)  # contact-sensor fits (fit/translucency.SiteFit)
    models_by_k: dict = field(default_factory=dict)  # FitOptions.extra_ks -> SkinModel (and k itself)
    nmf_data_objective: np.ndarray | None = None  # fit/basis.DataRefit.objective of the data-space refit


class _Remapped(Mapping):
    """An image mapping seen through index maps (a subset of cameras and lights)."""

    def __init__(self, images, cams, lights):
        self._images, self._cams, self._lights = images, list(cams), list(lights)

    def __getitem__(self, key):
        c, l = key
        return self._images[(self._cams[c], self._lights[l])]

    def __contains__(self, key):
        try:
            c, l = key
            return 0 <= c < len(self._cams) and 0 <= l < len(self._lights) and \
                (self._cams[c], self._lights[l]) in self._images
        except (TypeError, ValueError):
            return False

    def __iter__(self):
        for c in range(len(self._cams)):
            for l in range(len(self._lights)):
                if (c, l) in self:
                    yield (c, l)

    def __len__(self):
        return sum(1 for _ in self)


def subset_capture(capture: CaptureBundle, *, cameras=None, lights=None) -> CaptureBundle:
    """The capture restricted to some camera and light indices (e.g. all but the held-out ones)."""
    cams = list(range(len(capture.rig.cameras))) if cameras is None else [int(c) for c in cameras]
    lts = list(range(len(capture.rig.lights))) if lights is None else [int(l) for l in lights]
    if not cams or not lts:
        raise InputError("a capture subset needs at least one camera and one light")
    rig = replace(capture.rig, cameras=[capture.rig.cameras[c] for c in cams],
                  lights=[capture.rig.lights[l] for l in lts])
    return replace(capture, rig=rig, images=_Remapped(capture.images, cams, lts))


def _light_solid_angle(capture: CaptureBundle) -> float:
    """Mean solid angle (sr) of the LEDs' disks seen from the head centre."""
    rig = capture.rig
    sa = [np.pi * l.radius ** 2 / float(np.sum((l.position - rig.head_center) ** 2)) for l in rig.lights if l.radius > 0]
    return float(np.mean(sa)) if sa else 0.0


_FILTERED: dict = {}


def _fit_basis(basis: BRDFBasis, space: str, solid_angle: float) -> BRDFBasis:
    """The basis in the fit space, disk-filtered (PAPER.md §4); the last few are kept (a demo fits two captures)."""
    key = (id(basis.tables), basis.names, space, round(float(solid_angle), 12))
    hit = _FILTERED.get(key)
    if hit is not None and hit[0] is basis.tables:
        return hit[1]
    out = basis.to_space(space)
    if solid_angle > 0:
        out = disk_filter(out, solid_angle)
    if len(_FILTERED) >= 2:
        _FILTERED.pop(next(iter(_FILTERED)))
    _FILTERED[key] = (basis.tables, out)
    return out


def _albedo_slice(albedo, tile):
    """The AlbedoResult of one tile's surfels (what a worker needs of the whole store's)."""
    s_ = slice(tile.start, tile.stop)
    return replace(albedo, rd=albedo.rd[s_], n_used=albedo.n_used[s_], normal=albedo.normal[s_])


def _fit_tile_system(tile, albedo, fit_basis, opts, eta):
    from faceskin.fit.diffuse import interface_reflection
    from faceskin.fit.specular import fit_lumitexels

    ir = interface_reflection(tile, albedo)
    pad = ir.padded()
    fit = fit_lumitexels(pad["wi_local"], pad["wo_local"], pad["reflectance"], pad["valid"], fit_basis,
                         space=opts.space, interpolation=opts.interpolation, eta=eta, cosine_in_data=True,
                         chunk_size=opts.chunk_size)
    return ir, fit


def _surface_cos(ir, coeffs, fit_basis, opts, eta):
    """The fitted surface term ``Fr(eta, cos_i) fs cos_i`` of every sample (PAPER.md §1), 0 below the horizon."""
    from faceskin.model.fresnel import fresnel_reflectance

    c = np.nan_to_num(coeffs[ir.sample_surfel], nan=0.0)
    ci = np.clip(ir.cos_i, 0.0, 1.0)
    up = (ir.wi_local[:, 2] > 0) & (ir.wo_local[:, 2] > 0)
    wi = np.where(up[:, None], ir.wi_local, [0.0, 0.0, 1.0])
    wo = np.where(up[:, None], ir.wo_local, [0.0, 0.0, 1.0])
    fs = fit_basis.evaluate(c, wi, wo, interpolation=opts.interpolation)
    return np.where(up, fresnel_reflectance(ci, eta) * fs * ci, 0.0)


def _drop_unphysical(c, fit_basis, eta, max_albedo):
    """Set rows whose surface term's directional albedo exceeds ``max_albedo`` to NaN (in place); returns them."""
    from faceskin.fit.bake import surface_albedo

    bad = np.isfinite(c).all(axis=1) & ~(surface_albedo(c, fit_basis, eta=eta) <= max_albedo)
    c[bad] = np.nan
    return bad


def _full_basis_tile(tile, albedo, fit_basis, opts, eta):
    """One tile's full-basis NNLS: coeffs (n, K), relative residual, condition, samples."""
    _, fit = _fit_tile_system(tile, albedo, fit_basis, opts, eta)
    return fit.coeffs, fit.relative_residual, fit.condition, fit.n_samples


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _gram_kernel(T, sc, y, off, G, b, yy):  # pragma: no cover - numba kernel
    """Per lumitexel p: ``G_p = A^T A``, ``b_p = A^T y`` and ``||y||^2``, ``A = sc[:, None] T`` on rows off[p]:off[p+1].

    The Gram matrix of ``[A, y]^T`` (``K + 1`` rows, padded to a multiple of
    4), loaded and formed by the NNLS's own kernels
    (:func:`faceskin.fit.specular._load_transposed`, :func:`~faceskin.fit.specular._gram`:
    4 x 4 register blocks, dot products over the samples); sequential sums,
    the same bits wherever it runs.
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
        _load_transposed(T, every_row, sc, y, off[p], n, K, At[:, :n])
        _gram(At[:, :n], S)
        for j in range(K):
            for m in range(j, K):
                G[p, j, m] = S[j, m]
                G[p, m, j] = S[j, m]
            b[p, j] = S[j, K]
        yy[p] = S[K, K]


def _gram_tile(tile, albedo, rows, fit_basis, opts, eta):
    """The fit systems of some of a tile's lumitexels (local ``rows``) as Gram data (fit/basis.py).

    The system of :func:`faceskin.fit.specular.fit_lumitexels` (cube-root or
    linear space, ``cosine_in_data``): ``A_p = diag(s) T`` with
    ``s = cbrt(cos_i Fr(eta, cos_i))`` and the gathered tables ``T``,
    ``y = cbrt(R_cos)`` (signed). Returns ``G`` (m, K, K), ``b`` (m, K),
    ``||y||^2`` (m,).
    """
    from faceskin.fit.diffuse import interface_reflection
    from faceskin.model.fresnel import fresnel_reflectance

    rows = np.asarray(rows, dtype=np.int64)
    K = fit_basis.n_basis
    G = np.zeros((rows.size, K, K))
    b = np.zeros((rows.size, K))
    yy = np.zeros(rows.size)
    if rows.size == 0:
        return G, b, yy
    sub = _sub_tile(tile, rows)
    ir = interface_reflection(sub, replace(albedo, rd=albedo.rd[rows], n_used=albedo.n_used[rows],
                                           normal=albedo.normal[rows]))
    use = ir.valid & (ir.wi_local[:, 2] > 0) & (ir.wo_local[:, 2] > 0)
    off = np.zeros(rows.size + 1, np.int64)
    np.cumsum(np.bincount(ir.sample_surfel[use], minlength=rows.size), out=off[1:])
    wi, wo = ir.wi_local[use], ir.wo_local[use]
    T = fit_basis.to_space(opts.space).gather(wi, wo, interpolation=opts.interpolation, workers=1)
    ci = wi[:, 2]
    sc = ci * fresnel_reflectance(ci, eta)
    yq = ir.r_cos[use]
    if opts.space == "cube-root":
        sc, yq = np.cbrt(sc), np.cbrt(yq)
    _gram_kernel(np.ascontiguousarray(T), np.ascontiguousarray(sc), np.ascontiguousarray(yq), off, G, b, yy)
    return G, b, yy


def _sub_tile(tile, rows):
    """The lumitexels of some of a tile's surfels (local ``rows``, in that order) as a tile of their own."""
    from faceskin.fit.lumitexels import LumitexelTile

    lo, hi = tile.offsets[rows], tile.offsets[rows + 1]
    counts = hi - lo
    q = np.repeat(lo - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + np.arange(int(counts.sum()))
    off = np.zeros(rows.size + 1, np.int64)
    np.cumsum(counts, out=off[1:])
    return LumitexelTile(start=0, stop=int(rows.size), offsets=off, camera=np.asarray(tile.camera)[q],
                         light=np.asarray(tile.light)[q], fr_cos=np.asarray(tile.fr_cos)[q],
                         position=tile.position[rows], normal=tile.normal[rows],
                         light_position=tile.light_position, camera_center=tile.camera_center)


def _nmf_tile(tile, albedo, nmf_fit_basis, opts, eta, refine=False):
    """One tile's refit against the NMF basis: coeffs (n, k), relative residual (n,), refined rd and normals or None."""
    from faceskin.fit.diffuse import refine_albedo

    ir, fit = _fit_tile_system(tile, albedo, nmf_fit_basis, opts, eta)
    if not refine:
        return fit.coeffs, fit.relative_residual, None, None
    s_cos = _surface_cos(ir, fit.coeffs, nmf_fit_basis, opts, eta)
    nrm = None
    if opts.refine_normals:
        from faceskin.fit.normals import refine_normals

        nrm = refine_normals(tile, albedo.normal, s_cos, eta=eta)
        albedo = replace(albedo, normal=nrm)
    return fit.coeffs, fit.relative_residual, refine_albedo(tile, albedo, s_cos), nrm


def _refit_basis_in_data_space(store, albedo, fit_basis, opts, eta, factors, seen, scheduler, progress, timings,
                               systems=None):
    """The NMF basis refitted against the fit's data on its points (fit/basis.refit_basis_in_data_space).

    Returns ``(factors, DataRefit, systems)``; ``systems`` (the gathered
    ``G, b, ||y||^2`` of the points) can be passed back to refit another
    basis (another k) without a second pass over the tiles.
    """
    from faceskin.fit import basis as nmf_mod

    t0 = time.perf_counter()
    if systems is None:
        systems = _data_systems(store, albedo, fit_basis, opts, eta, seen, scheduler, progress)
        timings["NMF basis: data gather"] = time.perf_counter() - t0
    G, b, yy = systems
    t1 = time.perf_counter()
    ref = nmf_mod.refit_basis_in_data_space(G, b, factors.H, y_sq=yy, n_iter=opts.nmf_data_iters)
    timings[f"NMF basis: data refit (k={factors.H.shape[0]})"] = time.perf_counter() - t1
    return replace(factors, H=ref.H), ref, systems


def _data_systems(store, albedo, fit_basis, opts, eta, seen, scheduler, progress):
    """``G_p = A_p^T A_p``, ``b_p = A_p^T y_p``, ``||y_p||^2`` of ``nmf_data_points`` random trusted lumitexels."""
    from faceskin.fit.distributed import map_tiles

    pts = np.flatnonzero(seen)
    if opts.nmf_data_points is not None and opts.nmf_data_points < pts.size:
        rng = np.random.default_rng(opts.seed + 1)
        pts = np.sort(rng.choice(pts, int(opts.nmf_data_points), replace=False))
    K = fit_basis.n_basis
    G = np.zeros((pts.size, K, K))
    b = np.zeros((pts.size, K))
    yy = np.zeros(pts.size)

    def rows_of(t):
        lo, hi = np.searchsorted(pts, [t.start, t.stop])
        return pts[lo:hi] - t.start

    for tile, (g_, b_, y_) in map_tiles(_gram_tile, store.tiles(), fit_basis, opts, eta, scheduler=scheduler,
                                        extra=lambda t: (_albedo_slice(albedo, t), rows_of(t)), progress=progress,
                                        label="NMF basis data tiles", total=store.n_tiles):
        lo, hi = np.searchsorted(pts, [tile.start, tile.stop])
        G[lo:hi], b[lo:hi], yy[lo:hi] = g_, b_, y_
    return G, b, yy


def bake_normals(store, normals: dict, good: np.ndarray, *, size: int, fill: str = "scan") -> dict:
    """Normal maps from per-lumitexel normals (``name -> (N, 3)``), untrusted lumitexels filled per ``fill``.

    ``fill="scan"`` (:attr:`FitOptions.normal_fill`): a lumitexel outside
    ``good`` takes the scan's smooth normal, and push-pull fills only the
    texels without a surfel (outside the uv charts); ``"interpolate"`` (the
    paper's): push-pull from the trusted lumitexels' normals
    (:func:`faceskin.fit.bake.bake_maps`). Returns ``name -> (size, size, 3)``
    float32 unit normals.
    """
    from faceskin.fit.bake import bake_maps

    if fill not in NORMAL_FILLS:
        raise InputError(f"normal_fill must be one of {NORMAL_FILLS}, got {fill!r}")
    n = len(store.surfel_set)
    good = np.asarray(good)
    if good.shape != (n,) or good.dtype != bool:
        raise InputError(f"good must be a ({n},) bool array, got {good.dtype} {good.shape}")
    arrays = {}
    for name, v in normals.items():
        a = np.asarray(v, dtype=np.float64)
        if a.shape != (n, 3):
            raise InputError(f"normals[{name!r}] must have shape {(n, 3)}, got {a.shape}")
        arrays[name] = a
    unit = tuple(arrays)  # every map renormalised after the fill
    if fill == "interpolate":
        return bake_maps(store, arrays, size=size, good=good, unit_vectors=unit).maps
    scan = store.surfel_set.surfels.normal
    kept = {name: np.where(good[:, None], a, scan) for name, a in arrays.items()}
    return bake_maps(store, kept, size=size, unit_vectors=unit).maps


def fit_capture(capture: CaptureBundle, basis: BRDFBasis, options: FitOptions | None = None, *,
                progress: bool = True, eta: float = 1.3, scheduler=None) -> FitResult:
    """Fit a SkinModel to a capture (PAPER.md §2-5); see the module docstring.

    ``scheduler`` says where the per-tile NNLS fits run
    (:func:`faceskin.fit.distributed.map_tiles`): None (this process),
    ``"processes"`` / ``"processes:N"`` (local worker processes), a Dask
    scheduler address (``"tcp://host:8786"``), or an open
    :class:`~faceskin.fit.distributed.TilePool` / ``distributed.Client``
    (shared by every tile loop; a string opens a pool per loop). The result
    is the same bit for bit wherever the tiles run. A bad scheduler is an
    :class:`~faceskin.errors.InputError` naming it.
    """
    from rich.console import Console

    from faceskin.fit import basis as nmf_mod
    from faceskin.fit.bake import bake_maps, flag_lumitexels, surface_albedo
    from faceskin.fit.diffuse import estimate_albedo
    from faceskin.fit.distributed import map_tiles
    from faceskin.fit.lumitexels import extract_lumitexels
    from faceskin.fit.normals import estimate_normals
    from faceskin.fit.translucency import estimate_translucency

    opts = options or FitOptions()
    if opts.normal_fill not in NORMAL_FILLS:
        raise InputError(f"normal_fill must be one of {NORMAL_FILLS}, got {opts.normal_fill!r}")
    console = Console(quiet=not progress)
    timings: dict[str, float] = {}

    def tick(name, t0):
        timings[name] = time.perf_counter() - t0
        console.print(f"  {name}: {timings[name]:.1f} s")

    t0 = time.perf_counter()
    store = extract_lumitexels(capture, size=opts.size, progress=progress, workers=None)
    tick("lumitexels", t0)
    t0 = time.perf_counter()
    normals = estimate_normals(store, method=opts.normal_method, eta=eta)
    albedo = estimate_albedo(store, normals=normals.normal, eta=eta)
    tick("normals + albedo", t0)

    t0 = time.perf_counter()
    sa = _light_solid_angle(capture)
    fit_basis = _fit_basis(basis, opts.space, sa if opts.disk_filter else 0.0)
    n = len(store.surfel_set)
    coeffs = np.zeros((n, basis.n_basis))
    resid = np.full(n, np.nan)
    cond = np.full(n, np.inf)
    n_samp = np.zeros(n, dtype=np.int64)
    for tile, out in map_tiles(_full_basis_tile, store.tiles(), fit_basis, opts, eta, scheduler=scheduler,
                               extra=lambda t: (_albedo_slice(albedo, t),), progress=progress,
                               label="NNLS tiles", total=store.n_tiles):
        s_ = slice(tile.start, tile.stop)
        coeffs[s_], resid[s_], cond[s_], n_samp[s_] = out
    tick("NNLS (full basis)", t0)

    t0 = time.perf_counter()
    seen = np.isfinite(resid) & (np.nan_to_num(cond, nan=np.inf) <= opts.max_condition) & (n_samp >= opts.min_samples)
    coeffs[~seen] = np.nan  # badly conditioned: filled by the bake's interpolation
    # energy: a surface term reflecting more than it receives extrapolates (fit/bake.surface_albedo)
    unphysical = seen & ~(surface_albedo(coeffs, fit_basis, eta=eta) <= opts.max_albedo)
    seen &= ~unphysical
    coeffs[unphysical] = np.nan
    curve = None
    k = opts.n_nmf
    if k is None or opts.nmf_ks:
        ks = [kk for kk in opts.nmf_ks if kk <= min(basis.n_basis, int(seen.sum()))]
        curve = nmf_mod.nmf_error_curve(coeffs[seen], ks, seed=opts.seed, max_points=opts.nmf_points)
        if k is None:
            k = nmf_mod.choose_k(curve)
    factors = nmf_mod.nmf(coeffs[seen], int(k), seed=opts.seed, max_points=opts.nmf_points)
    data_refit = systems = None
    if opts.nmf_data_iters > 0:
        factors, data_refit, systems = _refit_basis_in_data_space(store, albedo, fit_basis, opts, eta, factors, seen,
                                                                  scheduler, progress, timings)
    nmf_fit_basis = nmf_mod.nmf_basis(factors.H, fit_basis)
    nmf_coeffs = np.zeros((n, int(k)))
    resid_nmf = np.full(n, np.nan)
    rd_refined = albedo.rd.copy()
    n_refined = albedo.normal.copy()
    for tile, (c_, r_, rd_, n_) in map_tiles(_nmf_tile, store.tiles(), nmf_fit_basis, opts, eta, opts.refine_albedo,
                                         scheduler=scheduler, extra=lambda t: (_albedo_slice(albedo, t),),
                                         progress=progress, label="NMF refit tiles", total=store.n_tiles):
        s_ = slice(tile.start, tile.stop)
        nmf_coeffs[s_] = np.where(seen[s_, None], c_, np.nan)
        resid_nmf[s_] = np.where(seen[s_], r_, np.nan)
        if rd_ is not None:
            rd_refined[s_] = rd_
        if n_ is not None:
            n_refined[s_] = n_
    unphysical_nmf = _drop_unphysical(nmf_coeffs, nmf_fit_basis, eta, opts.max_albedo)
    tick(f"NMF (k={k}) + refit", t0)
    stable_albedo = albedo
    if opts.refine_albedo:
        # the NMF coefficients again, against the refined albedo's interface reflection
        t0 = time.perf_counter()
        albedo = replace(albedo, rd=rd_refined, normal=n_refined)
        for tile, (c_, _, _, _) in map_tiles(_nmf_tile, store.tiles(), nmf_fit_basis, opts, eta,
                                          scheduler=scheduler, extra=lambda t: (_albedo_slice(albedo, t),),
                                          progress=progress, label="NMF refit tiles (refined albedo)",
                                          total=store.n_tiles):
            s_ = slice(tile.start, tile.stop)
            nmf_coeffs[s_] = np.where(seen[s_, None], c_, np.nan)
        unphysical_nmf = _drop_unphysical(nmf_coeffs, nmf_fit_basis, eta, opts.max_albedo)
        tick("albedo refinement + NMF refit", t0)
    extra = {}
    for kk in sorted({int(x) for x in opts.extra_ks} - {int(k)}):
        if not 1 <= kk <= min(basis.n_basis, int(seen.sum())):
            raise InputError(f"extra_ks: {kk} NMF bases are not possible with {basis.n_basis} basis BRDFs")
        t0 = time.perf_counter()
        f_k = nmf_mod.nmf(coeffs[seen], kk, seed=opts.seed, max_points=opts.nmf_points)
        if systems is not None:  # the same data-space refit as the main model's, on the same gathered systems
            f_k, _, _ = _refit_basis_in_data_space(store, albedo, fit_basis, opts, eta, f_k, seen, scheduler,
                                                   progress, timings, systems=systems)
        nb_k = nmf_mod.nmf_basis(f_k.H, fit_basis)
        c_k = np.full((n, kk), np.nan)
        for tile, (c_, _, _, _) in map_tiles(_nmf_tile, store.tiles(), nb_k, opts, eta, scheduler=scheduler,
                                          extra=lambda t: (_albedo_slice(albedo, t),), progress=progress,
                                          label=f"NMF k={kk} tiles", total=store.n_tiles):
            s_ = slice(tile.start, tile.stop)
            c_k[s_] = np.where(seen[s_, None], c_, np.nan)
        _drop_unphysical(c_k, nb_k, eta, opts.max_albedo)
        extra[kk] = (f_k.H, c_k)
        tick(f"NMF (k={kk}) + refit", t0)
    model_basis = nmf_mod.nmf_basis(factors.H, basis.to_space(opts.space))

    t0 = time.perf_counter()
    tr = estimate_translucency(capture.sensor, store.surfel_set.surfels.position, eta=eta,
                               head_center=capture.rig.head_center)
    flags = flag_lumitexels(store)
    good = flags.good & albedo.valid
    baked = bake_maps(store, {"albedo": albedo.rd, "translucency": tr.translucency,
                              "coeffs": nmf_coeffs, "coeffs_full": coeffs, "albedo_stable": stable_albedo.rd,
                              **{f"coeffs_k{kk}": c for kk, (_, c) in extra.items()}},
                      size=opts.size, good=good)
    baked.maps.update(bake_normals(store, {"normal": albedo.normal, "normal_stable": stable_albedo.normal}, good,
                                   size=opts.size, fill=opts.normal_fill))
    tick("translucency + bake", t0)

    maps = baked.maps
    common = dict(mesh=capture.mesh, albedo=np.clip(maps["albedo"], 1e-4, 0.999).astype(np.float32),
                  translucency=np.maximum(maps["translucency"], 1e-3).astype(np.float32),
                  normal=maps["normal"].astype(np.float32), eta=eta)
    fit_warnings = [*store.warnings, *tr.warnings]  # bad input, counted (fit/lumitexels.py, fit/translucency.py)
    prov = {"fit": {"size": opts.size, "space": opts.space, "k": int(k), "normal_method": opts.normal_method,
                    "disk_solid_angle_sr": sa, "warnings": list(fit_warnings)}}
    model = SkinModel(coeffs=np.maximum(maps["coeffs"], 0).astype(np.float32), basis=model_basis,
                      provenance=prov, **common)
    # the full-basis model keeps the albedo and normals its coefficients were fitted against (the stable minimum)
    full = SkinModel(coeffs=np.maximum(maps["coeffs_full"], 0).astype(np.float32), basis=basis.to_space(opts.space),
                     provenance=prov, **{**common,
                                         "albedo": np.clip(maps["albedo_stable"], 1e-4, 0.999).astype(np.float32),
                                         "normal": maps["normal_stable"].astype(np.float32)})
    by_k = {int(k): model}
    for kk, (h_k, _) in extra.items():
        by_k[kk] = replace(model, coeffs=np.maximum(maps[f"coeffs_k{kk}"], 0).astype(np.float32),
                           basis=nmf_mod.nmf_basis(h_k, basis.to_space(opts.space)))
    counts = {k: int(np.sum(v)) for k, v in vars(store.counts).items() if isinstance(v, np.ndarray)}
    counts["badly_conditioned"] = int((~seen).sum())
    counts["unphysical_full"] = int(unphysical.sum())
    counts["unphysical_nmf"] = int(unphysical_nmf.sum())
    counts.update(store.input_counts, n_dead_fibres=tr.n_dead_fibres)  # bad input (fit/lumitexels.py "Bad input")
    return FitResult(model=model, full_model=full, curve=curve, counts=counts, timings=timings,
                     warnings=list(fit_warnings), residual_full=float(np.nanmedian(resid[seen])),
                     residual_nmf=float(np.nanmedian(resid_nmf)), texels=store.texels, n_cameras=normals.n_cameras,
                     good=good & seen, sites=list(tr.sites), models_by_k=dict(sorted(by_k.items())),
                     nmf_data_objective=None if data_refit is None else data_refit.objective)

