"""``fit_capture``: a CaptureBundle to a SkinModel, the chain of PAPER.md §2-5, in the paper's order.

Stages, each one pass over the lumitexel store (:class:`~faceskin.io.lumitexel_store.LumitexelStore`):

1. *lumitexels* at the bake resolution (texture surfels), streamed from the
   images camera by camera; kept in memory, or on disk in a temporary
   directory when they would not fit the memory budget
   (:attr:`FitOptions.memory_limit_bytes`);
2. *fine normals* and the *stable-minimum albedo* (PAPER.md §3);
3. *full-basis NNLS* of the interface reflection on the NMF sample only:
   ``nmf_points`` random lumitexels (the paper: 5,000 per face), over the
   disk-filtered 59-BRDF basis in cube-root space (PAPER.md §4); the same
   pass keeps their systems' normal equations;
4. *NMF* of the sample's coefficients (k given, or chosen from the error
   curve, Figure 15), its basis ``H`` refitted against the sample's data
   (:func:`faceskin.fit.basis.refit_basis_in_data_space`; beyond the paper,
   ``nmf_data_iters``), and the same for every further k of Figure 7
   (``extra_ks``);
5. *k-basis NNLS everywhere* (900 x k problems, cheap), with the albedo and
   the normals refined against the fitted surface term in the same pass
   (``refine_albedo``, ``refine_normals``; beyond the paper);
6. the k-basis NNLS again against the refined albedo and normals, for the
   main k and every extra k in the same pass;
7. translucency from the contact sensor, and the bake into uv maps.

``FitOptions.full_basis="everywhere"`` runs step 3 on every lumitexel
instead (the comparisons that need a full-basis model: ``FitResult.full_model``,
the NMF of all trusted coefficients); steps 4-7 are the same.
``fit`` never reads ``ground_truth/``. Held-out lights and cameras (for
relighting tests) are removed from the capture before the fit
(:func:`subset_capture`). What each option was measured to do is in
``docs/experiments.md`` ("The fit").

Memory: a tile's stages run part by part (``chunk_size`` lumitexels at a
time), so what one stage holds beside the store is bounded by
``chunk_size x samples x ~200 bytes`` whatever the map size.

Scale-out: the per-tile work of steps 3, 5 and 6 runs where
``fit_capture(..., scheduler=...)`` says (:mod:`faceskin.fit.distributed`):
in this process (None, the default), on local worker processes
(``"processes"``), or on a Dask cluster (``"tcp://host:8786"``). Each
lumitexel's problem is solved on its own, so the fit is bit-identical
wherever its tiles run (tests/fit/test_distributed.py).
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from faceskin._progress import StageLog
from faceskin.errors import InputError
from faceskin.fit import basis as nmf_mod
from faceskin.fit.bake import COVERAGE_EMPTY, bake_maps, flag_lumitexels, pool_map, surface_albedo
from faceskin.fit.diffuse import estimate_albedo, model_units
from faceskin.fit.tiles import (albedo_slice, drop_unphysical, full_basis_tile, nmf_set, nmf_tile, sample_tile,
                                surface_eta)
from faceskin.fit.distributed import map_tiles
from faceskin.fit.lumitexels import extract_lumitexels, texture_surfels
from faceskin.fit.normals import estimate_normals
from faceskin.fit.translucency import estimate_translucency
from faceskin.io.capture_bundle import CaptureBundle
from faceskin.model import bssrdf
from faceskin.model.brdf import BRDFBasis, disk_filter
from faceskin.model.fresnel import ETA_SKIN
from faceskin.model.skin import SkinModel

__all__ = ["CONFIDENCE_POOL_SAMPLES", "CONFIDENCE_POOL_SIGMA", "FULL_BASIS", "NORMAL_FILLS", "FitOptions", "FitResult",
           "bake_normals", "fit_capture", "lumitexels_of", "subset_capture"]

CONFIDENCE_POOL_SAMPLES = 400
"""Default :attr:`FitOptions.confidence_pool_samples`: measured on the demo's capture (``docs/experiments.md``)."""
CONFIDENCE_POOL_SIGMA = 1.5
"""Texels, the Gaussian of the confidence-weighted pool of the albedo and coefficient maps."""


NORMAL_FILLS = ("scan", "interpolate")
"""Values of :attr:`FitOptions.normal_fill`."""
FULL_BASIS = ("sample", "everywhere")
"""Values of :attr:`FitOptions.full_basis`."""
STORE_BYTES_PER_SAMPLE = 16
"""A stored lumitexel sample: camera, light (int16 each), fr_cos (3 x float32)."""
VISIBLE_FRACTION = 0.35
"""Upper estimate of the fraction of (surfel, image) pairs that give a sample (measured 0.2-0.3 on dome captures)."""


@dataclass
class FitOptions:
    """Settings of :func:`fit_capture`.

    Attributes
    ----------
    size : map resolution (texture surfels at this resolution are the lumitexels)
    space : "cube-root" (the paper) or "linear"
    n_nmf : number of NMF bases; None chooses from the error curve (``nmf_ks``)
    nmf_ks : the k of the error curve (Figure 15)
    nmf_points : lumitexels of the NMF sample (paper: 5,000 per face): the
        full-basis fit runs on these (``full_basis="sample"``), or the NMF is
        fitted on this many of all trusted lumitexels (``"everywhere"``)
    full_basis : ``"sample"`` (default, the paper's order: the 59-BRDF basis
        on the NMF sample only, the k NMF BRDFs everywhere) or
        ``"everywhere"`` (the full basis on every lumitexel too; gives
        ``FitResult.full_model``)
    interpolation : BRDF table lookups
    normal_method : "photometric" (default, measured better) or "paper"
    disk_filter : convolve the basis with the LEDs' disk (PAPER.md §4)
    chunk_size : lumitexels gathered and solved at a time (bounds each stage's memory)
    max_condition, min_samples : a lumitexel whose NNLS system has a larger
        condition estimate or fewer usable samples is badly conditioned: left
        out of the NMF and filled by the interpolation when baking
    refine_albedo : after the first k-basis fit, re-estimate the albedo by
        least squares with the fitted surface term removed
        (:func:`faceskin.fit.diffuse.refine_albedo`; beyond the paper, whose
        stable minimum is kept when False); the final fit uses it
    refine_normals : in that pass, re-estimate the normals with the fitted
        surface term removed (:func:`faceskin.fit.normals.refine_normals`;
        beyond the paper; only with ``refine_albedo``)
    max_albedo : lumitexels whose fitted surface term has a larger directional
        albedo (``∫ Fr fs cos`` at 0, 60, 80°, :func:`faceskin.fit.bake.surface_albedo`)
        are extrapolating: flagged, filled by the interpolation. Energy
        conservation says 1 (every default-basis lobe's ``∫ Fr fs cos`` is at
        most 0.93 at every incidence, ``tests/model/test_library.py``)
    extra_ks : further numbers of NMF bases to fit models for (the paper's
        Figure 7: 1, 2, 4 and 24 bases), in ``FitResult.models_by_k``; fitted
        in the main model's last pass, their bases refitted in the data space
        on the same systems
    nmf_data_iters : alternations of the data-space refit of the NMF basis
        (:func:`faceskin.fit.basis.refit_basis_in_data_space`; beyond the
        paper; 0: the paper's NMF basis)
    extra_data_iters : the same for the bases of ``extra_ks`` (None: ``nmf_data_iters``;
        a k = 24 basis costs ~30x a k = 4 one per alternation)
    nmf_data_points : lumitexels whose systems that refit uses (None: all of
        the NMF sample's trusted ones; each holds a K x K Gram matrix, 28 kB
        for the default 59 BRDFs)
    normal_fill : the normal map's texels whose lumitexel the bake does not
        trust: ``"scan"`` (default; beyond the paper) keeps the scan's smooth
        normal, ``"interpolate"`` (the paper's fill) push-pulls the trusted
        neighbours' photometric normals into them
    memory_limit_bytes : a lumitexel store estimated larger than this goes to
        disk (a temporary directory under ``fit_capture``'s ``work_dir``)
        instead of memory (2 GiB)
    subsurface : the subsurface model fitted (:func:`faceskin.model.bssrdf.names`;
        default the paper's ``"dipole"``): its profile is fitted to the contact
        sensor's readings, and the fitted model records it
    weighting : the directional weighting of the subsurface radiance
        (:data:`faceskin.model.bssrdf.WEIGHTINGS`; default the paper's). The
        albedo estimate sees ``W Rd``; with ``"normalized"`` the albedo map is
        ``(1 - F_dr,ext)`` times the paper's, the same photographs
    extra_subsurface : further ``(subsurface, weighting)`` pairs to make models
        for (``FitResult.models_by_subsurface``): the same surface fit and
        normals, each with its own translucency fit and albedo scale
    surface_fresnel : the surface term is ``Fr(eta, n.wi) fs`` (True, the
        paper's, PAPER.md §1) or ``fs`` alone (False: the basis lobes' own
        Fresnel ``F(wi.h)`` is the only one, and the term is reciprocal; an
        oil layer's reflection is then within 1-3 % of a mix of the default
        basis's lobes, against 39-59 % with the paper's extra ``Fr(n.wi)``,
        ``docs/experiments.md``). The fitted model records it.
    coeff_pool_sigma : the baked coefficient maps are pooled over covered neighbours with a
        normalised Gaussian of this many texels (:func:`faceskin.fit.bake.pool_map`; 0: per texel
        alone, the paper's). Per-texel NNLS coefficients quilt (texel-to-texel variation 24 % against
        the ground truth's 0.7 % on the test capture) and relight held-out lights worse (25 % against
        15 % pooled at 1.5 texels): ``docs/experiments.md``, "Fitted maps without quilting". 2.5
        texels: the coefficient maps within the truth's variation plus the imager noise's on the
        demo's subject and its head scan, which 1.5 missed, relighting as well or better
        ("Quilting: where the steps are").
    confidence_pool_samples : the baked albedo and coefficient maps (the latter after their pool above)
        are pooled by a normalised convolution over :data:`CONFIDENCE_POOL_SIGMA` texels weighted by each texel's confidence
        ``c = min(1, n / confidence_pool_samples)``, ``n`` the samples its stable-minimum estimate used; a
        texel keeps ``c`` of its own value (:func:`faceskin.fit.bake.pool_map` with ``confidence``;
        0: off, the paper's). Texels seen by
        few cameras at grazing angles (the rims of the lips, eyelids, nostrils and ears) hold the
        fit's largest albedo errors and half its texel-to-texel steps (issue 17's quilting):
        ``docs/experiments.md``, "Quilting: where the steps are".
    """

    size: int = 1024
    space: str = "cube-root"
    n_nmf: int | None = 4
    nmf_ks: tuple = (1, 2, 3, 4, 6, 8, 12, 16, 24)
    nmf_points: int = 5000
    full_basis: str = "sample"
    interpolation: str = "trilinear"
    normal_method: str = "photometric"
    disk_filter: bool = True
    seed: int = 0
    chunk_size: int = 2048
    max_condition: float = 1e4
    min_samples: int = 20
    refine_albedo: bool = True
    extra_ks: tuple = ()
    max_albedo: float = 1.0
    nmf_data_iters: int = 50
    extra_data_iters: int | None = None
    nmf_data_points: int | None = 4000
    refine_normals: bool = True
    normal_fill: str = "scan"
    memory_limit_bytes: int = 2 << 30
    subsurface: str = "dipole"
    weighting: str = "paper"
    extra_subsurface: tuple = ()
    surface_fresnel: bool = True
    coeff_pool_sigma: float = 2.5
    confidence_pool_samples: int = CONFIDENCE_POOL_SAMPLES


@dataclass
class FitResult:
    """What :func:`fit_capture` returns.

    ``full_model`` is the full-basis model (the same maps with the full-basis
    coefficients) with ``full_basis="everywhere"``, else None.
    ``residual_full`` / ``residual_nmf``: median relative residuals of the
    full-basis and the k-basis systems over the same lumitexels (the NMF
    sample's trusted ones; with ``"everywhere"`` every trusted lumitexel).
    ``sample`` / ``sample_coeffs``: the NMF sample's lumitexels (indices into
    ``texels``) and their full-basis coefficients (NaN where not trusted).
    """

    model: SkinModel
    full_model: SkinModel | None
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
    sample: np.ndarray | None = None        # (S,) lumitexels of the NMF sample
    sample_coeffs: np.ndarray | None = None  # (S, K) their full-basis coefficients
    models_by_subsurface: dict = field(default_factory=dict)  # (subsurface, weighting) -> SkinModel, main one too
    sites_by_subsurface: dict = field(default_factory=dict)  # subsurface -> its contact-sensor fits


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
    """The basis in the fit space, disk-filtered (PAPER.md §4); the last few are kept (a demo fits two captures).

    Kept by the tables' content, not their identity: a population build reads the default basis afresh
    for each face (:func:`faceskin.io.basis_cache.cached_default_basis`), equal tables in a new array, and
    filtered them again each time (a fifth of the demo population's build).
    """
    key = (basis.tables.shape, basis.names, space, round(float(solid_angle), 12))
    hit = _FILTERED.get(key)
    if hit is not None and (hit[0] is basis.tables or np.array_equal(hit[0], basis.tables)):
        return hit[1]
    out = basis.to_space(space)
    if solid_angle > 0:
        out = disk_filter(out, solid_angle)
    if len(_FILTERED) >= 2:
        _FILTERED.pop(next(iter(_FILTERED)))
    _FILTERED[key] = (basis.tables, out)
    return out




# ------------------------------------------------------------------ the passes ---

def _rows_in(points, tile):
    """Local rows of a tile among sorted global ``points``."""
    lo, hi = np.searchsorted(points, [tile.start, tile.stop])
    return points[lo:hi] - tile.start


def _sample_pass(store, albedo, points, fit_basis, opts, eta, scheduler, progress, solve=True):
    """Full-basis fits (``solve``) and normal equations of the lumitexels ``points`` (sorted), one tile pass."""
    K = fit_basis.n_basis
    m = points.size
    coeffs, resid, cond = np.full((m, K), np.nan), np.full(m, np.nan), np.full(m, np.inf)
    n_samp = np.zeros(m, np.int64)
    G, b, yy = np.zeros((m, K, K)), np.zeros((m, K)), np.zeros(m)
    label = "full-basis NNLS (NMF sample)" if solve else "NMF basis data tiles"
    for tile, (fit, gram) in map_tiles(sample_tile, store.tiles(), fit_basis, opts, eta, solve,
                                       scheduler=scheduler, extra=lambda t: (albedo_slice(albedo, t), _rows_in(points, t)),
                                       progress=progress, label=label, total=store.n_tiles):
        lo, hi = np.searchsorted(points, [tile.start, tile.stop])
        G[lo:hi], b[lo:hi], yy[lo:hi] = gram
        if fit is not None:
            coeffs[lo:hi], resid[lo:hi], cond[lo:hi], n_samp[lo:hi] = fit
    return (coeffs, resid, cond, n_samp), (G, b, yy)


def _trusted(resid, cond, n_samp, opts):
    return np.isfinite(resid) & (np.nan_to_num(cond, nan=np.inf) <= opts.max_condition) & (n_samp >= opts.min_samples)


def _extract_store(capture, opts, progress, work_dir):
    """The lumitexel store, in memory or (estimated above ``memory_limit_bytes``) in a temporary directory.

    Returns ``(store, temporary directory or None)``; the caller removes the directory.
    """
    sset = texture_surfels(capture.mesh, opts.size)
    n_images = len(capture.images)
    estimate = len(sset) * n_images * STORE_BYTES_PER_SAMPLE * VISIBLE_FRACTION
    if estimate <= opts.memory_limit_bytes:
        return extract_lumitexels(capture, surfels=sset, progress=progress, workers=None), None
    root = Path(tempfile.mkdtemp(prefix=".faceskin-lumitexels-", dir=None if work_dir is None else str(work_dir)))
    if progress:
        print(f"  lumitexels: ~{estimate / 1e9:.1f} GB estimated, stored on disk in {root}", flush=True)
    try:
        store = extract_lumitexels(capture, surfels=sset, progress=progress, workers=None, store_dir=root / "store")
    except BaseException:
        shutil.rmtree(root, ignore_errors=True)
        raise
    return store, root


def _check_options(opts: FitOptions) -> None:
    if opts.normal_fill not in NORMAL_FILLS:
        raise InputError(f"normal_fill must be one of {NORMAL_FILLS}, got {opts.normal_fill!r}")
    for pair in ((opts.subsurface, opts.weighting), *opts.extra_subsurface):
        if not (isinstance(pair, tuple) and len(pair) == 2):
            raise InputError(f"extra_subsurface must hold (subsurface, weighting) pairs, got {pair!r}")
        bssrdf.get(pair[0])  # InputError naming the choices
        bssrdf.check_weighting(pair[1])
    if opts.full_basis not in FULL_BASIS:
        raise InputError(f"full_basis must be one of {FULL_BASIS}, got {opts.full_basis!r}")
    if isinstance(opts.nmf_points, bool) or int(opts.nmf_points) < 1:
        raise InputError(f"nmf_points must be a positive integer, got {opts.nmf_points!r}")
    if isinstance(opts.confidence_pool_samples, bool) or int(opts.confidence_pool_samples) != opts.confidence_pool_samples \
            or opts.confidence_pool_samples < 0:
        raise InputError(f"confidence_pool_samples must be an integer >= 0, got {opts.confidence_pool_samples!r}")


@contextmanager
def lumitexels_of(capture: CaptureBundle, options: FitOptions | None = None, *, progress: bool = True, work_dir=None):
    """The capture's lumitexel store at ``options.size``, for several :func:`fit_capture` calls (``store=``).

    The lumitexels depend on the capture and the map size alone, not on the fit's model options: the
    demo fits each capture twice (the paper's model, faceskin's options) and read its photographs twice
    (a third of the fits' time). A store on disk (above ``options.memory_limit_bytes``) is removed when
    the ``with`` block ends.
    """
    opts = options or FitOptions()
    store, tmp = _extract_store(capture, opts, progress, work_dir)
    try:
        yield store
    finally:
        del store
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def fit_capture(capture: CaptureBundle, basis: BRDFBasis, options: FitOptions | None = None, *,
                progress: bool = True, eta: float = ETA_SKIN, scheduler=None, work_dir=None,
                store=None) -> FitResult:
    """Fit a SkinModel to a capture (PAPER.md §2-5); see the module docstring.

    ``scheduler`` says where the per-tile NNLS fits run
    (:func:`faceskin.fit.distributed.map_tiles`): None (this process),
    ``"processes"`` / ``"processes:N"`` (local worker processes), a Dask
    scheduler address (``"tcp://host:8786"``), or an open
    :class:`~faceskin.fit.distributed.TilePool` / ``distributed.Client``
    (shared by every tile loop; a string opens a pool per loop). The result
    is the same bit for bit wherever the tiles run. A bad scheduler is an
    :class:`~faceskin.errors.InputError` naming it. ``work_dir``: where a
    lumitexel store too large for memory is written (default: the system's
    temporary directory); it is removed when the fit ends. With ``progress``
    each stage prints one line with its time and the process's memory. ``store``: the capture's
    lumitexels from :func:`lumitexels_of` (at ``options.size``), not extracted again (nor removed).
    """
    opts = options or FitOptions()
    _check_options(opts)
    log = StageLog(progress)
    tmp = None
    if store is not None:
        got = store.surfel_set.size
        if store.surfel_set.kind != "texture" or got != opts.size:
            raise InputError(f"the lumitexel store is of {store.surfel_set.kind} surfels at size {got}, the fit's "
                             f"size is {opts.size}")
    else:
        with log.stage("lumitexels"):
            store, tmp = _extract_store(capture, opts, progress, work_dir)
    try:
        return _fit_store(capture, store, basis, opts, eta, scheduler, progress, log)
    finally:
        del store
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def _fit_store(capture, store, basis, opts, eta, scheduler, progress, log) -> FitResult:
    timings = log.timings
    s_eta = surface_eta(opts, eta)  # the surface term's Fr factor (None: fs alone)
    with log.stage("normals + albedo"):
        normals = estimate_normals(store, method=opts.normal_method, eta=eta)
        albedo = estimate_albedo(store, normals=normals.normal, eta=eta)

    sa = _light_solid_angle(capture)
    fit_basis = _fit_basis(basis, opts.space, sa if opts.disk_filter else 0.0)
    n, K = len(store.surfel_set), basis.n_basis
    everywhere = opts.full_basis == "everywhere"
    with log.stage("NNLS (full basis)"):
        if everywhere:
            coeffs = np.zeros((n, K))
            resid, cond, n_samp = np.full(n, np.nan), np.full(n, np.inf), np.zeros(n, dtype=np.int64)
            for tile, out in map_tiles(full_basis_tile, store.tiles(), fit_basis, opts, eta, scheduler=scheduler,
                                       extra=lambda t: (albedo_slice(albedo, t),), progress=progress,
                                       label="NNLS tiles", total=store.n_tiles):
                s_ = slice(tile.start, tile.stop)
                coeffs[s_], resid[s_], cond[s_], n_samp[s_] = out
            sample = np.arange(n)
        else:  # the paper's: the full basis on the NMF sample only
            cand = np.flatnonzero(albedo.valid & (store.counts.n_samples >= opts.min_samples))
            m = min(int(opts.nmf_points), cand.size)
            if m == 0:
                raise InputError(f"no lumitexel has {opts.min_samples} samples and an albedo: nothing to fit")
            sample = np.sort(np.random.default_rng(opts.seed + 2).choice(cand, m, replace=False))
            (coeffs, resid, cond, n_samp), systems_all = _sample_pass(store, albedo, sample, fit_basis, opts, eta,
                                                                      scheduler, progress)
        trusted = _trusted(resid, cond, n_samp, opts)
        coeffs[~trusted] = np.nan  # badly conditioned: filled by the bake's interpolation
        # energy: a surface term reflecting more than it receives extrapolates (fit/bake.surface_albedo)
        unphysical = trusted & ~(surface_albedo(coeffs, fit_basis, eta=s_eta) <= opts.max_albedo)
        trusted &= ~unphysical
        coeffs[unphysical] = np.nan

    with log.stage(f"NMF (k={opts.n_nmf or 'auto'})"):
        X = coeffs[trusted]
        curve = None
        k = opts.n_nmf
        if k is None or opts.nmf_ks:
            ks = [kk for kk in opts.nmf_ks if kk <= min(K, X.shape[0])]
            curve = nmf_mod.nmf_error_curve(X, ks, seed=opts.seed, max_points=opts.nmf_points)
            if k is None:
                k = nmf_mod.choose_k(curve)
        k = int(k)
        all_k = [k] + sorted({int(x) for x in opts.extra_ks} - {k})
        for kk in all_k:
            if not 1 <= kk <= min(K, X.shape[0]):
                raise InputError(f"{kk} NMF bases are not possible with {K} basis BRDFs and {X.shape[0]} "
                                 "trusted lumitexels")
        factors = {kk: nmf_mod.nmf(X, kk, seed=opts.seed, max_points=opts.nmf_points) for kk in all_k}
    data_refit = None
    if opts.nmf_data_iters > 0:
        pts = np.flatnonzero(trusted)
        if opts.nmf_data_points is not None and opts.nmf_data_points < pts.size:
            pts = np.sort(np.random.default_rng(opts.seed + 1).choice(pts, int(opts.nmf_data_points), replace=False))
        with log.stage("NMF basis: data gather"):
            if everywhere:
                _, (G, b, yy) = _sample_pass(store, albedo, pts, fit_basis, opts, eta, scheduler, progress,
                                             solve=False)
            else:
                G, b, yy = (a[pts] for a in systems_all)
        for kk in all_k:
            iters = opts.nmf_data_iters if kk == k or opts.extra_data_iters is None else opts.extra_data_iters
            if iters <= 0:
                continue
            with log.stage(f"NMF basis: data refit (k={kk})"):
                ref = nmf_mod.refit_basis_in_data_space(G, b, factors[kk].H, y_sq=yy, n_iter=iters)
            factors[kk] = replace(factors[kk], H=ref.H)
            data_refit = ref if kk == k else data_refit
        del G, b, yy
    if not everywhere:
        del systems_all
    fit_bases = {kk: nmf_mod.nmf_basis(factors[kk].H, fit_basis) for kk in all_k}

    with log.stage(f"NNLS (k={k}) everywhere"):
        nmf_coeffs = np.full((n, k), np.nan)
        resid_nmf = np.full(n, np.nan)
        cond_k = np.full(n, np.inf)
        samp_k = np.zeros(n, np.int64)
        rd_refined = albedo.rd.copy()
        n_refined = albedo.normal.copy()
        first = nmf_set([fit_bases[k]] if opts.refine_albedo else [fit_bases[kk] for kk in all_k])
        extra_c = {} if opts.refine_albedo else {kk: np.full((n, kk), np.nan) for kk in all_k[1:]}
        for tile, (fits, rd_, n_) in map_tiles(nmf_tile, store.tiles(), first, opts, eta, opts.refine_albedo,
                                               scheduler=scheduler, extra=lambda t: (albedo_slice(albedo, t),),
                                               progress=progress, label=f"NNLS k={k} tiles", total=store.n_tiles):
            s_ = slice(tile.start, tile.stop)
            nmf_coeffs[s_], resid_nmf[s_], cond_k[s_], samp_k[s_] = fits[0]
            if rd_ is not None:
                rd_refined[s_] = rd_
            if n_ is not None:
                n_refined[s_] = n_
            for kk, f in zip(all_k[1:], fits[1:]):
                extra_c[kk][s_] = f[0]
        if everywhere:
            seen = trusted.copy()
        else:
            seen = _trusted(resid_nmf, cond_k, samp_k, opts)
        nmf_coeffs[~seen] = np.nan
        resid_nmf[~seen] = np.nan
        unphysical_nmf = drop_unphysical(nmf_coeffs, fit_bases[k], s_eta, opts.max_albedo)
    stable_albedo = albedo
    by_k_coeffs = {k: nmf_coeffs}
    if opts.refine_albedo:
        # every k again, against the refined albedo's interface reflection and the refined normals
        with log.stage("albedo refinement + NNLS again" + (f" (k = {', '.join(map(str, all_k))})" if len(all_k) > 1 else "")):
            albedo = replace(albedo, rd=rd_refined, normal=n_refined)
            by_k_coeffs = {kk: np.full((n, kk), np.nan) for kk in all_k}
            for tile, (fits, _, _) in map_tiles(nmf_tile, store.tiles(), nmf_set([fit_bases[kk] for kk in all_k]), opts, eta,
                                                scheduler=scheduler, extra=lambda t: (albedo_slice(albedo, t),),
                                                progress=progress, label="NNLS tiles (refined albedo)",
                                                total=store.n_tiles):
                s_ = slice(tile.start, tile.stop)
                for kk, f in zip(all_k, fits):
                    by_k_coeffs[kk][s_] = np.where(seen[s_, None], f[0], np.nan)
            unphysical_nmf = drop_unphysical(by_k_coeffs[k], fit_bases[k], s_eta, opts.max_albedo)
            for kk in all_k[1:]:
                drop_unphysical(by_k_coeffs[kk], fit_bases[kk], s_eta, opts.max_albedo)
    else:
        by_k_coeffs.update(extra_c)
        for kk in all_k[1:]:
            by_k_coeffs[kk][~seen] = np.nan
            drop_unphysical(by_k_coeffs[kk], fit_bases[kk], s_eta, opts.max_albedo)

    with log.stage("translucency + bake"):
        tr = estimate_translucency(capture.sensor, store.surfel_set.surfels.position, eta=eta,
                                   head_center=capture.rig.head_center, subsurface=opts.subsurface)
        other = {name for name, _ in opts.extra_subsurface} - {opts.subsurface}
        tr_other = {name: estimate_translucency(capture.sensor, store.surfel_set.surfels.position, eta=eta,
                                                head_center=capture.rig.head_center, subsurface=name)
                    for name in sorted(other)}
        flags = flag_lumitexels(store)
        good = flags.good & albedo.valid
        layers = {"albedo": albedo.rd, "translucency": tr.translucency,
                  **{f"translucency_{name}": t.translucency for name, t in tr_other.items()},
                  **{f"coeffs_k{kk}": c for kk, c in by_k_coeffs.items()}}
        normal_layers = {"normal": albedo.normal}
        if everywhere:
            layers.update(coeffs_full=coeffs, albedo_stable=stable_albedo.rd)
            normal_layers["normal_stable"] = stable_albedo.normal
        baked = bake_maps(store, layers, size=opts.size, good=good)
        maps = baked.maps
        covered = baked.coverage != COVERAGE_EMPTY
        if opts.coeff_pool_sigma > 0:  # the spatial prior of the surface coefficients (pool_map)
            for name in [nm for nm in maps if nm.startswith("coeffs_")]:
                maps[name] = pool_map(maps[name], covered, opts.coeff_pool_sigma).astype(np.float32)
        if opts.confidence_pool_samples > 0 and store.surfel_set.texels is not None:
            tx = store.surfel_set.texels
            conf = np.zeros((opts.size, opts.size))
            conf[tx[good, 0], tx[good, 1]] = np.minimum(stable_albedo.n_used[good] / opts.confidence_pool_samples,
                                                        1.0)
            for name in [nm for nm in maps if nm.startswith(("albedo", "coeffs_"))]:
                maps[name] = pool_map(maps[name], covered, CONFIDENCE_POOL_SIGMA, confidence=conf).astype(np.float32)
        maps.update(bake_normals(store, normal_layers, good, size=opts.size, fill=opts.normal_fill))

    def albedo_map(name: str, weighting: str, subsurface: str) -> np.ndarray:
        # the albedo estimates see W Rd: under another weighting than the paper's the same light is another Rd
        return np.clip(model_units(maps[name], subsurface, weighting, eta), 1e-4, 0.999).astype(np.float32)

    def translucency_map(subsurface: str) -> np.ndarray:
        key = "translucency" if subsurface == opts.subsurface else f"translucency_{subsurface}"
        return np.maximum(maps[key], 1e-3).astype(np.float32)

    common = dict(mesh=capture.mesh, albedo=albedo_map("albedo", opts.weighting, opts.subsurface),
                  translucency=translucency_map(opts.subsurface),
                  normal=maps["normal"].astype(np.float32), eta=eta, subsurface=opts.subsurface,
                  weighting=opts.weighting, surface_fresnel=opts.surface_fresnel)
    fit_warnings = [*store.warnings, *tr.warnings]  # bad input, counted (fit/lumitexels.py, fit/translucency.py)
    prov = {"fit": {"size": opts.size, "space": opts.space, "k": k, "full_basis": opts.full_basis,
                    "nmf_points": int(sample.size) if not everywhere else int(opts.nmf_points),
                    "normal_method": opts.normal_method, "disk_solid_angle_sr": sa, "subsurface": opts.subsurface,
                    "weighting": opts.weighting, "surface_fresnel": opts.surface_fresnel,
                    "warnings": list(fit_warnings)}}
    model_space = basis.to_space(opts.space)
    by_k = {kk: SkinModel(coeffs=np.maximum(maps[f"coeffs_k{kk}"], 0).astype(np.float32),
                          basis=nmf_mod.nmf_basis(factors[kk].H, model_space), provenance=prov, **common)
            for kk in all_k}
    model = by_k[k]
    full = None
    if everywhere:  # the full-basis model keeps the albedo and normals its coefficients were fitted against
        full = SkinModel(coeffs=np.maximum(maps["coeffs_full"], 0).astype(np.float32), basis=model_space,
                         provenance=prov, **{**common,
                                             "albedo": albedo_map("albedo_stable", opts.weighting, opts.subsurface),
                                             "normal": maps["normal_stable"].astype(np.float32)})
    by_subsurface = {(opts.subsurface, opts.weighting): model}
    for name, weighting in opts.extra_subsurface:
        if (name, weighting) not in by_subsurface:
            p = {"fit": {**prov["fit"], "subsurface": name, "weighting": weighting}}
            by_subsurface[(name, weighting)] = replace(
                model, albedo=albedo_map("albedo", weighting, name), translucency=translucency_map(name),
                subsurface=name, weighting=weighting, provenance=p)
    counts = {name: int(np.sum(v)) for name, v in vars(store.counts).items() if isinstance(v, np.ndarray)}
    counts["badly_conditioned"] = int((~seen).sum())
    counts["unphysical_full"] = int(unphysical.sum())
    counts["unphysical_nmf"] = int(unphysical_nmf.sum())
    counts["nmf_sample"] = int(sample.size) if not everywhere else int(min(opts.nmf_points, trusted.sum()))
    counts.update(store.input_counts, n_dead_fibres=tr.n_dead_fibres)  # bad input (fit/lumitexels.py "Bad input")
    if everywhere:
        res_full, res_nmf = np.nanmedian(resid[trusted]), np.nanmedian(resid_nmf)
    else:
        both = trusted & seen[sample]
        res_full = np.median(resid[both]) if both.any() else np.nan
        res_nmf = np.median(resid_nmf[sample[both]]) if both.any() else np.nan
    return FitResult(model=model, full_model=full, curve=curve, counts=counts, timings=dict(timings),
                     warnings=list(fit_warnings), residual_full=float(res_full), residual_nmf=float(res_nmf),
                     texels=store.texels, n_cameras=normals.n_cameras, good=good & seen, sites=list(tr.sites),
                     models_by_k=dict(sorted(by_k.items())), models_by_subsurface=by_subsurface,
                     sites_by_subsurface={opts.subsurface: list(tr.sites),
                                          **{name: list(t.sites) for name, t in tr_other.items()}},
                     nmf_data_objective=None if data_refit is None else data_refit.objective,
                     sample=None if everywhere else sample, sample_coeffs=None if everywhere else coeffs)


def bake_normals(store, normals: dict, good: np.ndarray, *, size: int, fill: str = "scan") -> dict:
    """Normal maps from per-lumitexel normals (``name -> (N, 3)``), untrusted lumitexels filled per ``fill``.

    ``fill="scan"`` (:attr:`FitOptions.normal_fill`): a lumitexel outside
    ``good`` takes the scan's smooth normal, and push-pull fills only the
    texels without a surfel (outside the uv charts); ``"interpolate"`` (the
    paper's): push-pull from the trusted lumitexels' normals
    (:func:`faceskin.fit.bake.bake_maps`). Returns ``name -> (size, size, 3)``
    float32 unit normals.
    """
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
