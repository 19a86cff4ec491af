"""The maps every export target is built from, derived once from a :class:`SkinModel`.

From the model's ``(Rd, 1/sigma_tr, eta, NMF surface BRDF, object-space normals)``:

* ``albedo``: ``Rd`` itself (RGB, linear; sRGB-encoded only in PNGs);
* ``mfp``: the reduced mean free path ``1/sigma_t'`` (RGB, mm) of the
  medium the dipole assigns to ``(Rd, 1/sigma_tr)``: ``alpha'`` by inverting
  the model's total reflectance ``Rd(alpha')`` (``SubsurfaceModel.reduced_albedo_clipped``),
  then ``sigma_t' = sigma_tr / sqrt(3 (1 - alpha'))`` (ARCHITECTURE.md "The
  model"; Jensen et al. 2001, Eq. 5 with ``sigma_tr = sqrt(3 sigma_a sigma_t')``).
  pbrt-v4's ``subsurface`` material (``mfp``) inverts its own albedo
  relation from ``(reflectance, mfp)``, so ``(Rd, 1/sigma_t')`` is the pair
  it takes;
* ``translucency``: the model's own ``1/sigma_tr`` (RGB, mm), the diffusion
  length that Cycles' Random Walk (Skin) takes as ``Subsurface Radius``
  (:mod:`faceskin.export.blender_scene`);
* ``alpha``, ``scale``: the per-texel GGX fit of the surface term
  (:mod:`faceskin.export.specular_fit`);
* ``normal_tangent``: the tangent-space normal map with the vertex
  ``normals`` and ``tangents`` it belongs to (:mod:`faceskin.export.tangents`).

:func:`write_common_textures` writes them under ``textures/`` for the scene
files that reference them by relative path.
"""

from __future__ import annotations

import io as _bytes_io
import os
from dataclasses import dataclass
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from faceskin.errors import InputError
from faceskin.export.specular_fit import SpecularFit, fit_specular
from faceskin.export.tangents import tangent_space_normal_map, vertex_tangents
from faceskin.geometry.uv_raster import rasterize_uv
from faceskin.io.exr import write_channels, write_rgb
from faceskin.model import bssrdf
from faceskin.model.color import srgb_encode
from faceskin.model.dipole import coefficients_from_alpha_translucency
from faceskin.model.fresnel import diffuse_fresnel_reflectance_exact, fresnel_reflectance
from faceskin.model.skin import SkinModel

__all__ = ["ExportMaps", "TEXTURES", "derive_maps", "diffuse_albedo_factor", "png_bytes", "texture_pngs", "write_common_textures", "write_faceskin_maps"]

TEXTURES = {
    "base_color": "textures/base_color.png",          # Rd, sRGB 8-bit
    "normal": "textures/normal.png",                  # tangent-space normals, (n + 1) / 2, linear 8-bit
    "metallic_roughness": "textures/metallic_roughness.png",  # glTF: G = sqrt(alpha), B = metallic = 0
    "specular": "textures/specular.png",              # glTF KHR_materials_specular: A = s / s_max
    "albedo": "textures/albedo.exr",                  # Rd, linear float
    "mfp": "textures/mfp.exr",                        # 1/sigma_t', mm, RGB
    "translucency": "textures/translucency.exr",      # 1/sigma_tr, mm, RGB
    "alpha": "textures/alpha.exr",                    # GGX alpha in R = G = B
    "roughness": "textures/roughness.exr",            # sqrt(alpha) in R = G = B
    "specular_scale": "textures/specular_scale.exr",  # s in R = G = B
}
"""Relative paths of the shared textures (:func:`write_common_textures`)."""


@dataclass(eq=False)
class ExportMaps:
    """Maps derived from one model for the export targets (module docstring).

    Attributes
    ----------
    albedo : (S, S, 3) float32, Rd
    mfp : (S, S, 3) float32, reduced mean free path ``1/sigma_t'``, mm
    translucency : (S, S, 3) float32, the model's ``1/sigma_tr``, mm
    sigma_s_prime, sigma_a : (S, S, 3) float32, mm^-1
    specular : SpecularFit
    normal_tangent : (S, S, 3) float32, unit tangent-space normals
    vertex_normals : (V, 3) float64, unit
    vertex_tangents : (V, 4) float64, glTF tangents
    covered : (S, S) bool, texels some triangle covers
    eta : float
    """

    albedo: np.ndarray
    mfp: np.ndarray
    translucency: np.ndarray
    sigma_s_prime: np.ndarray
    sigma_a: np.ndarray
    specular: SpecularFit
    normal_tangent: np.ndarray
    vertex_normals: np.ndarray
    vertex_tangents: np.ndarray
    covered: np.ndarray
    eta: float

    @property
    def scale_max(self) -> float:
        """Largest specular scale (>= 1): glTF's ``specularColorFactor`` carries it, the texture ``s / s_max``."""
        return float(max(1.0, float(self.specular.scale.max())))


def diffuse_albedo_factor(eta: float) -> float:
    """``Ft(eta, 1) (1 - F_dr,ext(eta))``: the albedo at normal incidence of the BRDF approximation, per unit Rd.

    The model's BRDF approximation of its subsurface term is
    ``Ft(eta, n.wi) Ft(eta, n.wo) Rd / pi`` (PAPER.md §3, the "paper"
    weighting); light arriving along the normal leaves with the albedo
    ``Ft(eta, 1) (1/pi) ∫ Ft(eta, n.wo) n.wo dwo Rd = Ft(eta, 1) (1 - F_dr,ext) Rd``
    (``F_dr,ext`` the diffuse Fresnel reflectance for light from outside,
    :func:`faceskin.model.fresnel.diffuse_fresnel_reflectance_exact`). A
    Lambertian (Mitsuba's ``diffuse``) or a renderer that reproduces its
    albedo as the total diffuse reflectance (Cycles' random walk) is given
    ``Rd`` times this factor.

    >>> round(diffuse_albedo_factor(1.3), 4)
    0.9229
    """
    ft = 1.0 - float(fresnel_reflectance(1.0, eta))
    return ft * (1.0 - float(diffuse_fresnel_reflectance_exact(eta, inside=False)))


def derive_maps(model: SkinModel) -> ExportMaps:
    """Derive every target's maps from a validated model (module docstring)."""
    model.validate()
    sub = bssrdf.get(model.subsurface)
    rd = np.asarray(model.albedo, np.float64)
    # the largest Rd the model reflects means no absorption (sigma_s' undetermined): stay just below it
    rd_safe = np.minimum(rd, 0.999 * sub.largest_rd(model.eta))
    alpha_prime = sub.reduced_albedo_clipped(rd_safe, model.eta)
    s_p, s_a = coefficients_from_alpha_translucency(alpha_prime, np.asarray(model.translucency, np.float64))
    normals = model.mesh.vertex_normals()
    tangents = vertex_tangents(model.mesh, normals)
    face, _, _ = rasterize_uv(model.mesh, model.size)
    return ExportMaps(
        albedo=rd.astype(np.float32),
        mfp=(1.0 / (s_p + s_a)).astype(np.float32),
        translucency=np.asarray(model.translucency, np.float32),
        sigma_s_prime=s_p.astype(np.float32),
        sigma_a=s_a.astype(np.float32),
        specular=fit_specular(model),
        normal_tangent=tangent_space_normal_map(model.mesh, model.normal, normals, tangents).astype(np.float32),
        vertex_normals=normals,
        vertex_tangents=tangents,
        covered=face >= 0,
        eta=float(model.eta),
    )


def png_bytes(image, *, srgb: bool = False) -> bytes:
    """8-bit PNG of an ``(H, W, C)`` image in [0, 1] (C = 1, 3 or 4), sRGB-encoded when ``srgb`` (colour only)."""
    a = np.asarray(image, np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4):
        raise InputError(f"PNG texture must be (H, W, 1|3|4), got {a.shape}")
    a = np.clip(np.nan_to_num(a), 0.0, 1.0)
    if srgb:
        a = a.copy()
        a[..., :3] = srgb_encode(a[..., :3])
    code = np.rint(a * 255.0).astype(np.uint8)
    if code.shape[2] == 1:
        code = code[..., 0]
    buf = _bytes_io.BytesIO()
    iio.imwrite(buf, code, extension=".png")
    return buf.getvalue()


def texture_pngs(maps: ExportMaps) -> dict[str, bytes]:
    """The four PNG textures (glTF, Blender, Mitsuba and pbrt read the same files)."""
    rough = maps.specular.roughness
    mr = np.stack([np.ones_like(rough), rough, np.zeros_like(rough)], axis=2)
    spec = np.concatenate([np.ones(rough.shape + (3,)), (maps.specular.scale / maps.scale_max)[..., None]], axis=2)
    return {
        "base_color": png_bytes(maps.albedo, srgb=True),
        "normal": png_bytes(0.5 * (maps.normal_tangent + 1.0)),
        "metallic_roughness": png_bytes(mr),
        "specular": png_bytes(spec),
    }


def write_common_textures(root: str | os.PathLike, maps: ExportMaps) -> dict[str, str]:
    """Write :data:`TEXTURES` under ``root``; returns the name -> relative path table."""
    root = Path(root)
    (root / "textures").mkdir(parents=True, exist_ok=True)
    for name, data in texture_pngs(maps).items():
        (root / TEXTURES[name]).write_bytes(data)
    grey = lambda a: np.repeat(np.asarray(a, np.float32)[..., None], 3, axis=2)  # noqa: E731
    write_rgb(root / TEXTURES["albedo"], maps.albedo)
    write_rgb(root / TEXTURES["mfp"], maps.mfp)
    write_rgb(root / TEXTURES["translucency"], maps.translucency)
    write_rgb(root / TEXTURES["alpha"], grey(maps.specular.alpha))
    write_rgb(root / TEXTURES["roughness"], grey(maps.specular.roughness))
    write_rgb(root / TEXTURES["specular_scale"], grey(maps.specular.scale))
    return dict(TEXTURES)


def write_faceskin_maps(root: str | os.PathLike, model: SkinModel) -> dict[str, str]:
    """The model's own maps, as the bundle stores them (EXR, its channel names), under ``root/faceskin/``.

    The basis tables (hundreds of MB) are not copied: the scene's ``extras``
    name the source bundle and the basis digest instead.
    """
    root = Path(root)
    out = {}
    for name, channels in (("albedo", ["R", "G", "B"]), ("translucency", ["R", "G", "B"]),
                           ("normal", ["X", "Y", "Z"]),
                           ("coeffs", [f"c{k}" for k in range(model.basis.n_basis)])):
        rel = f"faceskin/{name}.exr"
        write_channels(root / rel, np.asarray(getattr(model, name), np.float32), channels)
        out[name] = rel
    return out
