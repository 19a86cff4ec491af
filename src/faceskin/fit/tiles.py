"""The fit's work on one tile of lumitexels: its parts, systems, NNLS solves and refinements.

The functions :func:`faceskin.fit.pipeline.fit_capture` maps over the
lumitexel store's tiles (``fit.distributed.map_tiles``: in this process, on
local processes or on Dask workers, which import them by name). Each takes
the tile, the albedo of its surfels, a basis and the fit's options
(:class:`faceskin.fit.pipeline.FitOptions`, read by attribute) and returns
plain arrays. The systems are those of :mod:`faceskin.fit.specular` over the
interface reflection of :mod:`faceskin.fit.diffuse` (PAPER.md §4).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from faceskin.fit.bake import surface_albedo
from faceskin.fit.diffuse import (diffuse_factor, interface_reflection, model_units, paper_units, refine_albedo)
from faceskin.fit.normals import refine_normals
from faceskin.fit.specular import LumitexelFit, fit_lumitexels_csr, lumitexel_systems
from faceskin.model.brdf import BRDFBasis
from faceskin.model.lumitexel import LumitexelTile
from faceskin.model.skin import surface_brdf

__all__ = ["albedo_rows", "albedo_slice", "drop_unphysical", "fit_summary", "fit_system", "full_basis_tile",
           "nmf_set", "nmf_tile", "parts", "sample_tile", "sub_tile", "surface_eta", "weighted_interface"]


def surface_eta(opts, eta: float) -> float | None:
    """The ``eta`` of the surface term's ``Fr(eta, n.wi)`` factor, None without one (``FitOptions.surface_fresnel``)."""
    return eta if opts.surface_fresnel else None


# These run wherever map_tiles sends a tile (this process or a Dask worker): module-level, picklable.

def albedo_rows(albedo, rows):
    """The AlbedoResult of some surfels (a slice or an index array into the albedo's rows)."""
    return replace(albedo, rd=albedo.rd[rows], n_used=albedo.n_used[rows], normal=albedo.normal[rows])


def albedo_slice(albedo, tile):
    """The AlbedoResult of one tile's surfels (what a worker needs of the whole store's)."""
    return albedo_rows(albedo, slice(tile.start, tile.stop))


def parts(tile, albedo, opts):
    """``(part, its albedo, local slice)`` of a tile in parts of ``chunk_size`` lumitexels (bounded memory)."""
    for part in tile.parts(opts.chunk_size):
        s_ = slice(part.start - tile.start, part.stop - tile.start)
        yield part, albedo_rows(albedo, s_), s_


def weighted_interface(part, alb, opts, eta):
    """The interface reflection of a tile under the fitted model's weighting: ``(ir, albedo, factor)``.

    The paper's and the normalised weighting subtract ``(Rd / pi) Ft Ft cos_i``
    with ``alb`` as estimated; the ``"angular"`` one subtracts its own
    diffuse term (:func:`faceskin.fit.diffuse.diffuse_factor`), with ``alb``
    in its units (returned, with the factor, for :func:`refine_albedo`).
    """
    if opts.weighting != "angular":
        return interface_reflection(part, alb), alb, None
    alb_m = replace(alb, rd=model_units(alb.rd, opts.subsurface, opts.weighting, eta))
    g = diffuse_factor(part, alb_m, opts.subsurface, opts.weighting)
    return interface_reflection(part, alb_m, diffuse_factor=g), alb_m, g


def fit_system(ir, fit_basis, opts, eta, gram=False):
    """The NNLS of the interface reflection ``ir`` over ``fit_basis`` (PAPER.md §4; :func:`fit_lumitexels_csr`)."""
    return fit_lumitexels_csr(ir.wi_local, ir.wo_local, ir.r_cos, ir.offsets, fit_basis, valid=ir.valid,
                              space=opts.space, interpolation=opts.interpolation, eta=surface_eta(opts, eta),
                              cosine_in_data=True,
                              chunk_size=opts.chunk_size, gram=gram)


def drop_unphysical(c, fit_basis, eta, max_albedo):
    """Set rows whose surface term's directional albedo exceeds ``max_albedo`` to NaN (in place); returns them."""
    bad = np.isfinite(c).all(axis=1) & ~(surface_albedo(c, fit_basis, eta=eta) <= max_albedo)
    c[bad] = np.nan
    return bad


def fit_summary(fit: LumitexelFit):
    return fit.coeffs, fit.relative_residual, fit.condition, fit.n_samples


def full_basis_tile(tile, albedo, fit_basis, opts, eta):
    """One tile's full-basis NNLS: coeffs (n, K), relative residual, condition, samples."""
    fits = [fit_system(weighted_interface(part, alb, opts, eta)[0], fit_basis, opts, eta)
            for part, alb, _ in parts(tile, albedo, opts)]
    return fit_summary(LumitexelFit.concatenate(fits))


def sub_tile(tile, rows):
    """The lumitexels of some of a tile's surfels (local ``rows``, in that order) as a tile of their own."""
    lo, hi = tile.offsets[rows], tile.offsets[rows + 1]
    counts = hi - lo
    q = np.repeat(lo - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + np.arange(int(counts.sum()))
    off = np.zeros(rows.size + 1, np.int64)
    np.cumsum(counts, out=off[1:])
    return LumitexelTile(start=0, stop=int(rows.size), offsets=off, camera=np.asarray(tile.camera)[q],
                         light=np.asarray(tile.light)[q], fr_cos=np.asarray(tile.fr_cos)[q],
                         position=tile.position[rows], normal=tile.normal[rows],
                         light_position=tile.light_position, camera_center=tile.camera_center)


def sample_tile(tile, albedo, rows, fit_basis, opts, eta, solve=True):
    """Some of a tile's lumitexels (local ``rows``): their full-basis NNLS and their systems' normal equations.

    The system of :func:`faceskin.fit.specular.fit_lumitexels_csr`
    (``A_p = diag(s) T``, ``s = cbrt(cos_i Fr(eta, cos_i))``, ``y = cbrt(R_cos)``
    in cube-root space). Returns ``(coeffs, relative residual, condition,
    samples)`` (None without ``solve``) and ``(G (m, K, K), b (m, K), ||y||^2 (m,))``.
    """
    rows = np.asarray(rows, dtype=np.int64)
    K = fit_basis.n_basis
    if rows.size == 0:
        fit = (np.zeros((0, K)), np.zeros(0), np.zeros(0), np.zeros(0, np.int32)) if solve else None
        return fit, (np.zeros((0, K, K)), np.zeros((0, K)), np.zeros(0))
    sub = sub_tile(tile, rows)
    alb = albedo_rows(albedo, rows)
    fits, grams = [], []
    for part, alb_p, _ in parts(sub, alb, opts):
        ir = weighted_interface(part, alb_p, opts, eta)[0]
        if solve:
            fit, g = fit_system(ir, fit_basis, opts, eta, gram=True)
            fits.append(fit)
        else:
            g = lumitexel_systems(ir.wi_local, ir.wo_local, ir.r_cos, ir.offsets, fit_basis, valid=ir.valid,
                                  space=opts.space, interpolation=opts.interpolation, eta=surface_eta(opts, eta),
                                  cosine_in_data=True).gram()
        grams.append(g)
    gram = tuple(np.concatenate([g[i] for g in grams]) for i in range(3))
    return (fit_summary(LumitexelFit.concatenate(fits)) if solve else None), gram


def nmf_tile(tile, albedo, nmf_set, opts, eta, refine=False):
    """One tile's k-basis NNLS for each basis of ``nmf_set`` (first: the main model's), and the refinements.

    ``nmf_set`` is ``(basis, groups)``: one table holding every NMF basis's
    columns (gathered once per sample) and each basis's column range
    (:func:`nmf_set`). Returns ``([(coeffs, relative residual, condition,
    samples) per basis], refined rd or None, refined normals or None)``; the
    refinements (``refine``) are against the first basis's fitted surface term
    ``Fr(eta, cos_i) fs cos_i`` (PAPER.md §1).
    """
    combined, groups = nmf_set
    per_basis = [[] for _ in groups]
    rd_out = albedo.rd.copy() if refine else None
    n_out = albedo.normal.copy() if refine and opts.refine_normals else None
    for part, alb, s_ in parts(tile, albedo, opts):
        ir, alb_m, g = weighted_interface(part, alb, opts, eta)
        systems = lumitexel_systems(ir.wi_local, ir.wo_local, ir.r_cos, ir.offsets, combined, valid=ir.valid,
                                    space=opts.space, interpolation=opts.interpolation,
                                    eta=surface_eta(opts, eta), cosine_in_data=True)
        fits = [systems.solve(g) for g in groups]
        for acc, fit in zip(per_basis, fits):
            acc.append(fit)
        if not refine:
            continue
        ci = np.clip(ir.cos_i[systems.rows], 0.0, 1.0)
        s_cos = np.zeros(ir.r_cos.size)
        s_cos[systems.rows] = surface_brdf(systems.surface(fits[0].coeffs, groups[0]), ci, eta,
                                           fresnel=opts.surface_fresnel) * ci
        if opts.refine_normals:
            nrm = refine_normals(part, alb.normal, s_cos, eta=eta)
            n_out[s_] = nrm
            alb, alb_m = replace(alb, normal=nrm), replace(alb_m, normal=nrm)
        if g is None:
            rd_out[s_] = refine_albedo(part, alb, s_cos)
        else:  # in the model's units under its own weighting, kept in the paper's as the pipeline's maps are
            g = diffuse_factor(part, alb_m, opts.subsurface, opts.weighting)
            rd_out[s_] = paper_units(refine_albedo(part, alb_m, s_cos, diffuse_factor=g), opts.subsurface,
                                     opts.weighting, eta)
    return [fit_summary(LumitexelFit.concatenate(acc)) for acc in per_basis], rd_out, n_out


def nmf_set(fit_bases: list) -> tuple:
    """``(one BRDFBasis holding every basis's columns, [(c0, c1) per basis])`` for :func:`nmf_tile`."""
    if len(fit_bases) == 1:
        return fit_bases[0], [(0, fit_bases[0].n_basis)]
    groups, c0 = [], 0
    for b in fit_bases:
        groups.append((c0, c0 + b.n_basis))
        c0 += b.n_basis
    names = [f"b{i}_{name}" for i, b in enumerate(fit_bases) for name in b.names]
    tables = np.concatenate([b.tables for b in fit_bases], axis=1)
    return BRDFBasis(tables=tables, names=names, space=fit_bases[0].space), groups
