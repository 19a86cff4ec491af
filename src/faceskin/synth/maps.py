"""Ground-truth texture maps of a synthetic subject.

Given a uv-mapped face mesh, its landmarks and the subject's
:class:`~faceskin.synth.traits.Traits`, :func:`ground_truth_maps` bakes every
map of a :class:`~faceskin.model.skin.SkinModel` (PAPER.md §1):

* **albedo** ``Rd`` (RGB): the two-chromophore model of
  :mod:`faceskin.synth.chromophores` applied to melanin and haemoglobin maps
  that vary by region (redder cheeks, nose and lips; darker eyelids; less
  melanin in the lips) and by smooth 3D value noise, plus local features:
  pores (denser on the nose and cheeks), freckles (clustered on the cheeks
  and nose, more for light skin), moles, and for men beard follicles and the
  beard shadow; condition effects (hot: flushed; cold: pale and bluish;
  makeup / powder: an even, lighter cover with less detail).
* **translucency** ``1/sigma_tr`` (RGB, mm): per subject, ``sigma_tr`` at
  the cheek, the forehead and the neck (below the chin) are drawn from the
  statistics of PAPER.md Table 2 and interpolated over the face
  (:mod:`faceskin.synth.translucency`).
* **normal** (object space): the mesh's interpolated normal, bump-mapped
  (Blinn 1978) by a height field of pores, forehead lines, crow's feet and
  nasolabial folds scaled by age.
* **coefficients** over a :class:`~faceskin.model.brdf.BRDFBasis`: an oil
  layer of microfacet lobes (:func:`faceskin.synth.lobes.lobe_weights`) whose
  strength and roughness vary by region (forehead and nose oilier than the
  cheeks) and by condition, plus a little sheen (fine facial hair).

Every map is evaluated per texel at the texel's 3D position
(:func:`faceskin.geometry.surfels.surfels_from_texture`); region masks are
smooth functions of 3D distances to the landmarks
(:func:`faceskin.synth.regions.region_masks`); texels outside the uv chart
are filled by push-pull (:func:`faceskin.geometry.pushpull.fill_holes`), so
every map is finite everywhere. Stochastic detail is drawn on the *surface* (area-weighted
triangles, 3D value noise: :mod:`faceskin.synth.noise`), so a seed gives the
same subject at every map size: only the sampling of the maps changes.

References
----------
.. [1] J. F. Blinn, "Simulation of wrinkled surfaces", SIGGRAPH 1978.
.. [2] K. Perlin, "An image synthesizer", SIGGRAPH 1985 (lattice noise).
.. [3] T. Weyrich et al., "Analysis of human faces using a measurement-based
   skin reflectance model", SIGGRAPH 2006, Table 2 (PAPER.md §7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter

from faceskin.errors import InputError
from faceskin.geometry.pushpull import fill_holes
from faceskin.geometry.surfels import surfels_from_texture
from faceskin.geometry.topology import check_mesh
from faceskin.geometry.uv_raster import uv_jacobians
from faceskin.model.brdf import BRDFBasis
from faceskin.model.checks import finite
from faceskin.model.color import srgb_decode
from faceskin.model.library import lobe_specs_of
from faceskin.model.mesh import TriMesh
from faceskin.synth.chromophores import (
    HAEMOGLOBIN_MAX,
    MELANIN_MAX,
    ChromophoreParams,
    albedo_rgb,
    fit_chromophores,
)
from faceskin.synth.face import FaceLandmarks
from faceskin.synth.lobes import lobe_weights
from faceskin.synth.noise import sample_surface, splat_spots, value_noise
from faceskin.synth.regions import is_whole_head, region_masks
from faceskin.synth.traits import AppearanceParams, Traits, appearance_parameters
from faceskin.synth.translucency import sample_sigma_tr, translucency_at

__all__ = [
    "GroundTruthMaps",
    "SurfaceParams",
    "ground_truth_maps",
]


# ----------------------------------------------------------------------------
# results
# ----------------------------------------------------------------------------
@dataclass(eq=False)
class SurfaceParams:
    """Oil-layer parameters of the surface BRDF (per texel or per point).

    Attributes
    ----------
    roughness : (...) ndarray
        Microfacet roughness ``alpha`` (GGX convention).
    weight : (...) ndarray
        Specular weight: the lobe is ``weight x`` a microfacet BRDF with
        Fresnel reflectance ``f0`` at normal incidence, so its directional
        albedo at normal incidence is about ``weight f0``.
    sheen : (...) ndarray
        Weight of the sheen lobe (fine facial hair).
    f0 : float
        Normal-incidence Fresnel reflectance of the oil layer.
    """

    roughness: np.ndarray
    weight: np.ndarray
    sheen: np.ndarray
    f0: float


@dataclass(eq=False)
class GroundTruthMaps:
    """The ground-truth maps of one subject and the intermediate maps they came from.

    Attributes
    ----------
    albedo : (H, W, 3) float32, ``Rd`` in [1e-4, 0.95]
    translucency : (H, W, 3) float32, ``1/sigma_tr`` in mm
    normal : (H, W, 3) float32, unit object-space normals
    coeffs : (H, W, K) float32, non-negative, in the basis' space
    melanin, haemoglobin : (H, W) float32
        Chromophore volume fractions (after freckles and moles).
    height : (H, W) float32, mm
        Fine-detail height field the normal map was bumped with.
    follicle_density : (H, W) float32, mm^-2
        Expected beard-follicle density (0 for women).
    surface : SurfaceParams
        (H, W) roughness, specular weight and sheen maps.
    regions : dict of str -> (H, W) float32 in [0, 1]
        The region masks of :data:`~faceskin.synth.regions.REGIONS`.
    valid : (H, W) bool
        Texels covered by the uv chart (the others are filled by push-pull).
    sigma_tr_sites : dict of str -> (3,) float64, mm^-1
        The subject's ``sigma_tr`` at "cheek", "forehead" and "neck".
    features : dict of str -> int
        Numbers of pores, freckles, moles and follicles drawn.
    appearance : AppearanceParams
    """

    albedo: np.ndarray
    translucency: np.ndarray
    normal: np.ndarray
    coeffs: np.ndarray
    melanin: np.ndarray
    haemoglobin: np.ndarray
    height: np.ndarray
    follicle_density: np.ndarray
    surface: SurfaceParams
    regions: dict
    valid: np.ndarray
    sigma_tr_sites: dict
    features: dict
    appearance: AppearanceParams



# ----------------------------------------------------------------------------
# colour map
# ----------------------------------------------------------------------------
def _color_map_modulation(color_map, mesh: TriMesh, uv: np.ndarray, params: ChromophoreParams,
                          *, blur_mm: float = 6.0, grid: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Large-scale log-ratios of melanin and haemoglobin read from a colour texture of the mesh.

    The image (sRGB, in the mesh's uv space) is decoded to linear, low-passed
    with a Gaussian of ``blur_mm`` on the surface, block-averaged to
    ``grid x grid``, and each cell's chromophores are fitted
    (:func:`faceskin.synth.chromophores.fit_chromophores`). Returned: the
    logs of the fitted fractions relative to their medians over the cells
    the chart covers, sampled bilinearly at ``uv`` and clipped to [-1, 1].
    """
    img = _decode_color_map(color_map)
    if img.ndim != 3 or img.shape[2] < 3 or img.shape[0] < 8 or img.shape[1] < 8:
        raise InputError(f"color_map must be an (H, W, 3) image of at least 8x8 texels, got {img.shape}")
    img = img[..., :3]
    h, w = img.shape[:2]
    a3 = float(mesh.face_areas().sum())
    t_uv = mesh.uvs[mesh.faces]
    auv = float(0.5 * np.abs((t_uv[:, 1, 0] - t_uv[:, 0, 0]) * (t_uv[:, 2, 1] - t_uv[:, 0, 1])
                             - (t_uv[:, 2, 0] - t_uv[:, 0, 0]) * (t_uv[:, 1, 1] - t_uv[:, 0, 1])).sum())
    px_per_mm = math.sqrt(auv / a3) * math.sqrt(h * w)
    blurred = np.stack([gaussian_filter(img[..., c], blur_mm * px_per_mm, mode="nearest") for c in range(3)], -1)
    ys = (np.arange(grid) + 0.5) / grid
    cells = _bilinear_uv(blurred, np.stack(np.meshgrid(ys, ys), -1).reshape(-1, 2))
    cm, ch = fit_chromophores(np.maximum(cells, 1e-4), params=params)
    cov, _ = surfels_from_texture(mesh, grid)
    rows = np.minimum((cov.uv[:, 1] * grid).astype(int), grid - 1)
    cols = np.minimum((cov.uv[:, 0] * grid).astype(int), grid - 1)
    inside = np.zeros((grid, grid), dtype=bool)
    inside[rows, cols] = True
    lm = np.log(np.maximum(cm.reshape(grid, grid), 1e-4))
    lh = np.log(np.maximum(ch.reshape(grid, grid), 1e-4))
    lm -= np.median(lm[inside])
    lh -= np.median(lh[inside])
    out = []
    for f in (lm, lh):
        out.append(np.clip(_bilinear_uv(f[..., None], uv)[:, 0], -1.0, 1.0))
    return out[0], out[1]


def _decode_color_map(image) -> np.ndarray:
    """Linear RGB of an sRGB image (:func:`faceskin.model.color.srgb_decode`); uint8 is divided by 255 first."""
    x = np.asarray(image)
    x = x.astype(np.float64) / 255.0 if x.dtype == np.uint8 else finite(x, "color_map")
    return srgb_decode(x)


def _bilinear_uv(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Sample an (H, W, C) image at glTF uvs (texel centres at (i + 0.5) / size), clamped at the border."""
    h, w = image.shape[:2]
    x = np.clip(uv[:, 0] * w - 0.5, 0.0, w - 1.0)
    y = np.clip(uv[:, 1] * h - 0.5, 0.0, h - 1.0)
    x0 = np.minimum(x.astype(int), w - 2)
    y0 = np.minimum(y.astype(int), h - 2)
    tx = (x - x0)[:, None]
    ty = (y - y0)[:, None]
    return ((1 - tx) * (1 - ty) * image[y0, x0] + tx * (1 - ty) * image[y0, x0 + 1]
            + (1 - tx) * ty * image[y0 + 1, x0] + tx * ty * image[y0 + 1, x0 + 1])


# ----------------------------------------------------------------------------
# the maps
# ----------------------------------------------------------------------------
def ground_truth_maps(
    mesh: TriMesh,
    landmarks: FaceLandmarks,
    traits: Traits,
    *,
    seed: int | np.random.Generator = 0,
    size: int = 1024,
    basis: BRDFBasis,
    color_map=None,
    f0: float = 0.0278,
) -> GroundTruthMaps:
    """Bake the ground-truth maps of one subject (module docstring).

    Parameters
    ----------
    mesh : TriMesh
        The face, mm, world frame, with uvs (glTF convention).
    landmarks : FaceLandmarks
        Of ``mesh`` (:func:`faceskin.synth.face.find_landmarks`).
    traits : Traits
    seed : int or numpy.random.Generator, optional
        Same seed, same bytes; the subject's features do not depend on ``size``.
    size : int, optional
        Map resolution (texels per side).
    basis : BRDFBasis
        The basis of the coefficient maps (:func:`faceskin.synth.lobes.lobe_weights`).
    color_map : (H, W, 3) array_like, optional
        An sRGB colour texture of ``mesh`` (uint8 or floats in [0, 1]); its
        large-scale variation modulates the melanin and haemoglobin maps
        (:func:`_color_map_modulation`).
    f0 : float, optional
        Normal-incidence Fresnel reflectance of the oil layer (0.0278: eta 1.4).

    Returns
    -------
    GroundTruthMaps
    """
    check_mesh(mesh, need_uvs=True, what="ground_truth_maps")
    if not isinstance(traits, Traits):
        raise InputError(f"traits must be a Traits, got {type(traits).__name__}")
    if not isinstance(basis, BRDFBasis):
        raise InputError(f"basis must be a BRDFBasis, got {type(basis).__name__}")
    rng = np.random.default_rng(seed)
    app = appearance_parameters(traits, rng)
    surf, texels = surfels_from_texture(mesh, size)
    rows, cols = texels[:, 0], texels[:, 1]
    valid = np.zeros((size, size), dtype=bool)
    valid[rows, cols] = True
    pts = surf.position
    whole = is_whole_head(mesh, landmarks)
    reg = region_masks(pts, landmarks, whole_head=whole)
    chrom = ChromophoreParams(eumelanin_ratio=app.eumelanin_ratio, oxygenation=app.oxygenation)

    # --- chromophores: region factors and smooth variation (3D value noise)
    n_low_m = value_noise(pts, rng, scale_mm=30.0)
    n_mid_m = value_noise(pts, rng, scale_mm=6.0)
    n_low_h = value_noise(pts, rng, scale_mm=25.0)
    n_mid_h = value_noise(pts, rng, scale_mm=5.0)
    log_m = np.log(app.melanin) + 0.45 * n_low_m + 0.2 * n_mid_m * app.detail
    log_m += np.log(1.0 - 0.35 * reg["lips"]) + np.log(1.0 + 0.2 * reg["eyes"])
    log_h = np.log(app.haemoglobin) + 0.5 * n_low_h + 0.25 * n_mid_h * app.detail
    log_h += np.log(1.0 + (0.9 + app.flush) * reg["cheeks"] + 0.6 * reg["nose"] + 2.5 * reg["lips"]
                    + 0.25 * reg["chin"] + 0.2 * reg["eyes"])
    if color_map is not None:
        dm, dh = _color_map_modulation(color_map, mesh, surf.uv, chrom)
        log_m += dm
        log_h += dh

    # --- local features, drawn on the surface (independent of the map size)
    cent = mesh.vertices[mesh.faces].mean(axis=1)
    reg_t = region_masks(cent, landmarks, whole_head=whole)
    features = {}
    # pores (per mm^2): denser on the nose and cheeks
    pore_density = 0.12 + 0.45 * reg_t["nose"] + 0.25 * reg_t["cheeks"] + 0.12 * reg_t["forehead"] \
        + 0.15 * reg_t["chin"]
    pore_density *= (1.0 - reg_t["lips"]) * (1.0 - 0.8 * reg_t["eyes"])
    p_pts, p_uv, p_sc = sample_surface(mesh, pore_density, rng)
    p_r = app.pore_scale * rng.uniform(0.05, 0.11, size=p_uv.shape[0])
    features["pores"] = int(p_uv.shape[0])
    pore_cov = splat_spots(size, p_uv, p_sc, p_r, np.full(p_uv.shape[0], app.detail), cap=True)
    pore_dimple = splat_spots(size, p_uv, p_sc, 1.5 * p_r, rng.uniform(0.02, 0.05, size=p_uv.shape[0]) * app.pore_scale,
                         cap=False)
    # freckles: clustered on the cheeks and nose (and age spots above 50)
    freckle_density = reg_t["cheeks"] + 0.8 * reg_t["nose"] + 0.15 * reg_t["forehead"]
    freckle_density = freckle_density * (1.0 - reg_t["lips"]) * (1.0 - reg_t["eyes"])
    n_freckles = app.freckles * app.detail + max(traits.age - 50, 0) * 0.8
    f_pts, f_uv, f_sc = sample_surface(mesh, freckle_density, rng, expected=n_freckles)
    f_r = rng.uniform(0.4, 1.3, size=f_uv.shape[0])
    features["freckles"] = int(f_uv.shape[0])
    freckle = splat_spots(size, f_uv, f_sc, f_r, rng.uniform(0.6, 1.6, size=f_uv.shape[0]), cap=True)
    # moles: anywhere but the lips and eyes
    mole_density = (1.0 - reg_t["lips"]) * (1.0 - reg_t["eyes"])
    m_pts, m_uv, m_sc = sample_surface(mesh, mole_density, rng, expected=app.moles * min(1.0, 2.0 * app.detail))
    m_r = rng.uniform(0.7, 1.8, size=m_uv.shape[0])
    features["moles"] = int(m_uv.shape[0])
    mole = splat_spots(size, m_uv, m_sc, m_r, rng.uniform(1.8, 2.6, size=m_uv.shape[0]), cap=True)
    # beard follicles (men): dense small dark dots in the beard region
    fol_density_t = app.beard * app.beard_density_per_mm2 * reg_t["beard"]
    b_pts, b_uv, b_sc = sample_surface(mesh, fol_density_t, rng)
    b_r = rng.uniform(0.05, 0.08, size=b_uv.shape[0])
    features["follicles"] = int(b_uv.shape[0])
    follicle_cov = splat_spots(size, b_uv, b_sc, b_r, np.ones(b_uv.shape[0]), cap=True)

    # --- chromophore maps (texels) -> albedo
    log_m = log_m + np.log1p(freckle[rows, cols]) + np.log1p(mole[rows, cols])
    melanin = np.clip(np.exp(log_m), 1e-4, MELANIN_MAX)
    haem = np.clip(np.exp(log_h), 1e-4, HAEMOGLOBIN_MAX)
    albedo = albedo_rgb(melanin, haem, params=chrom)
    # stubble shadow, follicles and pores darken the skin (bluish grey stubble, dark hair, shadowed pores)
    albedo *= 1.0 - (app.beard * 0.85) * reg["beard"][:, None] * np.array([0.28, 0.25, 0.20])
    hair = np.array([0.035, 0.028, 0.022])
    fc = np.clip(follicle_cov[rows, cols], 0.0, 1.0)[:, None] * 0.9
    albedo = (1.0 - fc) * albedo + fc * hair
    albedo *= 1.0 - 0.25 * np.clip(pore_cov[rows, cols], 0.0, 1.0)[:, None]
    if app.cover > 0:
        tone = np.median(albedo, axis=0) * (1.0 + app.lightening)
        cover = app.cover * (1.0 - reg["lips"]) * (1.0 - 0.5 * reg["eyes"])
        albedo = (1.0 - cover[:, None]) * albedo + cover[:, None] * tone
    albedo = np.clip(albedo, 1e-4, 0.95)

    # --- translucency
    sites = sample_sigma_tr(rng)
    transl = translucency_at(pts, landmarks, sites)

    # --- height field and normals
    height = np.zeros((size, size))
    texel_mm = float(np.sqrt(np.median(surf.area)))
    height[rows, cols] = _wrinkles(pts, landmarks, app, texel_mm=texel_mm)
    height -= pore_dimple * app.detail
    micro = value_noise(pts, rng, scale_mm=0.6, octaves=2) * 0.008
    height[rows, cols] += micro
    height = fill_holes(height, valid)
    normal = _bump_normals(mesh, surf, rows, cols, height, size)

    # --- surface BRDF
    oily = np.clip(reg["forehead"] + reg["nose"], 0.0, 1.0)
    contrast = app.region_contrast
    roughness = 0.34 * app.specular_roughness * (1.0 - 0.32 * contrast * oily) * (1.0 - 0.15 * reg["lips"])
    roughness *= 1.0 + 0.25 * app.beard * reg["beard"]
    weight = app.specular_strength * (1.0 + 0.9 * contrast * oily + 0.3 * reg["lips"])
    weight *= 1.0 - 0.4 * app.beard * reg["beard"]
    sheen = 0.012 * (1.0 - reg["lips"]) * (1.0 - app.beard * reg["beard"])
    lobes = lobe_specs_of(basis)
    has_sheen = any(s is not None and s.kind == "sheen" for s in lobes)
    coeffs = lobe_weights(basis, roughness, f0, weight, sheen=sheen if has_sheen else 0.0, lobes=lobes)

    # --- scatter into textures, fill outside the chart
    def tex(values):
        v = np.asarray(values, dtype=np.float64)
        img = np.zeros((size, size) + v.shape[1:])
        img[rows, cols] = v
        return fill_holes(img, valid)

    albedo_img = tex(albedo)
    transl_img = tex(transl)
    coeff_img = np.zeros((size, size, basis.n_basis), dtype=np.float32)
    used = np.flatnonzero(coeffs.max(axis=0) > 0)  # a texel uses <= 4 lobes: fill only those channels
    if used.size:
        coeff_img[..., used] = np.maximum(tex(coeffs[:, used]), 0.0)
    normal_img = tex(normal)
    normal_img /= np.linalg.norm(normal_img, axis=-1, keepdims=True)
    fol_density = tex(app.beard * app.beard_density_per_mm2 * reg["beard"])
    regions = {k: tex(v).astype(np.float32) for k, v in reg.items()}
    surface = SurfaceParams(roughness=tex(roughness).astype(np.float32), weight=tex(weight).astype(np.float32),
                            sheen=tex(sheen).astype(np.float32), f0=float(f0))
    return GroundTruthMaps(
        albedo=albedo_img.astype(np.float32),
        translucency=transl_img.astype(np.float32),
        normal=normal_img.astype(np.float32),
        coeffs=coeff_img.astype(np.float32),
        melanin=tex(melanin).astype(np.float32),
        haemoglobin=tex(haem).astype(np.float32),
        height=height.astype(np.float32),
        follicle_density=fol_density.astype(np.float32),
        surface=surface,
        regions=regions,
        valid=valid,
        sigma_tr_sites=sites,
        features=features,
        appearance=app,
    )


def _wrinkles(p: np.ndarray, lm: FaceLandmarks, app: AppearanceParams, *, texel_mm: float = 0.0) -> np.ndarray:
    """Height (mm, <= 0) of forehead lines, crow's feet and nasolabial folds at points ``p``.

    Each groove is a Gaussian profile ``depth exp(-(s / w)^2)`` across it,
    prefiltered for the map's sampling: convolved with a Gaussian footprint of
    standard deviation ``texel_mm / 2`` it stays Gaussian with
    ``w' = sqrt(w^2 + texel_mm^2 / 2)`` and depth ``depth w / w'`` (its
    cross-section area is kept), so a coarse map gets wide shallow grooves
    instead of aliased ones.

    * Forehead lines: four horizontal grooves ``exp(-((y' - y_k) / 0.7 mm)^2)``
      9 mm apart from 10 mm above the brow, bowed upwards at the sides
      (``y' = y - 0.004 (x - x_mid)^2``), within 45 mm of the midline.
    * Crow's feet: five grooves radiating from 10 mm beyond each outer eye
      corner, over 3-18 mm from it, at 0.7 of the depth.
    * Nasolabial folds: a groove 2.5 mm wide along the segment from beside the
      ala to below the mouth corner, 3 x the depth plus 0.1 mm at any age.
    """
    d = app.wrinkle_depth_mm
    k = max(lm.face_height, 30.0) / 98.0

    def groove(s, w, depth):
        w_eff = math.sqrt(w * w + 0.5 * texel_mm * texel_mm)
        return depth * (w / w_eff) * np.exp(-((s / w_eff) ** 2))

    x, y = p[:, 0], p[:, 1]
    mid_x = 0.5 * (lm.eye_left[0] + lm.eye_right[0])
    eye_y = 0.5 * (lm.eye_left[1] + lm.eye_right[1])
    h = np.zeros(p.shape[0])
    if d > 0:
        yb = y - 0.004 * (x - mid_x) ** 2
        env = np.exp(-(((x - mid_x) / (45.0 * k)) ** 4)) * (p[:, 2] > lm.forehead[2] - 40.0 * k)
        for j in range(4):
            yk = eye_y + (22.0 + 9.0 * j) * k
            h -= env * groove(yb - yk, 0.7, d)
        for eye, side in ((lm.eye_left, 1.0), (lm.eye_right, -1.0)):
            corner = eye + np.array([side * 18.0 * k, 0.0, -6.0 * k])
            r = np.hypot(x - corner[0], y - corner[1])
            theta = np.arctan2(y - corner[1], side * (x - corner[0]))
            env_r = np.clip((r - 3.0) / 3.0, 0.0, 1.0) * np.clip((18.0 * k - r) / 4.0, 0.0, 1.0)
            near = np.linalg.norm(p - corner, axis=1) < 25.0 * k
            for t in np.deg2rad([-36.0, -18.0, 0.0, 18.0, 36.0]):
                across = r * np.sin(theta - t)
                h -= env_r * near * (np.cos(theta - t) > 0) * groove(across, 0.6, 0.7 * d)
    depth_nl = 3.0 * d + 0.1
    mc = 0.5 * (lm.mouth_left + lm.mouth_right)
    for mouth, side in ((lm.mouth_left, 1.0), (lm.mouth_right, -1.0)):
        a = np.array([lm.nose_tip[0] + side * 17.0 * k, lm.nose_tip[1] - 6.0 * k])
        b = np.array([mouth[0] + side * 7.0 * k, mc[1] - 14.0 * k])
        ab = b - a
        q = p[:, :2] - a
        t = np.clip(q @ ab / float(ab @ ab), 0.0, 1.0)
        dist = np.linalg.norm(q - t[:, None] * ab, axis=1)
        front = p[:, 2] > mouth[2] - 25.0 * k
        taper = np.sin(np.pi * np.clip(t, 0.0, 1.0)) ** 0.5
        h -= front * taper * groove(dist, 2.5 * k, depth_nl)
    return h


def _bump_normals(mesh: TriMesh, surf, rows: np.ndarray, cols: np.ndarray, height: np.ndarray,
                  size: int) -> np.ndarray:
    """Normals of ``P + h N`` (Blinn 1978), around the mesh's *interpolated* normal ``N``.

    ``P'_u x P'_v = P_u x P_v + h_u (N x P_v) + h_v (P_u x N)`` to first order
    in ``h``; Blinn's bump mapping replaces the first term, the flat
    triangle's normal, by the smooth normal of the same length,
    ``|P_u x P_v| N``, so that ``h = 0`` gives back the interpolated normal and
    the triangles do not show (the cross product of the perturbed tangents
    alone is a flat-shaded normal per triangle: facets of the mesh's size in
    every map and render). ``P_u``, ``P_v`` (mm per texel) are the constant
    Jacobian columns of each triangle's uv-to-surface map, ``h_u``, ``h_v``
    central differences of the (hole-filled) height image (mm per texel); a
    triangle whose uv map is mirrored (``(P_u x P_v) . N < 0``) has its
    perturbation's sign turned so that it stays on ``N``'s side.
    """
    jac, ok = uv_jacobians(mesh, size)  # (F, 3, 2): mm per texel along u, v
    tu = jac[surf.face, :, 0]
    tv = jac[surf.face, :, 1]
    hp = np.pad(height, 1, mode="edge")
    h_u = 0.5 * (hp[rows + 1, cols + 2] - hp[rows + 1, cols])
    h_v = 0.5 * (hp[rows + 2, cols + 1] - hp[rows, cols + 1])
    n = surf.normal
    flat = np.cross(tu, tv)
    side = np.where(np.einsum("ij,ij->i", flat, n) < 0, -1.0, 1.0)[:, None]
    out = np.linalg.norm(flat, axis=1, keepdims=True) * n \
        + side * (h_u[:, None] * np.cross(n, tv) + h_v[:, None] * np.cross(tu, n))
    length = np.linalg.norm(out, axis=1, keepdims=True)
    bad = ~(length[:, 0] > 0) | ~ok[surf.face]
    out = out / np.where(length > 0, length, 1.0)
    out[bad] = n[bad]
    return out
