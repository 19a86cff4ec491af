"""A SkinModel as the web viewer's assets: binary buffers and one ``scene.json`` of constants.

The page (``viewer/`` at the top of the repository, built into
``faceskin/viewer/static/``) renders the model itself (ARCHITECTURE.md "The
model"): the surface term ``Fr(eta, cos_i) fs`` from the model's own basis
BRDFs and coefficient maps, the subsurface term by texture-space diffusion
with the sum-of-Gaussians table of :mod:`faceskin.render.sum_of_gaussians`
(the ``"texture"`` integrator of :class:`faceskin.render.renderer.Renderer`).
This module converts a model into what the page reads:

* ``mesh_positions.bin`` (V, 3) float32 mm, ``mesh_uvs.bin`` (V, 2) float32
  (glTF convention, v down), ``mesh_indices.bin`` (F, 3) uint32;
* ``albedo.bin``, ``translucency.bin``, ``normal.bin``, ``stretch.bin``: (S, S, 4)
  float16 RGBA, row 0 at the top (the model's maps; the stretch map of
  :func:`faceskin.render.diffusion.stretch_map`, mm per texel along u and v,
  with the uv coverage in the third channel);
* ``coeffs.bin``: (G, S, S, 4) float16, the coefficients of the basis BRDFs
  that any texel uses, four per layer, each times its basis' scale;
* ``basis.bin``: (N_TH, N_TD, G * (N_PD + 2), 4) float16, the same basis
  BRDFs in the model's fit space resampled to a coarser half/difference grid
  (:func:`resample_basis`), divided by their scale (float16 holds < 65504;
  the product ``c_k b_k`` is unchanged in either fit space), ``phi_d`` padded by
  one bin at each end of each group (its period ``pi``: hardware filtering
  wraps like :func:`faceskin.model.brdf._trilinear_corners`);
* ``sog.bin``: (ceil(K / 4), n_rd, n_tr, 4) float16, the sum-of-Gaussians
  energy fractions ``w_k / Rd`` of the model's eta and subsurface profile;
* ``scene.json``: eta, fit space, surface Fresnel, the grids' sizes and axes,
  the Gaussians' variances, a default camera, lights placed like the dome's
  (:func:`faceskin.rig.dome.geodesic_lights`), an environment as directional
  samples (:func:`faceskin.render.lights.environment_samples`), and reference
  values the page checks its shader chunks against (``checks``);
* with a database's traits (:mod:`faceskin.viewer.traits`): ``scene.json``'s
  ``traits`` (names; each trait's coefficient change at weight 1, in the
  page's units ``d_k scale_k``; the energy target), ``edit_region.bin`` (S, S)
  uint8 (255 where the edits apply) and ``energy_rows.bin`` (T, G, 4) float32,
  the rows of :func:`faceskin.model.energy.energy_rows` over the page's
  coefficients (``row_k / scale_k``); the basis BRDFs the changes touch are
  in the basis texture even where no texel uses them yet.

Everything is made in memory: the server serves these bytes, nothing is
written beside the model.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from faceskin.errors import InputError
from faceskin.model import halfdiff
from faceskin.model.energy import energy_project, energy_rows, energy_target
from faceskin.model.fresnel import fresnel_reflectance
from faceskin.model.skin import SkinModel, surface_brdf
from faceskin.render.cameras import default_camera
from faceskin.render.diffusion import stretch_map
from faceskin.render.lights import environment_samples
from faceskin.render.sum_of_gaussians import default_sog_table, sog_weights
from faceskin.rig.dome import geodesic_lights

__all__ = ["BASIS_SHAPE", "FLOAT16_LIMIT", "ViewerAssets", "build_assets", "default_environment", "resample_basis",
           "rgba16", "viewer_lights"]

BASIS_SHAPE = (90, 30, 30)
"""(theta_h, theta_d, phi_d) bins of the page's basis textures: theta_h at the MERL resolution (its square-root
mapping already resolves the specular peak), theta_d and phi_d averaged 3 and 6 to 1."""

FLOAT16_LIMIT = 32768.0
"""Largest value a basis texture stores: a basis whose fit-space maximum exceeds it is divided by a scale."""

SCHEMA = 1


@dataclass(eq=False)
class ViewerAssets:
    """The page's files for one model: ``files`` maps a name (``scene.json``, ``basis.bin``, ...) to its bytes."""

    scene: dict
    files: dict[str, bytes] = field(default_factory=dict)


def resample_basis(tables: np.ndarray, shape: tuple[int, int, int] = BASIS_SHAPE) -> np.ndarray:
    """Box-average MERL tables ``[1458000, K]`` (in their fit space) onto a coarser half/diff grid.

    Parameters
    ----------
    tables : (1458000, K) array_like, the fit space's values (cube roots in the cube-root space:
        averaging and interpolating in the fit space, then cubing, as :meth:`BRDFBasis.evaluate` does)
    shape : (n_theta_h, n_theta_d, n_phi_d), each dividing (90, 90, 180)

    Returns
    -------
    (n_theta_h, n_theta_d, n_phi_d, K) float64; bin ``(i, j, k)`` covers MERL bins ``i * 90 / n_theta_h ...``
    along each axis (the same square-root mapping of theta_h, linear theta_d and phi_d).
    """
    t = np.asarray(tables)
    full = (halfdiff.N_THETA_H, halfdiff.N_THETA_D, halfdiff.N_PHI_D)
    if t.ndim != 2 or t.shape[0] != halfdiff.N_SAMPLES:
        raise InputError(f"tables must be ({halfdiff.N_SAMPLES}, K), got {t.shape}")
    nh, nd, npd = (int(s) for s in shape)
    if any(n < 1 or f % n for n, f in zip((nh, nd, npd), full)):
        raise InputError(f"basis shape {shape} must divide {full}")
    k = t.shape[1]
    a = t.reshape(nh, full[0] // nh, nd, full[1] // nd, npd, full[2] // npd, k).astype(np.float64)
    return a.mean(axis=(1, 3, 5))


def viewer_lights(model: SkinModel, n: int = 4, *, irradiance: float = 0.5) -> list:
    """``n`` of the dome's LEDs (:func:`~faceskin.rig.dome.geodesic_lights`, 150 on a 1 m sphere), spread over its front.

    The frontmost light and ones ever further round, each giving ``irradiance`` at the head centre.
    """
    dome = geodesic_lights(150, 1000.0, irradiance=irradiance)
    picks = np.linspace(0, 60, n).astype(int) if n > 1 else np.array([0])
    return [dome[int(i)] for i in picks]


def default_environment(height: int = 16, width: int = 32) -> np.ndarray:
    """A simple HDR sky (lat-long, linear): radiance 0.06 above the horizon, 0.015 below, brighter towards +y."""
    theta = (np.arange(height) + 0.5) / height * np.pi
    up = np.cos(theta)[:, None, None]
    sky = np.where(up > 0, 0.03 + 0.03 * up, 0.015) * np.array([0.9, 0.95, 1.05])
    return np.broadcast_to(sky, (height, width, 3)).astype(np.float64).copy()


def rgba16(a: np.ndarray, fill: float = 0.0) -> bytes:
    """A map ``(S, S)`` or ``(S, S, C <= 4)`` as the page's float16 RGBA bytes, the missing channels ``fill``."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None]
    out = np.full(a.shape[:-1] + (4,), fill, dtype=np.float16)
    out[..., :a.shape[-1]] = a
    return out.tobytes()


def _camera_json(cam) -> dict:
    return {"K": np.asarray(cam.K).tolist(), "R": np.asarray(cam.R).tolist(), "t": np.asarray(cam.t).tolist(),
            "width": int(cam.width), "height": int(cam.height)}


def build_assets(model: SkinModel, *, basis_shape: tuple[int, int, int] = BASIS_SHAPE, n_lights: int = 4,
                 environment: np.ndarray | None = None, env_samples: int = 16, traits=None) -> ViewerAssets:
    """The viewer's files for ``model`` (module docstring); the model is validated first.

    Parameters
    ----------
    model : SkinModel
    basis_shape : keyword-only, the basis textures' (theta_h, theta_d, phi_d) bins (:func:`resample_basis`)
    n_lights : keyword-only, point lights placed like the dome's (:func:`viewer_lights`)
    environment : keyword-only, lat-long (H, W, 3) linear radiance (default :func:`default_environment`)
    env_samples : keyword-only, its median-cut directional samples (lights without shadows on the page)
    traits : keyword-only, a :class:`faceskin.viewer.traits.ViewerTraits` of this model (the trait sliders), or None
    """
    if not isinstance(model, SkinModel):
        raise InputError(f"model must be a SkinModel, got {type(model).__name__}")
    model.validate()
    mesh = model.mesh
    size = model.size
    files: dict[str, bytes] = {}
    files["mesh_positions.bin"] = np.ascontiguousarray(mesh.vertices, dtype=np.float32).tobytes()
    files["mesh_uvs.bin"] = np.ascontiguousarray(mesh.uvs, dtype=np.float32).tobytes()
    files["mesh_indices.bin"] = np.ascontiguousarray(mesh.faces, dtype=np.uint32).tobytes()
    files["albedo.bin"] = rgba16(model.albedo)
    files["translucency.bin"] = rgba16(model.translucency)
    files["normal.bin"] = rgba16(model.normal)
    stretch, covered = stretch_map(mesh, size)
    fill = float(np.median(stretch[covered]))  # uncovered texels: any finite width (they carry no light)
    stretch = np.where(covered[..., None], stretch, fill)
    files["stretch.bin"] = rgba16(np.concatenate([stretch, covered[..., None].astype(np.float64)], axis=-1))

    # the surface term: the basis BRDFs some texel uses (the others contribute exactly 0) or a trait moves
    coeffs = np.asarray(model.coeffs, dtype=np.float64)
    touched = coeffs.reshape(-1, coeffs.shape[-1]).max(axis=0) > 0.0
    if traits is not None:
        touched |= np.any(np.asarray(traits.deltas) != 0.0, axis=0)
    used = np.flatnonzero(touched)
    if used.size == 0:
        used = np.array([0])
    tables = resample_basis(model.basis.tables[:, used], basis_shape)
    peak = np.abs(tables).reshape(-1, used.size).max(axis=0)
    scale = np.where(peak > FLOAT16_LIMIT, peak / FLOAT16_LIMIT, 1.0)
    groups = int(math.ceil(used.size / 4))
    nh, nd, npd = basis_shape
    tex = np.zeros((nh, nd, groups, npd + 2, 4))
    cmaps = np.zeros((groups, size, size, 4))
    for j, k in enumerate(used):
        g, ch = divmod(j, 4)
        b = tables[..., j] / scale[j]
        tex[:, :, g, 1:npd + 1, ch] = b
        tex[:, :, g, 0, ch] = b[:, :, -1]   # phi_d is periodic (period pi): one bin of padding at each end
        tex[:, :, g, npd + 1, ch] = b[:, :, 0]
        cmaps[g, :, :, ch] = coeffs[..., k] * scale[j]
    files["basis.bin"] = tex.reshape(nh, nd, groups * (npd + 2), 4).astype(np.float16).tobytes()
    files["coeffs.bin"] = cmaps.astype(np.float16).tobytes()

    # the subsurface term: the sum-of-Gaussians table of the model's eta and profile
    table = default_sog_table(float(model.eta), model.subsurface)
    n_g = table.n_gaussians
    layers = int(math.ceil(n_g / 4))
    sog = np.zeros((layers, table.rd.size, table.log_translucency.size, 4))
    for k in range(n_g):
        sog[k // 4, :, :, k % 4] = table.fractions[:, :, k]
    files["sog.bin"] = sog.astype(np.float16).tobytes()

    cam = default_camera(model, 720)
    lights = viewer_lights(model, n_lights)
    env = environment_samples(default_environment() if environment is None else environment, env_samples)
    scene = {
        "schema": SCHEMA,
        "eta": float(model.eta),
        "fit_space": model.fit_space,
        "surface_fresnel": bool(model.surface_fresnel),
        "subsurface": model.subsurface,
        "weighting": model.weighting,
        "map_size": size,
        "mesh": {"vertices": int(mesh.n_vertices), "faces": int(mesh.faces.shape[0]),
                 "center": mesh.vertices.mean(axis=0).tolist()},
        "basis": {"shape": list(basis_shape), "merl_shape": [halfdiff.N_THETA_H, halfdiff.N_THETA_D,
                                                                halfdiff.N_PHI_D],
                  "names": [model.basis.names[int(k)] for k in used], "groups": groups,
                  "scale": scale.tolist(), "n_model_basis": int(model.basis.n_basis)},
        "sog": {"variances_mm2": table.variances_mm2.tolist(), "rd": [float(table.rd[0]), float(table.rd[-1]),
                                                                      int(table.rd.size)],
                "log_translucency": [float(table.log_translucency[0]), float(table.log_translucency[-1]),
                                     int(table.log_translucency.size)], "layers": layers, "model": table.model},
        "camera": _camera_json(cam),
        "lights": [{"position": l.position.tolist(), "intensity": l.intensity.tolist(), "name": l.name}
                   for l in lights],
        "environment": {"directions": env.directions.tolist(), "irradiance": env.irradiance.tolist()},
        "files": sorted(files),
    }
    scene["checks"] = _checks(model, used, tables, scale, table)
    if traits is not None:
        scene["traits"], scene["checks"]["edit_coefficients"] = _trait_assets(model, traits, used, scale, files)
        scene["files"] = sorted(files)
    files["scene.json"] = json.dumps(scene).encode()
    return ViewerAssets(scene=scene, files=files)


def _trait_assets(model: SkinModel, traits, used, scale, files: dict) -> tuple[dict, dict]:
    """``scene.json``'s ``traits`` and the ``edit_coefficients`` check; adds the two files (module docstring).

    The check: texels' coefficients ``c`` (some scaled up 3x, past the energy
    bound) moved by each trait at weight +-1, and their edit by the editor's
    own projection (:func:`~faceskin.model.energy.energy_project`) with the
    bound the shader uses (``exact=False``: the editor's own in the linear
    space; in the cube-root space the shader scales by the Minkowski bound,
    the editor by the exact albedo where the bound exceeds the cap), in the page's units.
    """
    groups = int(math.ceil(used.size / 4))
    deltas = np.asarray(traits.deltas, dtype=np.float64)[:, used] * scale[None]
    rows = energy_rows(model.basis, eta=model.eta, surface_fresnel=model.surface_fresnel)[:, used] / scale[None]
    er = np.zeros((rows.shape[0], groups * 4), dtype=np.float32)
    er[:, :used.size] = rows
    files["energy_rows.bin"] = er.tobytes()
    files["edit_region.bin"] = ((np.asarray(traits.region) > 0).astype(np.uint8) * 255).tobytes()
    pad = lambda a: np.pad(a, [(0, 0)] * (a.ndim - 1) + [(0, groups * 4 - used.size)])  # noqa: E731
    doc = {"names": list(traits.names), "delta": pad(deltas).tolist(), "energy_target": energy_target(),
           "n_energy": int(rows.shape[0]), "region_file": "edit_region.bin", "energy_file": "energy_rows.bin"}
    rng = np.random.default_rng(1)
    skin = np.flatnonzero(np.asarray(traits.region).ravel() > 0)
    picks = rng.choice(skin, size=min(16, skin.size), replace=False)
    c = np.asarray(model.coeffs, dtype=np.float64).reshape(-1, model.basis.n_basis)[picks]
    c[::2] *= 3.0  # half of them past the energy bound
    signs = np.where(np.arange(picks.size) % 4 < 2, 1.0, -1.0)
    d = np.asarray(traits.deltas, dtype=np.float64)[np.arange(picks.size) % len(traits.names)] * signs[:, None]
    want, capped = energy_project(c + d, model.basis, eta=model.eta, surface_fresnel=model.surface_fresnel,
                                  exact=False)
    check = {"coeffs": pad(c[:, used] * scale[None]).tolist(), "delta": pad(d[:, used] * scale[None]).tolist(),
             "value": pad(np.asarray(want, dtype=np.float64)[:, used] * scale[None]).tolist(),
             "capped": int(capped)}
    return doc, check


def _checks(model: SkinModel, used, tables, scale, table) -> dict:
    """Reference values of each shader chunk's function, computed by the Python model, for the page to check.

    * ``fresnel_reflectance``: ``Fr(eta, cos)`` at a few cosines;
    * ``surface_brdf``: ``Fr fs`` at a few local direction pairs and coefficient vectors, from the resampled
      tables (what the textures hold: the chunk's interpolation, half/diff angles and fit-space inversion) and,
      for information, from the model's full tables;
    * ``sog_weights``: per-channel weights ``w_k`` at a few ``(Rd, 1/sigma_tr)``.
    """
    rng = np.random.default_rng(0)
    cos = np.array([1.0, 0.9, 0.7, 0.5, 0.3, 0.1, 0.02])
    fr = fresnel_reflectance(cos, model.eta)
    n_pairs = 12
    theta_i = rng.uniform(0.0, 1.3, n_pairs)
    theta_o = rng.uniform(0.0, 1.3, n_pairs)
    phi = rng.uniform(0.0, 2 * np.pi, n_pairs)
    wi = np.stack([np.sin(theta_i), np.zeros(n_pairs), np.cos(theta_i)], axis=1)
    wo = np.stack([np.sin(theta_o) * np.cos(phi), np.sin(theta_o) * np.sin(phi), np.cos(theta_o)], axis=1)
    wi[:3], wo[:3] = wo[:3] * [-1, -1, 1], wo[:3]  # three near-mirror pairs: the specular peak
    coef = rng.uniform(0.0, 1.0, (n_pairs, used.size)) / used.size
    fs = _resampled_fs(tables, coef, wi, wo)
    cube = model.fit_space == "cube-root"
    fresnel = bool(model.surface_fresnel)
    ref = surface_brdf(fs, wi[:, 2], model.eta, cube=cube, fresnel=fresnel)
    full_coef = np.zeros((n_pairs, model.basis.n_basis))
    full_coef[:, used] = coef
    full = model.basis.evaluate(full_coef, wi, wo, interpolation="trilinear")
    full = np.asarray(full) * (fresnel_reflectance(wi[:, 2], model.eta) if fresnel else 1.0)
    rd = np.array([0.1, 0.3, 0.5, 0.8])
    tr = np.array([0.3, 1.0, 2.0, 4.0])
    w = sog_weights(rd, tr, table=table)
    return {
        "fresnel_reflectance": {"cos": cos.tolist(), "value": fr.tolist()},
        "surface_brdf": {"wi": wi.tolist(), "wo": wo.tolist(), "coeffs": (coef * scale[None]).tolist(),
                         "value": np.asarray(ref).tolist(), "full_table": np.asarray(full).ravel().tolist()},
        "sog_weights": {"rd": rd.tolist(), "translucency": tr.tolist(), "value": w.tolist()},
    }


def _resampled_fs(tables: np.ndarray, coef: np.ndarray, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """``sum_k c_k b_k`` (fit space) trilinearly interpolated on the resampled grid, as the page's textures do."""
    nh, nd, npd, _ = tables.shape
    out = np.empty(wi.shape[0])
    for n in range(wi.shape[0]):
        th, _, td, pd = halfdiff.halfdiff_one(*wi[n], *wo[n])
        ch, cd, cp = halfdiff.continuous_bins_one(th, td, pd)  # MERL continuous bins (90, 90, 180)
        ch, cd, cp = ch * nh / 90.0, cd * nd / 90.0, cp * npd / 180.0

        def axis(c, m):
            u = min(max(c - 0.5, 0.0), m - 1.0)
            i0 = min(int(u), m - 2) if m > 1 else 0
            return i0, u - i0

        i0, fh = axis(ch, nh)
        j0, fd = axis(cd, nd)
        u = cp - 0.5
        k0 = int(math.floor(u))
        fp = u - k0
        v = 0.0
        for a, wa in ((0, 1 - fh), (1, fh)):
            for b, wb in ((0, 1 - fd), (1, fd)):
                for c, wc in ((0, 1 - fp), (1, fp)):
                    v += wa * wb * wc * float(tables[i0 + a, j0 + b, (k0 + c) % npd] @ coef[n])
        out[n] = v
    return out

