"""Local features added to a face: moles, freckles, beard follicles and stubble (§11, "local features").

Features are drawn as the ground-truth maps draw them
(:func:`faceskin.synth.maps.ground_truth_maps`): Poisson points on the
mesh's triangles with a density from the region weights
(:func:`faceskin.synth.noise.sample_surface`, at the triangle centroids'
:func:`faceskin.synth.regions.region_masks`), splatted into the maps as
area-conserving Gaussian spots of a physical size
(:func:`faceskin.synth.noise.splat_spots`, coverage capped at 1):

==========  ===============================  ==========  =====================================================
feature     where (density)                  radius mm   changes
==========  ===============================  ==========  =====================================================
freckles    cheeks + 0.8 nose + 0.15         0.4-1.3     Rd ``*= 1 - k_f cov``, ``k_f = (0.35, 0.45, 0.55)``
            forehead, not lips / eyes        (count)     (melanin absorbs blue most)
moles       anywhere but lips / eyes         0.7-1.8     Rd ``*= 1 - k_m cov``, ``k_m = (0.70, 0.78, 0.82)``;
            (count)                                      raised: height ``+= 0.25 mm cov``; less oil:
                                                         coefficients ``*= 1 - 0.6 cov``
follicles   beard weight x strength x 0.35   0.05-0.08   Rd ``-> (1 - 0.9 cov) Rd + 0.9 cov hair``, hair =
            mm^-2 (strength in [0, 1])                   (0.035, 0.028, 0.022); pits: height ``-= 0.03 mm cov``;
                                                         stubble shadow Rd ``*= 1 - 0.85 s beard (0.28, 0.25, 0.20)``
==========  ===============================  ==========  =====================================================

The height change bends the normal map (first-order bump mapping, Blinn
1978): with the surface's uv tangents ``T_u``, ``T_v`` (mm per texel, the
mesh triangle's uv Jacobian) and the height's central differences ``h_u``,
``h_v`` (mm per texel),

    n' ~ n + s (h_u (n x T_v) + h_v (T_u x n)) / |T_u x T_v|,
    s = sign((T_u x T_v) . n),

renormalised; texels where the height has no gradient keep their normal bit
for bit. Rd stays in ``(0, 1)`` (every change is a convex combination or a
factor in [0, 1]) and coefficients stay non-negative and only shrink
(energy conserving if they were).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from faceskin.errors import InputError
from faceskin.geometry.uv_raster import rasterize_uv, uv_jacobians
from faceskin.model.skin import SkinModel
from faceskin.synth.noise import sample_surface, splat_spots
from faceskin.synth.regions import is_whole_head, region_masks

__all__ = ["FEATURES", "FeatureSpec", "add_features", "bump_normal_map", "parse_features"]

FEATURES = ("freckles", "moles", "follicles")
FOLLICLE_DENSITY = 0.35
"""Beard follicles per mm^2 at full strength (the ground truth's)."""
HAIR_RGB = np.array([0.035, 0.028, 0.022])
FRECKLE_K = np.array([0.35, 0.45, 0.55])
MOLE_K = np.array([0.70, 0.78, 0.82])
STUBBLE_K = np.array([0.28, 0.25, 0.20])


@dataclass(frozen=True)
class FeatureSpec:
    """What to add: expected numbers of freckles and moles, beard strength in [0, 1], sizes (mm)."""

    freckles: float = 0.0
    moles: float = 0.0
    follicles: float = 0.0
    freckle_radius_mm: tuple = (0.4, 1.3)
    mole_radius_mm: tuple = (0.7, 1.8)
    follicle_radius_mm: tuple = (0.05, 0.08)
    mole_height_mm: float = 0.25
    pit_depth_mm: float = 0.03

    def __post_init__(self):
        for name in FEATURES:
            v = float(getattr(self, name))
            if not np.isfinite(v) or v < 0:
                raise InputError(f"feature {name}={v} must be >= 0")
        if self.follicles > 1:
            raise InputError(f"follicles={self.follicles} is a beard strength in [0, 1]")
        for name in ("freckle_radius_mm", "mole_radius_mm", "follicle_radius_mm"):
            lo, hi = getattr(self, name)
            if not (0 < lo <= hi):
                raise InputError(f"{name} must be 0 < low <= high, got {(lo, hi)}")

    @property
    def empty(self) -> bool:
        return self.freckles == 0 and self.moles == 0 and self.follicles == 0


def parse_features(text: str) -> FeatureSpec:
    """``"freckles=200,moles=3,follicles=0.6"`` -> :class:`FeatureSpec`."""
    values = {}
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep or name not in FEATURES:
            raise InputError(f"bad feature {part!r}; features: {', '.join(f + '=N' for f in FEATURES)}")
        try:
            values[name] = float(value)
        except ValueError:
            raise InputError(f"feature {name} needs a number, got {value!r}") from None
    return FeatureSpec(**values)


def _tangents(model: SkinModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``T_u``, ``T_v`` (H, W, 3), mm per texel, and the chart mask, from the mesh's uv Jacobians."""
    mesh, size = model.mesh, model.size
    face, _, _ = rasterize_uv(mesh, size)
    jac, ok = uv_jacobians(mesh, size)  # mm per texel along u (columns) and v (rows)
    chart = face >= 0
    tu = np.zeros((size, size, 3))
    tv = np.zeros((size, size, 3))
    tu[chart] = jac[face[chart], :, 0]
    tv[chart] = jac[face[chart], :, 1]
    return tu, tv, chart & ok[np.maximum(face, 0)]


def bump_normal_map(model: SkinModel, normal, height) -> np.ndarray:
    """The normal map bent by a height change ``height (H, W)`` mm (module docstring)."""
    n = np.asarray(normal, dtype=np.float64)
    h = np.asarray(height, dtype=np.float64)
    if h.shape != n.shape[:2]:
        raise InputError(f"height {h.shape} does not match the normal map {n.shape[:2]}")
    tu, tv, ok = _tangents(model)
    hp = np.pad(h, 1, mode="edge")
    h_u = 0.5 * (hp[1:-1, 2:] - hp[1:-1, :-2])
    h_v = 0.5 * (hp[2:, 1:-1] - hp[:-2, 1:-1])
    sel = ok & ((h_u != 0) | (h_v != 0))
    out = np.asarray(normal, dtype=np.float32).copy()
    if not sel.any():
        return out
    m = np.cross(tu[sel], tv[sel])
    area = np.linalg.norm(m, axis=1)
    ns = n[sel]
    s = np.sign(np.einsum("ij,ij->i", m, ns))
    s[s == 0] = 1.0
    d = (h_u[sel][:, None] * np.cross(ns, tv[sel]) + h_v[sel][:, None] * np.cross(tu[sel], ns))
    new = ns + s[:, None] * d / np.maximum(area, 1e-12)[:, None]
    new /= np.linalg.norm(new, axis=1, keepdims=True)
    out[sel] = new.astype(np.float32)
    return out


def add_features(model: SkinModel, spec: FeatureSpec, *, landmarks, albedo=None, normal=None, coeffs=None,
                 region_weight=None, seed: int | np.random.Generator = 0) -> tuple[dict, dict]:
    """Add the features of ``spec`` (module docstring) to the maps (default: the model's).

    Parameters
    ----------
    model : SkinModel (its mesh and size)
    spec : FeatureSpec
    landmarks : FaceLandmarks of the mesh (:func:`faceskin.edit.regions.face_landmarks`)
    albedo, normal, coeffs : maps to start from (the model's by default)
    region_weight : (H, W), optional; features fall only where it is positive (default everywhere)
    seed : int or Generator

    Returns
    -------
    maps : {"albedo", "normal", "coeffs"} float32
    counts : {"freckles", "moles", "follicles"}: features drawn, and "changed_normals": texels whose normal changed
    """
    rng = np.random.default_rng(seed)
    size = model.size
    a = np.asarray(model.albedo if albedo is None else albedo, dtype=np.float64).copy()
    n0 = np.asarray(model.normal if normal is None else normal, dtype=np.float32)
    c = np.asarray(model.coeffs if coeffs is None else coeffs, dtype=np.float32).copy()
    mesh = model.mesh
    reg_t = region_masks(mesh.vertices[mesh.faces].mean(axis=1), landmarks,
                         whole_head=is_whole_head(mesh, landmarks))
    gate = np.ones(len(mesh.faces))
    if region_weight is not None:  # the region at each triangle's centroid texel
        rw = np.asarray(region_weight, dtype=np.float64)
        cuv = mesh.uvs[mesh.faces].mean(axis=1)
        col = np.clip((cuv[:, 0] * size).astype(int), 0, size - 1)
        row = np.clip((cuv[:, 1] * size).astype(int), 0, size - 1)
        gate = (rw[row, col] > 0).astype(np.float64)
    height = np.zeros((size, size))
    counts = {}
    if spec.freckles > 0:
        dens = (reg_t["cheeks"] + 0.8 * reg_t["nose"] + 0.15 * reg_t["forehead"]) * (1 - reg_t["lips"]) \
            * (1 - reg_t["eyes"]) * gate
        _, uv, sc = sample_surface(mesh, dens, rng, expected=spec.freckles)
        r = rng.uniform(*spec.freckle_radius_mm, size=uv.shape[0])
        cov = np.clip(splat_spots(size, uv, sc, r, rng.uniform(0.6, 1.0, size=uv.shape[0]), cap=True), 0, 1)
        a *= 1.0 - cov[..., None] * FRECKLE_K
        counts["freckles"] = int(uv.shape[0])
    if spec.moles > 0:
        dens = (1 - reg_t["lips"]) * (1 - reg_t["eyes"]) * gate
        _, uv, sc = sample_surface(mesh, dens, rng, expected=spec.moles)
        r = rng.uniform(*spec.mole_radius_mm, size=uv.shape[0])
        cov = np.clip(splat_spots(size, uv, sc, r, np.ones(uv.shape[0]), cap=True), 0, 1)
        a *= 1.0 - cov[..., None] * MOLE_K
        c *= (1.0 - 0.6 * cov[..., None]).astype(np.float32)
        height += spec.mole_height_mm * cov
        counts["moles"] = int(uv.shape[0])
    if spec.follicles > 0:
        dens = spec.follicles * FOLLICLE_DENSITY * reg_t["beard"] * gate
        _, uv, sc = sample_surface(mesh, dens, rng)
        r = rng.uniform(*spec.follicle_radius_mm, size=uv.shape[0])
        cov = np.clip(splat_spots(size, uv, sc, r, np.ones(uv.shape[0]), cap=True), 0, 1)
        # the stubble shadow over the beard region (texel weights), then the hairs
        beard = np.zeros((size, size))
        tex_weight = _texel_beard(model, landmarks)
        beard[:] = tex_weight * (1.0 if region_weight is None else (np.asarray(region_weight) > 0))
        a *= 1.0 - (0.85 * spec.follicles) * beard[..., None] * STUBBLE_K
        fc = 0.9 * cov[..., None]
        a = (1.0 - fc) * a + fc * HAIR_RGB
        height -= spec.pit_depth_mm * cov
        counts["follicles"] = int(uv.shape[0])
    normal_out = bump_normal_map(model, n0, height) if np.any(height) else n0.copy()
    counts["changed_normals"] = int(np.any(normal_out != n0, axis=-1).sum())
    return {"albedo": np.clip(a, 0.0, 0.999).astype(np.float32), "normal": normal_out, "coeffs": c}, counts


def _texel_beard(model: SkinModel, landmarks) -> np.ndarray:
    from faceskin.analysis.skin_texels import skin_texels

    tex = skin_texels(model)
    out = np.zeros(tex.chart.shape)
    out[tex.chart] = region_masks(tex.points[tex.chart], landmarks,
                                  whole_head=is_whole_head(model.mesh, landmarks))["beard"]
    return out
