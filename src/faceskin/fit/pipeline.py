"""``fit_capture``: a CaptureBundle to a SkinModel, the chain of PAPER.md §2-5.

Stages: lumitexels (texture surfels at the bake resolution) -> fine normals
-> stable-minimum albedo -> interface reflection -> batched NNLS over the
disk-filtered basis (cube-root space by default) -> NMF of the coefficients
(k given, or chosen from the error curve) -> refit against the NMF basis ->
translucency from the contact sensor -> bake into uv maps. ``fit`` never
reads ``ground_truth/``.

Held-out lights and cameras (for relighting tests) are removed from the
capture before the fit (:func:`subset_capture`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from faceskin.errors import InputError
from faceskin.io.capture_bundle import CaptureBundle
from faceskin.model.brdf import BRDFBasis, disk_filter
from faceskin.model.skin import SkinModel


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


def fit_capture(capture: CaptureBundle, basis: BRDFBasis, options: FitOptions | None = None, *,
                progress: bool = True, eta: float = 1.3) -> FitResult:
    """Fit a SkinModel to a capture (PAPER.md §2-5); see the module docstring."""
    from rich.console import Console

    from faceskin.fit import basis as nmf_mod
    from faceskin.fit.bake import bake_maps, flag_lumitexels
    from faceskin.fit.diffuse import estimate_albedo, interface_reflection
    from faceskin.fit.lumitexels import extract_lumitexels
    from faceskin.fit.normals import estimate_normals
    from faceskin.fit.specular import fit_lumitexels
    from faceskin.fit.translucency import estimate_translucency

    opts = options or FitOptions()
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
    fit_basis = basis.to_space(opts.space)
    sa = _light_solid_angle(capture)
    if opts.disk_filter and sa > 0:
        fit_basis = disk_filter(fit_basis, sa)
    n = len(store.surfel_set)
    coeffs = np.zeros((n, basis.n_basis))
    resid = np.full(n, np.nan)
    cond = np.full(n, np.inf)
    n_samp = np.zeros(n, dtype=np.int64)
    systems = []
    for tile in store.tiles():
        ir = interface_reflection(tile, albedo)
        pad = ir.padded()
        fit = fit_lumitexels(pad["wi_local"], pad["wo_local"], pad["reflectance"], pad["valid"], fit_basis,
                             space=opts.space, interpolation=opts.interpolation, eta=eta, cosine_in_data=True,
                             chunk_size=opts.chunk_size)
        coeffs[tile.start:tile.stop] = fit.coeffs
        resid[tile.start:tile.stop] = fit.relative_residual
        cond[tile.start:tile.stop] = fit.condition
        n_samp[tile.start:tile.stop] = fit.n_samples
        systems.append((tile.start, tile.stop, pad))
    tick("NNLS (full basis)", t0)

    t0 = time.perf_counter()
    seen = np.isfinite(resid) & (np.nan_to_num(cond, nan=np.inf) <= opts.max_condition) & (n_samp >= opts.min_samples)
    coeffs[~seen] = np.nan  # badly conditioned: filled by the bake's interpolation
    curve = None
    k = opts.n_nmf
    if k is None or opts.nmf_ks:
        ks = [kk for kk in opts.nmf_ks if kk <= min(basis.n_basis, int(seen.sum()))]
        curve = nmf_mod.nmf_error_curve(coeffs[seen], ks, seed=opts.seed, max_points=opts.nmf_points)
        if k is None:
            k = nmf_mod.choose_k(curve)
    factors = nmf_mod.nmf(coeffs[seen], int(k), seed=opts.seed, max_points=opts.nmf_points)
    nmf_coeffs = np.zeros((n, int(k)))
    resid_nmf = np.full(n, np.nan)
    nmf_fit_basis = None
    for start, stop, pad in systems:
        nmf_fit_basis, fit = nmf_mod.refit(pad["wi_local"], pad["wo_local"], pad["reflectance"], pad["valid"],
                                           fit_basis, factors.H, space=opts.space, interpolation=opts.interpolation,
                                           eta=eta, cosine_in_data=True, chunk_size=opts.chunk_size)
        nmf_coeffs[start:stop] = np.where(seen[start:stop, None], fit.coeffs, np.nan)
        resid_nmf[start:stop] = np.where(seen[start:stop], fit.relative_residual, np.nan)
    model_basis = nmf_mod.nmf_basis(factors.H, basis.to_space(opts.space))
    tick(f"NMF (k={k}) + refit", t0)

    t0 = time.perf_counter()
    tr = estimate_translucency(capture.sensor, store.surfel_set.surfels.position, eta=eta,
                               head_center=capture.rig.head_center)
    flags = flag_lumitexels(store)
    good = flags.good & albedo.valid
    baked = bake_maps(store, {"albedo": albedo.rd, "normal": normals.normal, "translucency": tr.translucency,
                              "coeffs": nmf_coeffs, "coeffs_full": coeffs}, size=opts.size, good=good)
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
    full = SkinModel(coeffs=np.maximum(maps["coeffs_full"], 0).astype(np.float32), basis=basis.to_space(opts.space),
                     provenance=prov, **common)
    counts = {k: int(np.sum(v)) for k, v in vars(store.counts).items() if isinstance(v, np.ndarray)}
    counts["badly_conditioned"] = int((~seen).sum())
    counts.update(store.input_counts, n_dead_fibres=tr.n_dead_fibres)  # bad input (fit/lumitexels.py "Bad input")
    return FitResult(model=model, full_model=full, curve=curve, counts=counts, timings=timings,
                     warnings=list(fit_warnings), residual_full=float(np.nanmedian(resid[seen])),
                     residual_nmf=float(np.nanmedian(resid_nmf)))

