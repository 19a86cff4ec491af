"""The faceskin renderer: a ``SkinModel`` seen by calibrated cameras under lights.

One engine serves ``faceskin render`` and the virtual dome (ARCHITECTURE.md,
data flow). Radiance towards the camera (ARCHITECTURE.md "The model")::

    L = Fr(eta, wi) fs(x, wi, wo) E(wi)                                    surface
      + Ft(eta, wo) (1/pi) ∫ Rd(|xi - x|) Ft(eta, wi) E(xi) dA(xi)          subsurface

with ``E = I cos(theta_i) / d^2`` (shadowed) for each light sample. The
subsurface integral is evaluated by one of

* ``"hierarchical"`` — Jensen & Buhler 2002 point-based integration over
  texture surfels (:mod:`faceskin.render.subsurface`), the reference;
* ``"texture"`` — texture-space diffusion with a sum-of-Gaussians fit of the
  dipole (d'Eon & Luebke 2007; :mod:`faceskin.render.diffusion`), the fast
  path of the dome and of previews;
* ``"brdf"`` — the BRDF approximation ``Ft Ft Rd / pi`` (no spatial transport);
* ``"none"``.

A texel's (a surfel's) irradiance is its area mean over
:data:`IRRADIANCE_SUPERSAMPLING`^2 sub-texel samples, not its centre's value:
point values alias a shadow edge into texel steps, which the hierarchy's near
field and the texture's narrow blurs then draw. In the ``"texture"`` mode the
grid itself blurs by ``g = (f^2 - 1) / (12 f^2) + 1/6`` texels^2 per axis (the
area mean's box, the bilinear lookup's tent), which the blurs leave out
(:class:`~faceskin.render.diffusion.TextureDiffusion`'s
``grid_variance_texels2``); a Gaussian narrower than that cannot come out of
the grid with its own width, and those narrower than
:data:`SHARP_SIGMA_TEXELS` irradiance texels (about ``sqrt(g)``) are
evaluated at the camera samples, with the samples' own shadow rays. With ``RenderOptions.adaptive_spp``
:meth:`Renderer.render` renders the :func:`edge_pixels` of its first pass again
with more samples (silhouettes, hard shadow edges). Both against brute-force
references: ``benchmarks/convergence.py``.

Every render also returns the component images of the paper's Figure 12:
surface only, subsurface only, BRDF approximation only.

Shading uses the model's normal map (object space) for the surface and
subsurface terms and the triangle's normal for the horizon / self-shadow test.
Shadow rays leave the surface ``SHADOW_OFFSET_MM`` along the geometric
normal. The surface term's coefficient map is
re-expressed exactly on its numerical rank (:func:`compress_coefficients`) so
that a pixel gathers ``r <= K`` table values instead of ``K``. The camera
samples read every map (normal, albedo, coefficients, translucency) through
its mip chain, trilinearly at the sample's ray-differential footprint
(:mod:`faceskin.render.mipmap`, built once per renderer); where a texel is
larger than the sample spacing that is the map's own bilinear lookup.

Execution. Primary visibility is the caster's z-buffer rasterisation
(:meth:`~faceskin.geometry.raycast.RayCaster.camera_faces`, equal to ray
casting up to ties); shadow rays are traced by Embree 4 from inside the
kernels, 16 coherent rays per packet (:mod:`faceskin.geometry.embree`). Every
per-sample step (hit point, attributes, map lookups, shadows,
shading) runs in numba kernels built from the same per-batch functions
(:func:`~faceskin.render.camera_samples.hit_samples`,
:func:`~faceskin.render.direct_lighting.light_range`,
:func:`~faceskin.render.direct_lighting.shade_range`):
:meth:`Renderer.view` stores the samples in a :class:`View` (the subsurface
modes need them), while :meth:`Renderer.render` in the ``"brdf"`` and ``"none"``
modes runs everything fused -- one task per thread, each rasterising bands of
:data:`~faceskin.geometry.rasterize.BAND` image rows into its own buffers and
shading them row by row, without per-sample image arrays; its images equal
``shade(view(camera), lights)`` bit for bit
(``tests/render/test_renderer_fused.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from faceskin.errors import GeometryError, InputError
from faceskin.geometry.camera_rays import fixed_origin_constants, sample_positions, sample_ray_matrix
from faceskin.geometry.raycast import RayCaster
from faceskin.model import angular, bssrdf
from faceskin.model.brdf import BRDFBasis
from faceskin.model.calibration import Camera, Light
from faceskin.model.dipole import coefficients_from_rd_translucency
from faceskin.model.skin import SkinModel, local_frame
from faceskin.model.texture import sample_bilinear
from faceskin.render.camera_samples import view_kernel
from faceskin.render.diffusion import COARSE_SIGMA_TEXELS
from faceskin.render.direct_lighting import (SHADOW_EPSILON_MM, SHADOW_OFFSET_MM, direct_image_kernel,
                                             direct_view_kernel)
from faceskin.render.lights import DirectionalSamples, PointSamples, disk_samples, environment_samples
from faceskin.render.mipmap import build_mipmap
from faceskin.render.splat import radiance_kernel, splat_kernel
from faceskin.render.subsurface import dipole_constants
from faceskin.render.subsurface_source import (IRRADIANCE_SUPERSAMPLING, SUPERSAMPLING_MIN_PIXELS, SubsurfaceSource,
                                              normalize)

__all__ = ["IRRADIANCE_SUPERSAMPLING", "SHADOW_EPSILON_MM", "SHADOW_OFFSET_MM", "SHARP_SIGMA_TEXELS", "SUBSURFACE_MODES",
           "SUPERSAMPLING_MIN_PIXELS", "RenderOptions", "RenderResult", "Renderer",
           "View", "compress_coefficients", "edge_pixels", "emitter_samples", "shading_frames"]

SUBSURFACE_MODES = ("hierarchical", "texture", "brdf", "none")
SHARP_SIGMA_TEXELS = 0.5
"""The "texture" mode evaluates a Gaussian of its sum-of-Gaussians profile narrower than this many irradiance
texels at the camera samples (:meth:`Renderer._sharp_exitance`) instead of blurring it on the texture.

About ``sqrt(g)``, ``g = 1/16 + 1/6`` texels^2 the variance the grid adds at the default supersampling 2
(module docstring): a narrower Gaussian cannot come out of the grid with its own width, a wider one is
no delta at the pixel scale; 0.5 measured better than 0.34 and 1.0 on the convergence
benchmark's 512^2 head (``benchmarks/README.md``, ``convergence.py``)."""


# ------------------------------------------------------------------ options ---

@dataclass
class RenderOptions:
    """Renderer settings.

    Attributes
    ----------
    subsurface : one of SUBSURFACE_MODES (default "hierarchical")
    surface : include the surface (oil layer) term
    interpolation : BRDF table lookup, "trilinear" or "nearest"
    spp : samples per pixel (a stratified ``sqrt(spp) x sqrt(spp)`` grid; box filter)
    eps : hierarchical solid-angle threshold (None: the module default)
    irradiance_size : resolution of the texture surfels that carry irradiance
        for the subsurface term (None: the model's map size, at most 1024)
    irradiance_supersampling : a texel's irradiance is the area mean of this many x this many sub-texel
        samples (:data:`IRRADIANCE_SUPERSAMPLING`, the default; 1: the texel centre's point value, whose
        shadow edges alias into texel steps); None: :data:`IRRADIANCE_SUPERSAMPLING` where a texel spans
        more than :data:`SUPERSAMPLING_MIN_PIXELS` pixels of the views made before the irradiance texels
        are (the dome's, the render's), else 1 (:meth:`Renderer.supersampling`)
    disk_samples : points per disk light (``Light.radius > 0``): soft shadows
    env_samples : directional samples of an environment map (median cut)
    workers : threads for the BRDF gathers (None: all cores)
    surface_fresnel : multiply the surface BRDF by ``Fr(eta, n . wi)`` as the skin
        model defines (default; a model with ``surface_fresnel=False`` is never
        multiplied). ``False`` renders the tabulated BRDF itself
        (raw materials, comparisons with other renderers).
    diffusion_coarse_sigma : the "texture" mode's coarse grids
        (:data:`faceskin.render.diffusion.COARSE_SIGMA_TEXELS`, the default);
        None blurs every Gaussian on the full texture (2x slower at 1024^2).
    adaptive_spp : samples per pixel (a square number > spp) of a second pass over the pixels where the
        first one finds an edge (:func:`edge_pixels`: partly covered, or a radiance step to a neighbour of
        more than ``adaptive_threshold``): silhouettes and hard shadow edges box filtered without
        stair steps (None: one pass)
    adaptive_threshold : the relative radiance step that marks an edge pixel
    sharp_sigma_texels : the "texture" mode evaluates the profile's Gaussians narrower than this many
        irradiance texels at the camera samples (:data:`SHARP_SIGMA_TEXELS`, the default) and leaves
        the grid's own variance out of the blurs; 0 blurs every Gaussian on the texture with its full
        variance (with ``irradiance_supersampling=1``: d'Eon & Luebke's plain scheme, what the web viewer
        implements)
    near_sub_texels : the "hierarchical" mode sums its near field over the sub-texel irradiance samples
        (:mod:`faceskin.render.near_field`; default) instead of over the surfels (their area means)
    gather_sigma_texels : the "texture" mode evaluates the profile's Gaussians narrower than this many
        irradiance texels at the camera samples, from the sub-texel irradiance and the sample's own
        (:mod:`faceskin.render.sample_gather`; the picture settings:
        :data:`~faceskin.render.sample_gather.GATHER_SIGMA_TEXELS`); 0 (the default, the dome's): the
        Gaussians narrower than ``sharp_sigma_texels`` as deltas and the rest on the texture
    near_core : the "hierarchical" mode's near field takes the camera sample's own irradiance (its own shadow
        rays) within :data:`~faceskin.render.near_field.CORE_RADIUS_FACTOR` sub-texels of it (default)
    profile : the subsurface model by name (:mod:`faceskin.model.bssrdf`)
        instead of the model's own ``subsurface`` (None: the model's)
    mipmap : look the maps up trilinearly in their mip chains at each camera sample's footprint
        (:mod:`faceskin.render.mipmap`; default); False: the bilinear lookup of the maps themselves at
        every footprint (what a renderer without mip-mapping draws; references, comparisons)
    weighting : the directional weighting instead of the model's (None: the model's).
        ``"angular"`` multiplies the transmitted irradiance by the incidence
        gain and the subsurface radiance by the exit shape
        (:mod:`faceskin.model.angular`), each at its point's reduced albedo;
        the BRDF approximation takes the gain's hemispherical mean.
    """

    subsurface: str = "hierarchical"
    surface: bool = True
    interpolation: str = "trilinear"
    spp: int = 1
    eps: float | None = None
    irradiance_size: int | None = None
    irradiance_supersampling: int | None = IRRADIANCE_SUPERSAMPLING
    disk_samples: int = 1
    env_samples: int = 64
    workers: int | None = None
    surface_fresnel: bool = True
    diffusion_coarse_sigma: float | None = COARSE_SIGMA_TEXELS
    adaptive_spp: int | None = None
    adaptive_threshold: float = 0.05
    sharp_sigma_texels: float = SHARP_SIGMA_TEXELS
    near_sub_texels: bool = True
    near_core: bool = True
    gather_sigma_texels: float = 0.0
    profile: str | None = None
    weighting: str | None = None
    mipmap: bool = True

    def __post_init__(self):
        if self.subsurface not in SUBSURFACE_MODES:
            raise InputError(f"subsurface must be one of {SUBSURFACE_MODES}, got {self.subsurface!r}")
        if self.interpolation not in ("trilinear", "nearest"):
            raise InputError(f"interpolation must be 'trilinear' or 'nearest', got {self.interpolation!r}")
        if self.irradiance_supersampling is not None and int(self.irradiance_supersampling) < 1:
            raise InputError(f"irradiance_supersampling must be >= 1, got {self.irradiance_supersampling}")
        if int(self.spp) < 1:
            raise InputError(f"spp must be >= 1, got {self.spp}")
        if self.adaptive_spp is not None and int(self.adaptive_spp) <= int(self.spp):
            raise InputError(f"adaptive_spp must exceed spp ({self.spp}), got {self.adaptive_spp}")
        if not self.gather_sigma_texels >= 0:
            raise InputError(f"gather_sigma_texels must be >= 0, got {self.gather_sigma_texels}")
        if not self.adaptive_threshold > 0:
            raise InputError(f"adaptive_threshold must be > 0, got {self.adaptive_threshold}")
        if self.profile is not None:
            bssrdf.get(self.profile)
        if self.weighting is not None:
            bssrdf.check_weighting(self.weighting)


@dataclass(eq=False)
class RenderResult:
    """Images of one render, (H, W, 3) float32 linear radiance.

    ``radiance = surface + subsurface``; ``brdf`` is the BRDF-approximation
    diffuse term alone (Figure 12); ``coverage`` (H, W) is the fraction of
    pixel samples that hit the face.
    """

    radiance: np.ndarray
    surface: np.ndarray
    subsurface: np.ndarray
    brdf: np.ndarray
    coverage: np.ndarray


@dataclass(eq=False)
class View:
    """Camera rays traced once, with everything the shading needs per sample."""

    camera: Camera
    pixel: np.ndarray        # (N,) flat pixel index of each sample
    weight: float            # 1 / spp
    position: np.ndarray     # (N, 3) mm
    normal: np.ndarray       # (N, 3) shading normal (normal map)
    gnormal: np.ndarray      # (N, 3) triangle normal, facing the camera side of the surface
    uv: np.ndarray           # (N, 2)
    wo: np.ndarray           # (N, 3) unit, towards the camera
    ft_o: np.ndarray         # (N,) Ft(eta, n . wo)
    rd: np.ndarray           # (N, 3) albedo Rd
    weights: np.ndarray      # (N, r) compressed surface coefficients
    frame: np.ndarray        # (N, 3, 3) rows t, b, n of the local shading frame
    wo_local: np.ndarray     # (N, 3) wo in that frame
    footprint: np.ndarray | None = None  # (N,) uv footprint of each sample (faceskin.render.mipmap.uv_footprint)
    constants: np.ndarray | None = None  # (N, 3, 4) dipole constants (hierarchical)
    extra: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.pixel.shape[0])


# ------------------------------------------------------- coefficient rank ---

def compress_coefficients(coeffs: np.ndarray, basis: BRDFBasis, *, rtol: float = 1e-6):
    """Re-express a coefficient map exactly on its numerical rank.

    With ``C`` the (texels, K) coefficient matrix and ``C = W V^T`` its
    truncated SVD (rank ``r``, relative Frobenius residual <= ``rtol``), the
    model's surface BRDF ``sum_k c_k t_k`` equals ``sum_j w_j T_j`` with
    ``T = t V`` (``[1458000, r]``); in the cube-root space the same linear
    combination is cubed afterwards. Returns ``(weights (H, W, r), T basis)``;
    ``T`` may hold negative values (it is not a BRDF, only a change of basis).
    When ``r == K`` the original coefficients and basis are returned.
    """
    h, w, k = coeffs.shape
    c = coeffs.reshape(-1, k).astype(np.float64)
    gram = c.T @ c
    evals, evecs = np.linalg.eigh(gram)
    order = np.argsort(evals)[::-1]
    evals, evecs = np.clip(evals[order], 0.0, None), evecs[:, order]
    total = evals.sum()
    if total <= 0.0:
        return coeffs.astype(np.float32), basis
    tail = total - np.cumsum(evals)  # squared residual after keeping j + 1 components
    r = int(np.argmax(tail <= (rtol ** 2) * total)) + 1
    if r >= k:
        return coeffs.astype(np.float32), basis
    v = evecs[:, :r]
    weights = (c @ v).astype(np.float32).reshape(h, w, r)
    tables = np.empty((basis.tables.shape[0], r), dtype=np.float32)
    step = 1 << 17
    for s in range(0, tables.shape[0], step):
        tables[s:s + step] = basis.tables[s:s + step].astype(np.float64) @ v
    return weights, BRDFBasis(tables, tuple(f"svd{j}" for j in range(r)), basis.space,
                              {"compressed_from": list(basis.names), "rank": r})


def shading_frames(n: np.ndarray) -> np.ndarray:
    """(N, 3, 3) orthonormal frames with rows ``t, s, n`` (:func:`faceskin.model.skin.local_frame`)."""
    return np.stack(local_frame(n), axis=1)




def emitter_samples(lights, options: RenderOptions) -> list:
    """Normalise lights into a list of PointSamples / DirectionalSamples.

    ``lights``: a Light, a list of Lights, PointSamples, DirectionalSamples, an
    (H, W, 3) lat-long environment map, or a list mixing these.
    """
    items = lights if isinstance(lights, (list, tuple)) else [lights]
    out = []
    for item in items:
        if isinstance(item, Light):
            out.append(disk_samples(item, options.disk_samples) if item.radius > 0 and options.disk_samples > 1
                       else PointSamples(item.position[None], item.intensity[None]))
        elif isinstance(item, (PointSamples, DirectionalSamples)):
            out.append(item)
        elif isinstance(item, np.ndarray) and item.ndim == 3:
            out.append(environment_samples(item, options.env_samples))
        else:
            raise InputError(f"cannot use {type(item).__name__} as a light")
    if not out:
        raise InputError("no lights given")
    return out


# ----------------------------------------------------------------- renderer ---

class Renderer(SubsurfaceSource):
    """Renders a :class:`~faceskin.model.skin.SkinModel`.

    The view-independent subsurface source (irradiance at the texture surfels, the surfel tree, the
    texture-space diffusion) comes from :class:`~faceskin.render.subsurface_source.SubsurfaceSource`.

    Parameters
    ----------
    model : SkinModel
    options : RenderOptions, optional
    caster : RayCaster, optional
        Reuse an Embree scene of ``model.mesh``.
    """

    def __init__(self, model: SkinModel, options: RenderOptions | None = None, *, caster: RayCaster | None = None):
        self.model = model
        self.options = options or RenderOptions()
        if model.mesh.uvs is None:
            raise GeometryError(f"mesh '{model.mesh.name}' has no uvs: the model's maps cannot be looked up")
        self.caster = caster or RayCaster(model.mesh, n_threads=None)
        self.eta = float(model.eta)
        # the model's subsurface option (model.bssrdf): its profile (texture mode) and directional weighting
        self.profile = bssrdf.get(self.options.profile or model.subsurface).name
        if self.options.subsurface == "hierarchical" and self.profile != "dipole":
            raise InputError(f"the 'hierarchical' integrator evaluates the dipole only; the model's subsurface is "
                             f"{self.profile!r}: use RenderOptions(subsurface='texture')")
        # the weighting relative to the paper's Ft Ft / pi, which the integrators and kernels apply
        self.weighting = self.options.weighting or model.weighting
        self.weighting_scale = bssrdf.weighting_scale(self.eta, self.weighting)
        self._subsurface_model = bssrdf.get(self.profile)
        if self.options.surface:
            self._weights, self._tables = compress_coefficients(model.coeffs, model.basis)
        else:  # no surface term: no coefficient lookups
            self._weights = np.zeros(model.coeffs.shape[:2] + (1,), np.float32)
            self._tables = BRDFBasis(np.zeros((model.basis.tables.shape[0], 1), np.float32), ("none",),
                                     model.basis.space)
        self._irr = None  # texture surfels for the subsurface term (built lazily)
        self._pixel_mm = None  # the finest pixel footprint (mm at the face) of the views made so far
        self._tex_state = None
        self._tex_state_sharp = None  # (size, size, 3) summed weights of the sharp Gaussians, or None
        self._tex_state_gather = None  # the gathered Gaussians' weights and sub-texel grid, or None
        self._source_memo = None  # inside render(): (emitter ids, emitters, _subsurface_source's result)
        # contiguous inputs of the per-sample kernels, in the dtypes sample_bilinear reads them in
        mesh = model.mesh
        self._mesh_arrays = (np.ascontiguousarray(mesh.faces, dtype=np.int64),
                             np.ascontiguousarray(self.caster.vertex_normals, dtype=np.float64),
                             np.ascontiguousarray(mesh.uvs, dtype=np.float64),
                             np.ascontiguousarray(self.caster.face_normals, dtype=np.float64))
        # every map as a mip chain (atlas, levels), built once per renderer (faceskin.render.mipmap)
        self._mips = {name: self._mip_chain(m) for name, m in
                      (("normal", model.normal), ("albedo", model.albedo), ("weights", self._weights))}
        self._map_arrays = tuple(a for name in ("normal", "albedo", "weights")
                                 for a in (self._mips[name].atlas, self._mips[name].levels))

    def _mip_chain(self, texture: np.ndarray):
        """A map's mip chain (:func:`~faceskin.render.mipmap.build_mipmap`); level 0 alone without options.mipmap."""
        return build_mipmap(texture, levels=None if self.options.mipmap else 1)

    # ............................................................ views ...
    def _grid(self, spp) -> tuple[int, int]:
        spp = int(spp or self.options.spp)
        m = int(round(np.sqrt(spp)))
        if m * m != spp:
            raise InputError(f"spp must be a square number (1, 4, 9, 16, ...), got {spp}")
        return spp, m

    def _embree_args(self):
        """Embree function table, scene handle and centring shift for the kernels."""
        sc = self.caster.scene
        return sc.functions, sc.handle, np.ascontiguousarray(self.caster.shift, dtype=np.float64)

    def view(self, camera: Camera, *, spp: int | None = None, pixels: np.ndarray | None = None) -> View:
        """Trace the camera's primary rays (stratified ``spp`` per pixel) and look up the maps.

        Sample ``(kx, ky)`` of pixel ``(col, row)`` is at ``(col + (kx + 0.5)/m, row + (ky + 0.5)/m)``,
        ``m = sqrt(spp)``; the samples of a View are ordered by pixel, then sample.
        ``pixels``: an (H, W) bool mask; only the samples of those pixels are kept.
        """
        spp, m = self._grid(spp)
        face = self.caster.camera_faces(camera, samples_per_side=m)
        samples = np.flatnonzero(face >= 0)
        if pixels is not None:
            samples = samples[np.asarray(pixels, dtype=bool).ravel()[samples // spp]]
        if samples.size == 0:
            raise GeometryError(f"camera '{camera.name}' sees no part of the face")
        # a pixel's footprint at the mesh's bounding-box centre (the caster's shift), for supersampling()
        pixel_mm = float(np.linalg.norm(camera.center - self.caster.shift)) / float(camera.K[0, 0])
        self._pixel_mm = pixel_mm if self._pixel_mm is None else min(self._pixel_mm, pixel_mm)
        n, r = samples.size, self._weights.shape[2]
        position, normal, gnormal, wo, rd = (np.empty((n, 3)) for _ in range(5))
        uv, ft_o, ok, footprint = np.empty((n, 2)), np.empty(n), np.empty(n, dtype=bool), np.empty(n)
        weights, frame, wo_local = np.empty((n, r), np.float32), np.empty((n, 3, 3)), np.empty((n, 3))
        view_kernel(samples, face, camera.width, m, sample_positions(camera.width, m),
                    sample_positions(camera.height, m), camera.center, sample_ray_matrix(camera),
                    fixed_origin_constants(self.caster.triangles, camera.center), *self._mesh_arrays,
                    *self._map_arrays, self.eta, position, normal, gnormal, uv, wo, ft_o, rd, weights, frame,
                    wo_local, ok, footprint)
        arrays = [samples, position, normal, gnormal, uv, wo, ft_o, rd, weights, frame, wo_local, footprint]
        if not ok.all():  # float64 refinement found the ray parallel to the triangle: no hit
            arrays = [np.ascontiguousarray(a[ok]) for a in arrays]
        samples, position, normal, gnormal, uv, wo, ft_o, rd, weights, frame, wo_local, footprint = arrays
        view = View(camera=camera, pixel=samples // spp, weight=1.0 / spp, position=position, normal=normal,
                    gnormal=gnormal, uv=uv, wo=wo, ft_o=ft_o, rd=rd, weights=weights, frame=frame, wo_local=wo_local,
                    footprint=footprint)
        if self.options.subsurface == "hierarchical":
            if "translucency" not in self._mips:
                self._mips["translucency"] = self._mip_chain(self.model.translucency)
            tr = np.maximum(self._mips["translucency"].lookup(uv, footprint), 1e-3)
            ssp, sa = coefficients_from_rd_translucency(np.clip(rd, 1e-4, 0.999), tr, self.eta)
            view.constants = dipole_constants(ssp, sa, eta=self.eta)
        return view

    def _shading_normal(self, uv: np.ndarray, smooth: np.ndarray, gn: np.ndarray) -> np.ndarray:
        """The normal map at ``uv``; where it is empty (zero) or faces away from ``gn``, the mesh's smooth normal."""
        n = normalize(sample_bilinear(self.model.normal, uv))
        bad = ~np.isfinite(n).all(axis=1) | (np.einsum("ij,ij->i", n, gn) <= 0.0)
        n[bad] = smooth[bad]
        return n

    # ...................................................... angular ...
    def exit_factor(self, view: View) -> np.ndarray | None:
        """The ``"angular"`` weighting's exit shape ``b(alpha', n.wo)`` (N, 3) at the view's samples; None otherwise."""
        factors = self._angular_view(view)
        return None if factors is None else factors[0]

    def _angular_view(self, view: View):
        """``(exit shape b, the incidence gain's hemispherical mean)`` (N, 3) each at a view's samples, or None.

        Both at the samples' ``alpha'``, found once; the mean gain is the BRDF
        approximation's incidence factor.
        """
        if self.weighting != "angular":
            return None
        key = ("angular", self.profile, self.eta)
        if key not in view.extra:  # light independent: found once per view, not once per light
            alpha = self.view_alpha(view)
            cos_o = np.clip(np.einsum("ij,ij->i", view.normal, view.wo), 0.0, 1.0)
            view.extra[key] = (angular.exit_shape(alpha, cos_o[:, None], self.eta),
                               angular.mean_incidence_gain(alpha, self.eta))
        return view.extra[key]

    def view_alpha(self, view: View) -> np.ndarray:
        """``alpha'`` (N, 3) of the view's samples under the rendered subsurface model, kept in ``view.extra``.

        Light independent: the dome shades every view under each of its lights, and the scipy
        inversion of ``Rd(alpha')`` per light and view was a tenth of its time.
        """
        key = ("alpha", self.profile, self.eta)
        if key not in view.extra:
            view.extra[key] = self.reduced_albedo(view.rd)
        return view.extra[key]

    # .......................................................... shading ...
    def shade(self, view: View, lights) -> RenderResult:
        """All components of one view under ``lights`` (see :func:`emitter_samples`)."""
        return self.shade_views([view], lights)[0]

    def shade_views(self, views: list[View], lights) -> list[RenderResult]:
        """All components of several views under the same lights.

        The subsurface term is view independent up to ``Ft(eta, wo)``: its
        irradiance and integral are computed once for all views.
        """
        emitters = emitter_samples(lights, self.options)
        mode = self.options.subsurface
        direct = None
        if self._reuses_irradiance():  # the sharp Gaussians take E_t / pi from the direct term's shadow rays
            direct = [self._direct(v, emitters, brdf_factor=False) for v in views]
            m = self.subsurface_exitance(views, emitters, sample_irradiance=[d[1] for d in direct])
        else:
            m = self.subsurface_exitance(views, emitters) if mode in ("hierarchical", "texture") else None
        out = []
        for k, view in enumerate(views):
            factors = self._angular_view(view)
            if direct is not None:  # _direct's brdf factor, applied here (weighting "paper" / "normalized")
                surface, brdf = direct[k][0], direct[k][1] * (view.ft_o[:, None] * view.rd)
            else:
                surface, brdf = self._direct(view, emitters, angular_factors=factors)
            if m is not None:
                sss = view.ft_o[:, None] * m[k]
                if factors is not None:
                    sss *= factors[0]
            elif mode == "brdf":
                sss = brdf
            else:
                sss = np.zeros_like(brdf)
            out.append(self.to_images(view, surface, sss, brdf))
        return out

    def shade_radiance(self, views: list[View], lights) -> list[np.ndarray]:
        """The radiance images alone, (H, W, 3) float32 per view: ``shade_views(views, lights)[k].radiance``.

        Equal to it bit for bit; in the ``"texture"`` mode the subsurface
        lookup, the ``Ft(wo)`` factor and the splat are one kernel and no
        component images are made (the virtual dome's path).
        """
        mode = self.options.subsurface
        if mode not in ("hierarchical", "texture"):
            return [r.radiance for r in self.shade_views(views, lights)]
        emitters = emitter_samples(lights, self.options)
        direct = None
        reuse = self._reuses_irradiance()  # builds the texture state: whether there are sharp Gaussians
        if mode == "texture" and self.weighting != "angular" and not reuse:
            m_tex = np.ascontiguousarray(self._texture_diffusion(self.transmitted_irradiance(emitters)))
            m_list = [None] * len(views)
        elif reuse:
            m_tex = np.zeros((1, 1, 3))
            direct = [self._direct(v, emitters, brdf_factor=False) for v in views]
            m_list = self.subsurface_exitance(views, emitters, sample_irradiance=[d[1] for d in direct])
        else:  # per-sample exitances: the hierarchical integral, or the angular weighting's exit shape
            m_tex = np.zeros((1, 1, 3))
            m_list = self.subsurface_exitance(views, emitters)
            for k, view in enumerate(views):
                exit_shape = self.exit_factor(view)
                if exit_shape is not None:
                    m_list[k] = m_list[k] * exit_shape
        out = []
        for k, (view, m) in enumerate(zip(views, m_list)):
            surface = direct[k][0] if direct is not None else self._direct(view, emitters, brdf_factor=False)[0]
            cam = view.camera
            img = np.zeros((cam.height * cam.width, 3), dtype=np.float32)
            radiance_kernel(np.ascontiguousarray(view.pixel, dtype=np.int64), float(view.weight), surface,
                            np.ascontiguousarray(view.ft_o, dtype=np.float64),
                            np.ascontiguousarray(view.uv, dtype=np.float64), m_tex,
                            np.zeros((0, 3)) if m is None else np.ascontiguousarray(m, dtype=np.float64),
                            m is None, img)
            out.append(img.reshape(cam.height, cam.width, 3))
        return out

    def _reuses_irradiance(self) -> bool:
        """Whether the "texture" mode's sharp Gaussians take ``E_t / pi`` from :meth:`_direct` (not angular)."""
        if self.options.subsurface != "texture" or self.weighting == "angular":
            return False
        self._texture_state()
        return self._tex_state_sharp is not None or self._tex_state_gather is not None

    def _shading_args(self):
        opts = self.options
        return (self._tables.tables, self._tables.space == "cube-root", opts.interpolation == "trilinear", self.eta,
                bool(opts.surface_fresnel and self.model.surface_fresnel), bool(opts.surface))

    def _direct(self, view: View, emitters, *, brdf_factor: bool = True, angular_factors=None):
        """Surface term and BRDF-approximation term at the view's samples, (N, 3) each.

        Without ``brdf_factor`` the second is the irradiance sum ``sum Ft(wi) E / pi``, not yet times ``Ft(wo) Rd``.
        ``angular_factors``: the view's :meth:`_angular_view`, if already at hand.
        """
        n = view.n
        surface = np.zeros((n, 3))
        brdf = np.zeros((n, 3))
        where, value, is_point = self._light_arrays(emitters)
        tables, cube, interp, eta, fresnel_surface, do_surface = self._shading_args()
        direct_view_kernel(view.position, view.normal, view.gnormal, view.frame, view.wo_local,
                           np.ascontiguousarray(view.weights, dtype=np.float32), where, value, is_point,
                           *self._embree_args(), tables, cube, interp, eta, fresnel_surface, do_surface, surface,
                           brdf)
        if self.weighting_scale != 1.0:
            brdf *= self.weighting_scale
        if brdf_factor:
            brdf *= view.ft_o[:, None] * view.rd
            if self.weighting == "angular":  # the exit shape, and the incidence gain's hemispherical mean
                exit_shape, mean_gain = angular_factors or self._angular_view(view)
                brdf *= exit_shape * mean_gain
        return surface, brdf

    def to_images(self, view: View, surface, subsurface, brdf) -> RenderResult:
        """Splat per-sample components into (H, W, 3) images (box filter over the pixel's samples)."""
        cam = view.camera
        npx = cam.width * cam.height
        pixel = np.ascontiguousarray(view.pixel, dtype=np.int64)

        def img(values):
            out = np.zeros((npx, 3), dtype=np.float64)
            splat_kernel(pixel, np.ascontiguousarray(values, dtype=np.float64), out)
            return (out * view.weight).reshape(cam.height, cam.width, 3).astype(np.float32)

        s, ss, b = img(surface), img(subsurface), img(brdf)
        cov = (np.bincount(pixel, minlength=npx) * view.weight).reshape(cam.height, cam.width).astype(np.float32)
        return RenderResult(radiance=s + ss, surface=s, subsurface=ss, brdf=b, coverage=cov)

    def render(self, camera: Camera, lights) -> RenderResult:
        """Render one image: trace, shade, splat.

        In the ``"brdf"`` and ``"none"`` subsurface modes the whole render is
        one fused kernel (:func:`~faceskin.render.direct_lighting.direct_image_kernel`); its images equal
        ``shade(view(camera), lights)``. With ``options.adaptive_spp`` the :func:`edge_pixels` of that
        render are rendered again with ``adaptive_spp`` samples and replaced; that second pass reuses the
        first's view-independent subsurface source (:meth:`_subsurface_source`).
        """
        adaptive = self.options.adaptive_spp
        if adaptive is None:
            return self._render_once(camera, lights)
        emitters = emitter_samples(lights, self.options)  # one set of light samples for both passes
        self._source_memo = ()
        try:
            res = self._render_once(camera, emitters)
            mask = edge_pixels(res.radiance, res.coverage, threshold=self.options.adaptive_threshold)
            if not mask.any():
                return res
            fine = self.shade(self.view(camera, spp=int(adaptive), pixels=mask), emitters)
        finally:
            self._source_memo = None
        for name in ("radiance", "surface", "subsurface", "brdf", "coverage"):
            getattr(res, name)[mask] = getattr(fine, name)[mask]
        return res

    def _render_once(self, camera: Camera, lights) -> RenderResult:
        """:meth:`render` with ``options.spp`` samples in every pixel."""
        if self.options.subsurface not in ("brdf", "none"):
            return self.shade(self.view(camera), lights)
        where, value, is_point = self._light_arrays(emitter_samples(lights, self.options))
        spp, m = self._grid(None)
        raster = self.caster.camera_raster(camera, samples_per_side=m)
        if raster is None:  # a triangle crosses the camera's plane: the View path ray casts
            return self.shade(self.view(camera), lights)
        w, h = camera.width, camera.height
        radiance, surface, subsurface, brdf = (np.zeros((h, w, 3), np.float32) for _ in range(4))
        coverage = np.zeros((h, w), np.float32)
        tables, cube, interp, eta, fresnel_surface, do_surface = self._shading_args()
        args = (max(1, min(numba.get_num_threads(), raster.n_bands)), *raster.arrays()[:5], raster.band,
                raster.n_bands, w, h, m, raster.sxs, raster.sys_, camera.center, sample_ray_matrix(camera),
                fixed_origin_constants(self.caster.triangles, camera.center), *self._mesh_arrays,
                *self._map_arrays, eta, where, value, is_point, *self._embree_args(), tables, cube, interp,
                fresnel_surface, do_surface, self.options.subsurface == "brdf", radiance, surface, subsurface, brdf,
                coverage)
        with numba.parallel_chunksize(1):  # the face fills some bands more than others: deal bands out one by one
            direct_image_kernel(*args)
        if not coverage.any():
            raise GeometryError(f"camera '{camera.name}' sees no part of the face")
        return RenderResult(radiance=radiance, surface=surface, subsurface=subsurface, brdf=brdf, coverage=coverage)


def edge_pixels(radiance: np.ndarray, coverage: np.ndarray, *, threshold: float = 0.05) -> np.ndarray:
    """(H, W) bool: pixels a box filter needs more samples for, and their 8 neighbours.

    A pixel is an edge pixel where the face covers it only in part (``0 < coverage < 1``, a
    silhouette) or where its radiance differs from a 4-neighbour's by more than ``threshold``
    times the larger of the two (luminance-like channel sum; a shadow edge, a crease). The mask
    is dilated by one pixel: a pixel next to an edge found at the first pass's sampling may hold
    the edge itself.
    """
    cov = np.asarray(coverage, np.float64)
    y = np.asarray(radiance, np.float64).sum(axis=2)
    edge = (cov > 0) & (cov < 1)
    for axis in (0, 1):
        a = np.take(y, np.arange(y.shape[axis] - 1), axis=axis)
        b = np.take(y, np.arange(1, y.shape[axis]), axis=axis)
        step = np.abs(a - b) > threshold * np.maximum(np.maximum(a, b), 1e-30)
        step &= np.maximum(a, b) > 0
        pad = [(0, 0), (0, 0)]
        pad[axis] = (0, 1)
        edge |= np.pad(step, pad)
        pad[axis] = (1, 0)
        edge |= np.pad(step, pad)
    grown = edge.copy()
    grown[1:] |= edge[:-1]
    grown[:-1] |= edge[1:]
    grown2 = grown.copy()
    grown2[:, 1:] |= grown[:, :-1]
    grown2[:, :-1] |= grown[:, 1:]
    return grown2
